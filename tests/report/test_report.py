"""``cabletow report``: plots + index.html, --json, the table, and logs with channels missing."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest
from click.testing import CliRunner

from cabletow import summary as S
from cabletow.cli import main
from cabletow.report import PLOTS, make_report
from tests.report import synth

ROOT = pathlib.Path(__file__).resolve().parents[2]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return synth.write_log(tmp_path_factory.mktemp("report") / "run.mcap")


def test_out_writes_every_plot_and_index(log, tmp_path):
    out = tmp_path / "rep"
    res = CliRunner().invoke(main, ["report", str(log), "--out", str(out)])
    assert res.exit_code == 0, res.output
    printed = [pathlib.Path(p) for p in res.stdout.split()]
    expected = [out / name for name, _, _ in PLOTS] + [out / "index.html"]
    assert printed == expected
    for p in expected[:-1]:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5000, p
    page = (out / "index.html").read_text()
    for name, title, _ in PLOTS:
        assert f"src='{name}'" in page and title in page
    assert "quadruped.track_rms_m" in page and "kill:quadruped_mpc@4" in page
    assert "Plots not drawn" not in page


def test_json_equals_summarize(log):
    res = CliRunner().invoke(main, ["report", str(log), "--json"])
    assert res.exit_code == 0, res.output
    got = json.loads(res.stdout)
    assert got == S.summarize(log)
    assert got["quadruped.track_rms_m"] == pytest.approx(0.05, abs=1e-9)


def test_json_and_out_together_keep_stdout_pure(log, tmp_path):
    res = CliRunner().invoke(main, ["report", str(log), "--json", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["messages.dropped"] == 3
    assert (tmp_path / "r" / "index.html").exists()


def test_default_prints_the_table(log):
    res = CliRunner().invoke(main, ["report", str(log)])
    assert res.exit_code == 0, res.output
    assert res.stdout.strip() == S.format_table(S.summarize(log)).strip()
    assert "quadrotor.formation_rms_m" in res.stdout


def test_real_command_json(log):
    """The installed entry point, in its own process: stdout is exactly the JSON."""
    r = subprocess.run([sys.executable, "-c", "from cabletow.cli import main; main()",
                        "report", str(log), "--json"], capture_output=True, text=True,
                       cwd=ROOT, check=False, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == S.summarize(log)


def test_bad_log_is_a_clean_error(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    res = CliRunner().invoke(main, ["report", str(bad)])
    assert res.exit_code != 0
    assert "bad.mcap" in res.output and "Traceback" not in res.output


def test_short_log_with_channels_missing(tmp_path):
    """Two ground-truth samples and two status messages: every plot but the observers' is drawn
    (they need observer messages); the page says which plot was skipped and why."""
    evs = [e for e in synth.events()
           if (e[1] == "GROUND_TRUTH" and e[0] <= 10_000) or (e[1] == "STATUS_QUADROTOR_MPC" and e[0] <= 500_000)]
    log = synth.write_log(tmp_path / "short.mcap", meta={}, evs=evs)
    paths = make_report(log, tmp_path / "out")
    names = [p.name for p in paths]
    assert "observers.png" not in names
    assert {"paths_xy.png", "cable_tensions.png", "timing.png", "index.html"} <= set(names)
    page = (tmp_path / "out" / "index.html").read_text()
    assert "Plots not drawn" in page and "no QUADRUPED_OBSERVER or QUADROTOR_OBSERVER" in page
    s = S.summarize(log)
    assert s["messages.recorded"] == 4 and s["towing.source"] == "whole_run"
    assert s["quadruped.track_rms_m"] is None and s["observer.quadrotor_rms_error"] is None
    json.dumps(s, allow_nan=False)


def test_status_only_and_empty_logs(tmp_path):
    evs = [e for e in synth.events() if e[1].startswith("STATUS_")]
    log = synth.write_log(tmp_path / "status.mcap", meta={}, evs=evs)
    paths = make_report(log, tmp_path / "out")
    assert [p.name for p in paths] == ["timing.png", "index.html"]
    page = (tmp_path / "out" / "index.html").read_text()
    assert page.count("no GROUND_TRUTH messages") >= 5

    empty = synth.write_log(tmp_path / "empty.mcap", meta={}, evs=[])
    paths = make_report(empty, tmp_path / "out2")
    assert [p.name for p in paths] == ["index.html"]
    s = S.summarize(empty)
    assert s["messages.recorded"] == 0 and s["sim_time_s"] is None and s["faults"] == []
    json.dumps(s, allow_nan=False)
