"""What a new user meets first: the `--help` examples work, a mistyped or out-of-range `--set`
is refused before anything starts (with the nearest keys, or the allowed range), and a stack
that cannot start ends at once with exit 1 and the line that says why."""

from __future__ import annotations

import pathlib
import re
import time

import pytest
from click.testing import CliRunner

from cabletow.cli import main as cli
from cabletow.launcher.settings import ConfigError, build_config, preflight, valid_keys
from tests.launcher.helpers import TOYS, sim


def _sim_help() -> str:
    out = CliRunner().invoke(cli, ["sim", "--help"])
    assert out.exit_code == 0
    return out.output


def test_every_set_example_of_the_help_is_accepted() -> None:
    examples = re.findall(r"\b([a-z_]+(?:\.[a-z_0-9]+)+=[^\s,)]+)", _sim_help())
    assert "quadruped_mpc.mpc.horizon_n=12" in examples and len(examples) >= 3, examples
    for pair in examples:
        preflight(build_config("indoor", log_path="x.mcap", sets=[pair], split=pair.startswith("link.")))


@pytest.mark.parametrize("pair,words", [
    ("quadruped_mpc.horizon_n=12", "did you mean quadruped_mpc.mpc.horizon_n?"),
    ("payload.mas=3", "did you mean payload.mass"),
    ("wbc.w_base_lin=3", "did you mean quadruped_wbc.wbc.w_base_lin?"),
    ("payload.mass=-3", "payload.mass = -3 is out of range: it must lie in [0.05, 20]"),
    ("quadruped_mpc.mpc.horizon_n=-4", "horizon_n = -4 is out of range: it must lie in [5, 40]"),
    ("observer.epsilon=5", "observer.epsilon = 5 is out of range: it must lie in [0.001, 1]"),
    ("quadrotor_mpc.mpc.horizon_n=1", "horizon_n = 1 is out of range: it must lie in [2, 100]"),
])
def test_a_bad_set_is_refused_before_anything_starts(tmp_path: pathlib.Path, pair: str, words: str) -> None:
    t0 = time.monotonic()
    out = sim(["indoor", "--log", str(tmp_path / "x.mcap"), "--set", pair], timeout=60)
    assert out.returncode == 2, out.stderr[-2000:]
    assert words in out.stderr, out.stderr
    assert "toy_" not in out.stderr  # test fixtures are never offered
    assert not (tmp_path / "x.mcap").exists() and not (tmp_path / "x.mcap.d").exists()  # nothing started
    print(f"{pair}: refused after {time.monotonic() - t0:.1f} s")


def test_valid_keys_are_the_products_by_their_full_path() -> None:
    keys = valid_keys()
    assert "quadruped_mpc.mpc.horizon_n" in keys and "payload.mass" in keys and "link.delay_ms" in keys
    assert "quadrotor_observer.observer.epsilon" in keys and not any(k.startswith("toy_") for k in keys)


def test_a_scenario_value_out_of_its_declared_range_is_refused_with_the_range() -> None:
    with pytest.raises(ConfigError, match=r"obstacle.size = 0,0,0 is out of range: it must lie in \[0.01, 20\]"):
        build_config("indoor", log_path="x.mcap", sets=["obstacle.enabled=true", "obstacle.size=0,0,0"])


def test_a_plant_that_rejects_the_scenario_says_which_value(monkeypatch: pytest.MonkeyPatch) -> None:
    """A value within its range that MuJoCo's compiler still refuses is named before launch."""
    import cabletow.sim.plant as plant

    def refuse(*_args, **_kwargs):
        raise ValueError("Error: size 0.01 of geom 'wall_0'\n is too small")
    monkeypatch.setattr(plant, "Plant", refuse)
    cfg = build_config("indoor", log_path="x.mcap", sets=["obstacle.enabled=true", "obstacle.size=0.01,1,1"])
    with pytest.raises(ConfigError, match=r"the sim plant rejects scenario 'indoor' with obstacle.enabled=true, "
                                          r"obstacle.size=0.01,1,1: Error: size 0.01 of geom 'wall_0' is too small"):
        preflight(cfg)


@pytest.mark.netns
@pytest.mark.needs("netns")
def test_a_process_that_keeps_failing_ends_the_run_with_exit_1(tmp_path: pathlib.Path) -> None:
    """toy_filter dies at start every time (as a process whose device is missing would): the
    launcher restarts it up to its start limit, then ends the run with exit 1, the reason, and
    the process's last log line."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import os, sys\n"
        "if sys.argv[1:2] == ['toy_filter']:\n"
        "    print('toy_filter: cannot open /dev/ttyTOY0: no such device', file=sys.stderr, flush=True)\n"
        "    os._exit(3)\n")
    import os
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])}
    t0 = time.monotonic()
    out = sim(["--processes", TOYS, "--duration", "30", "--log", str(tmp_path / "f.mcap")], timeout=120, env=env)
    wall = time.monotonic() - t0
    assert out.returncode == 1, out.stderr[-3000:]
    assert "toy_filter keeps failing (exited with status 3, start limit hit)" in out.stderr, out.stderr[-3000:]
    assert "cannot open /dev/ttyTOY0: no such device" in out.stderr
    assert wall < 60, f"the launcher took {wall:.0f} s to give up"
