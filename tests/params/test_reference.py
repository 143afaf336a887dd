"""The parameter reference in docs/ is the one the code generates, and the CLI prints it."""

import pathlib

from click.testing import CliRunner

from cabletow import params
from cabletow.cli import main
from cabletow.cli_params import SIM_PLANT, reference_markdown, sections
from cabletow.sim.scenarios import override_keys
from cabletow.params.aliases import ALIASES

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "parameters.md"


def test_docs_parameters_md_is_the_generated_reference():
    assert DOC.read_text() == reference_markdown(), (
        "docs/parameters.md is stale: regenerate it with `cabletow params --markdown > docs/parameters.md`")


def test_cli_prints_the_reference_and_one_process():
    runner = CliRunner()
    page = runner.invoke(main, ["params", "--markdown"])
    assert page.exit_code == 0 and page.output == reference_markdown()
    one = runner.invoke(main, ["params", "quadruped_observer"])
    assert one.exit_code == 0
    assert "observer.epsilon = 0.1 s  [0.001, 1] (tunable)" in one.output
    bad = runner.invoke(main, ["params", "no_such_process"])
    assert bad.exit_code == 2 and "unknown process" in bad.output


def test_every_alias_names_existing_parameters_of_one_kind():
    groups = sections()
    scenario_keys = set(override_keys())
    for alias, targets in ALIASES.items():
        kinds = set()
        for target in targets:
            process, _, path = (SIM_PLANT, "", target) if target in scenario_keys else target.partition(".")
            field = params.field_of(groups[process], path)
            kinds.add((type(params.get(groups[process], path)), field.metadata["unit"]))
        assert len(kinds) == 1, f"{alias} sets parameters of different kinds: {kinds}"
