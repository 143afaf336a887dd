"""Campaign specs: a good one parses and draws reproducible runs; a bad one is refused before
anything runs, naming its line."""

from __future__ import annotations

import pathlib

import pytest

from cabletow.campaign.spec import SpecError, load, parse

REPO = pathlib.Path(__file__).resolve().parents[2]

GOOD = """\
scenario = "indoor"
runs = 200
seed = 7
duration_s = 40.0
[vary]
"payload.mass" = { uniform = [1.0, 3.0] }
"cable.quadruped.length" = { uniform = [0.8, 1.3] }
"wind.speed" = { choice = [0.0, 2.0, 4.0] }
[criteria]
"quadruped.fell" = "== false"
"payload.final_error_m" = "<= 0.3"
"""


def test_the_issue_form_parses_and_draws_each_run_from_its_own_generator() -> None:
    spec = parse(GOOD)
    plans = spec.plans()
    assert len(plans) == 200 and len({p.id for p in plans}) == 200
    masses = [p.params["payload.mass"] for p in plans]
    assert 1.0 <= min(masses) < 1.1 and 2.9 < max(masses) <= 3.0
    assert {p.params["wind.speed"] for p in plans} == {0.0, 2.0, 4.0}
    # run i does not depend on how many runs there are
    fewer = parse(GOOD.replace("runs = 200", "runs = 10")).plans()
    assert [p.to_dict() for p in fewer] == [p.to_dict() for p in plans[:10]]
    assert plans[3].sim_args()[:4] == ["indoor", "--seed", str(plans[3].seed), "--duration"]
    assert "--set" in plans[3].sim_args() and any(a.startswith("payload.mass=") for a in plans[3].sim_args())
    ok, why = spec.criteria[1].holds({"payload.final_error_m": 0.5})
    assert not ok and why == "payload.final_error_m = 0.5 (needs <= 0.3)"
    assert spec.criteria[0].holds({"quadruped.fell": False}) == (True, "")
    assert spec.criteria[0].holds({})[0] is False  # a missing metric fails


def test_grids_give_every_point_runs_times() -> None:
    spec = parse('scenario = "indoor"\nruns = 2\n[vary]\n"observer.epsilon" = { grid = [0.02, 0.05, 0.1] }\n'
                 '"payload.mass" = { normal = [1.5, 0.1] }\n')
    eps = [p.params["observer.epsilon"] for p in spec.plans()]
    assert sorted(eps) == [0.02, 0.02, 0.05, 0.05, 0.1, 0.1]


@pytest.mark.parametrize("change,line,words", [
    (('"payload.mass"', '"payload.mas"'), 6, "unknown --set key 'payload.mas'"),
    (('"quadruped.fell" = "== false"', '"quadruped.fel" = "== false"'), 10, "not a summary key; did you mean quadruped.fell"),
    (("uniform = [1.0, 3.0]", "uniform = [3.0, 1.0]"), 6, "uniform range [3, 1] is empty"),
    (("uniform = [0.8, 1.3]", "uniform = [0.8]"), 7, "uniform takes two numbers"),
    (("choice = [0.0, 2.0, 4.0]", "poisson = [1.0]"), 8, "expected one of"),
    (('"<= 0.3"', '"about 0.3"'), 11, "expected \"OP VALUE\""),
    (('"<= 0.3"', '"<= small"'), 11, "'small' is not a number"),
    (('"== false"', '"< false"'), 10, "a boolean compares with == or !="),
    (("runs = 200", "runs = 0"), 2, "runs must be a whole number >= 1"),
    (('scenario = "indoor"', 'scenario = "moon"'), 1, "unknown scenario 'moon'"),
    (("uniform = [1.0, 3.0]", 'choice = ["heavy", "light"]'), 6, "payload.mass = heavy"),
])
def test_a_bad_spec_is_refused_with_its_line(change, line, words) -> None:
    with pytest.raises(SpecError) as err:
        parse(GOOD.replace(*change), "spec.toml")
    text = str(err.value)
    assert text.startswith(f"spec.toml:{line}: "), text
    assert words in text, text


def test_not_toml_and_a_missing_file_are_one_line_errors(tmp_path) -> None:
    with pytest.raises(SpecError, match="not valid TOML"):
        parse("runs = = 3")
    with pytest.raises(SpecError, match="cannot read"):
        load(tmp_path / "none.toml")


def test_the_example_specs_parse() -> None:
    for path in sorted((REPO / "campaigns").glob("*.toml")):
        assert load(path).plans(), path
    big = load(REPO / "campaigns" / "payload-robustness.toml")
    assert big.runs == 200 and {v.key for v in big.vary} == {
        "payload.mass", "cable.quadruped.length", "payload.friction", "wind.speed"}
