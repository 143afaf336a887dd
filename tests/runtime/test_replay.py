"""Replay of a recorded toy pipeline reproduces its outputs; a changed node fails."""

import dataclasses
import json
import pathlib

from click.testing import CliRunner

from cabletow.cli import main as cli
from cabletow.mcaplog.writer import McapLcmWriter
from tests.runtime import toy_nodes as toy
from cabletow.replay import PARAMS_METADATA, replay
from cabletow.runtime.compose import Composition


def record(path: pathlib.Path, alpha: float = 0.3) -> None:
    source, filt = toy.ToySource(), toy.ToyFilter(toy.FilterParams(alpha=alpha))
    comp = Composition([source, filt], tick_s=0.01)
    comp.run(1.0)
    params = {n.name: json.dumps(dataclasses.asdict(n.params)) for n in (source, filt)}
    with McapLcmWriter(path, {PARAMS_METADATA: params}) as w:
        for i, (channel, data) in enumerate(comp.published):
            w.write(channel, data, i * 1000)


def test_replay_reproduces_recorded_outputs_exactly(tmp_path: pathlib.Path) -> None:
    log = tmp_path / "toy.mcap"
    record(log)
    results = {r.node: r for r in replay(str(log))}
    assert set(results) == {"toy_source", "toy_filter"}
    assert all(r.ok for r in results.values()), [str(m) for r in results.values() for m in r.mismatches]
    assert results["toy_filter"].compared == 100
    out = CliRunner().invoke(cli, ["replay", str(log)])
    assert out.exit_code == 0, out.output


def test_a_changed_node_makes_replay_fail_with_a_readable_mismatch(tmp_path: pathlib.Path, monkeypatch) -> None:
    log = tmp_path / "toy.mcap"
    record(log)
    original = toy.ToyFilter.step

    def changed(self, t, inbox):  # the "one-line change": a slightly different gain
        self.params = dataclasses.replace(self.params, alpha=0.31)
        return original(self, t, inbox)

    monkeypatch.setattr(toy.ToyFilter, "step", changed)
    (result,) = replay(str(log), ["toy_filter"])
    assert not result.ok
    text = str(result.mismatches[0])
    assert "TOY_FILTERED" in text and "p[0]: replayed" in text
    out = CliRunner().invoke(cli, ["replay", str(log), "--node", "toy_filter"])
    assert out.exit_code == 1
    assert "MISMATCH" in out.output
