"""`cabletow campaign` end to end: real missions (every process, its own network namespace,
lockstep) on two local workers, killed mid-way and resumed, then the same campaign as Ray
tasks on a local Ray cluster this test starts. Short missions (the quadrotor taking off) keep
it to a few minutes; what is checked is the campaign, not the controllers."""

from __future__ import annotations

import json
import os
import pathlib
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from cabletow.campaign.run import without_timings
from tests.launcher.helpers import REPO, cabletow_argv

pytestmark = [pytest.mark.slow, pytest.mark.netns, pytest.mark.needs("netns")]

SPEC = """\
scenario = "indoor"
runs = 12
seed = 7
duration_s = 1.0
[vary]
"payload.mass" = { uniform = [1.0, 3.0] }
"cable.quadruped.length" = { uniform = [0.8, 1.3] }
[criteria]
"quadruped.fell" = "== false"
"quadruped.max_tilt_deg" = "<= 2.0"
"payload.final_error_m" = "<= 0.3"
"""
"""The issue's 12-run campaign, each mission 1 s: the final-error criterion fails every run
(the tow has not begun), the other two pass."""


def campaign(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cabletow_argv() + ["campaign", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=1200, **kw)


def results(out: pathlib.Path) -> dict[str, str]:
    return {p.parent.name: p.read_text() for p in out.glob("runs/*/result.json")}


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> tuple[pathlib.Path, pathlib.Path, dict]:
    """The campaign on two workers, SIGKILLed once four runs have finished, then resumed."""
    tmp = tmp_path_factory.mktemp("campaign")
    spec, out = tmp / "mass-cable.toml", tmp / "local"
    spec.write_text(SPEC)
    argv = cabletow_argv() + ["campaign", str(spec), "--out", str(out), "--workers", "2"]
    first = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 600
        while len(results(out)) < 4 and time.monotonic() < deadline and first.poll() is None:
            time.sleep(0.2)
        first.send_signal(signal.SIGKILL)  # as a lost node: no chance to clean up
        first.wait(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
    kept = results(out)
    kept_mtimes = {i: (out / "runs" / i / "result.json").stat().st_mtime_ns for i in kept}
    assert 4 <= len(kept) < 12, "the campaign finished before it could be killed"
    second = campaign([str(spec), "--out", str(out), "--workers", "2"])
    assert second.returncode == 0, second.stderr[-3000:]
    assert f"{len(kept)} already finished; running {12 - len(kept)}" in second.stderr
    after = results(out)
    assert {i: after[i] for i in kept} == kept  # finished runs were kept, not rerun
    assert all((out / "runs" / i / "result.json").stat().st_mtime_ns == t for i, t in kept_mtimes.items())
    return spec, out, json.loads((out / "campaign.json").read_text())


def test_the_campaign_report_and_every_summary_match_cabletow_report(local) -> None:
    _, out, doc = local
    assert len(doc["runs"]) == 12 and doc["finished"] == 12 and doc["total"] == 12
    assert [r["id"] for r in doc["runs"]] == [f"{i:05d}" for i in range(12)]
    for r in doc["runs"]:
        assert r["status"] == "failed", r["reasons"]
        assert [why.split(" = ")[0] for why in r["reasons"]] == ["payload.final_error_m"]
        assert 1.0 <= r["params"]["payload.mass"] <= 3.0 and 0.8 <= r["params"]["cable.quadruped.length"] <= 1.3
        log = out / r["log"]
        printed = subprocess.run(cabletow_argv() + ["report", str(log), "--json"], capture_output=True,
                                 text=True, cwd=REPO, timeout=300)
        assert printed.returncode == 0, printed.stderr
        assert json.loads(printed.stdout) == r["summary"], r["id"]
        assert (out / r["report"]).exists() and r["report"] == f"runs/{r['id']}/report/index.html"
        assert r["summary"]["scenario"] == "indoor" and r["summary"]["sim_time_s"] == pytest.approx(1.0, abs=0.02)
    assert doc["pass_rate"] == 0.0 and doc["failed"] == 12
    page = (out / "index.html").read_text()
    assert "pass rate 0.0 %" in page and "runs/00000/report/index.html" in page and "runs/00000/run.mcap" in page
    figures = {p.name for p in (out / "figures").glob("*.png")}
    assert "payload_final_error_m-vs-payload_mass.png" in figures and "hist-quadruped_max_tilt_deg.png" in figures


def test_the_same_campaign_as_ray_tasks_gives_the_same_campaign_json(local, tmp_path) -> None:
    spec, _, doc = local
    ray = pathlib.Path(sys.executable).parent / "ray"
    if not ray.exists():
        pytest.fail("ray is not installed: pip install 'cabletow[cluster]' (make test installs it from the lock)")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # Ray's token authentication (on by default since 2.5x): the cluster and the campaign share one
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "token",
           "RAY_AUTH_TOKEN": secrets.token_hex(16)}
    temp = pathlib.Path(tempfile.mkdtemp(prefix="ctw-ray-", dir="/tmp"))  # short: Ray's socket paths
    start = subprocess.run([str(ray), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
                            "--num-cpus", "4", "--include-dashboard", "false", "--temp-dir", str(temp),
                            "--disable-usage-stats"], capture_output=True, text=True, env=env, timeout=180)
    assert start.returncode == 0, start.stdout[-2000:] + start.stderr[-2000:]
    try:
        out = tmp_path / "ray-out"
        ran = campaign([str(spec), "--out", str(out), "--ray", f"127.0.0.1:{port}"], env=env)
        assert ran.returncode == 0, ran.stderr[-3000:]
        assert "running 12 on Ray cluster" in ran.stderr
        doc_ray = json.loads((out / "campaign.json").read_text())
    finally:
        subprocess.run([str(ray), "stop", "--force"], capture_output=True, env=env, timeout=120)
        shutil.rmtree(temp, ignore_errors=True)
    assert without_timings(doc_ray) == without_timings(doc)


def test_a_bad_spec_runs_nothing(tmp_path) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(SPEC.replace('"payload.mass"', '"payload.mas"'))
    ran = campaign([str(spec), "--out", str(tmp_path / "out")])
    assert ran.returncode == 2
    assert f"{spec}:6: " in ran.stderr and "unknown --set key 'payload.mas'" in ran.stderr
    assert not (tmp_path / "out").exists()
