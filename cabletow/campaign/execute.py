"""One campaign run: a full `cabletow sim` mission, its summary and report, judged.

:func:`run_mission` is what a local worker thread and a Ray task both call. It launches the
real command (every process, its own network namespace, lockstep), computes the summary from
the log exactly as ``cabletow report`` does, writes the run's report page, and judges the
criteria. A run that crashes, exits non-zero or times out is returned as an ``error`` with its
reason; only an interrupted one (the campaign was stopped) raises :class:`Interrupted`, so that
a resumed campaign runs it again.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from cabletow.campaign.spec import Criterion, RunPlan

EXIT_INTERRUPTED = 130

TIMEOUT_FACTOR = 30.0
"""Wall seconds allowed per sim second, on top of :data:`STARTUP_S` (lockstep runs at 0.2-0.5
of real time on two cores; a run slower than 1/30 of it is stuck)."""
STARTUP_S = 120.0


class Interrupted(RuntimeError):
    """The run was stopped from outside (Ctrl-C, SIGTERM): not a result, run it again."""


_running: set[subprocess.Popen] = set()
_running_lock = threading.Lock()


def stop_all() -> None:
    """Interrupt every mission this process started (a campaign being stopped): each launcher
    finishes its log marked interrupted and exits 130, and its run is not recorded."""
    with _running_lock:
        procs = list(_running)
    for proc in procs:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass


def _die_with_parent() -> None:
    """In the mission's child: SIGTERM when the campaign process dies (killed, node lost), so
    no mission outlives its campaign (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def cabletow_command() -> list[str]:
    """The `cabletow` command of this interpreter's environment."""
    script = Path(sys.executable).parent / "cabletow"
    if script.exists():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from cabletow.cli import main; sys.exit(main())"]


def run_dir(out_dir: str | Path, plan: RunPlan) -> Path:
    return Path(out_dir) / "runs" / plan.id


def run_mission(plan: dict[str, Any], out_dir: str, criteria: list[dict[str, Any]],
                default_duration_s: float, keep_fds: tuple[int, ...] = ()) -> dict[str, Any]:
    """Run one mission and return its entry of ``campaign.json`` (plain JSON types only: it
    travels back from a Ray worker). ``plan`` and ``criteria`` are their ``to_dict`` forms;
    ``keep_fds`` stay open in the mission (the campaign's folder lock)."""
    p = RunPlan(**plan)
    here = run_dir(out_dir, p)
    here.mkdir(parents=True, exist_ok=True)
    log, sim_summary = here / "run.mcap", here / "sim-summary.json"
    for stale in (log, sim_summary, Path(f"{log}.part")):
        stale.unlink(missing_ok=True)
    duration = p.duration_s if p.duration_s is not None else default_duration_s
    timeout = STARTUP_S + TIMEOUT_FACTOR * duration
    t0 = time.monotonic()
    entry: dict[str, Any] = {**p.to_dict(), "log": f"runs/{p.id}/run.mcap", "report": None,
                             "summary": {}, "launcher": {}, "status": "error", "reasons": []}
    argv = [*cabletow_command(), "sim", *p.sim_args(), "--log", str(log), "--summary", str(sim_summary)]
    with open(here / "sim.out", "w") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                pass_fds=keep_fds, preexec_fn=_die_with_parent)
        with _running_lock:
            _running.add(proc)
        try:
            rc = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            _stop(proc)
            entry["reasons"] = [f"timed out after {timeout:.0f} s of wall time"]
            rc = None
        except BaseException:  # the campaign is being stopped: stop the mission with it
            _stop(proc)
            raise
        finally:
            with _running_lock:
                _running.discard(proc)
    entry["wall_s"] = round(time.monotonic() - t0, 1)
    if rc == EXIT_INTERRUPTED:
        raise Interrupted(p.id)
    if rc is not None and rc != 0:
        entry["reasons"] = [f"cabletow sim exited {rc}: {_last_line(here / 'sim.out')}"]
    if sim_summary.exists():
        launched = json.loads(sim_summary.read_text())
        entry["launcher"] = {k: launched.get(k) for k in
                             ("launcher.exit_code", "launcher.reason", "launcher.wall_time_s", "launcher.restarts")}
    if log.exists():
        try:
            entry["summary"], entry["report"] = _summary_and_report(log, here / "report")
        except Exception as exc:  # noqa: BLE001 - a broken log is this run's failure, not the campaign's
            entry["reasons"].append(f"summary failed: {type(exc).__name__}: {exc}")
    elif rc is not None:
        entry["reasons"].append("no log was written")
    if not entry["reasons"]:
        verdicts = [Criterion(**c).holds({**entry["summary"], **entry["launcher"]}) for c in criteria]
        entry["reasons"] = [why for ok, why in verdicts if not ok]
        entry["status"] = "passed" if all(ok for ok, _ in verdicts) else "failed"
    return entry


def _summary_and_report(log: Path, report_dir: Path) -> tuple[dict[str, Any], str]:
    """The summary `cabletow report --json` prints for ``log`` (through JSON, so it compares
    equal to it), and the report page."""
    from cabletow import summary as S
    from cabletow.report import make_report
    data = S.collect(str(log))
    summary = S.compute(data)
    make_report(str(log), str(report_dir), data=data, summary=summary)
    page = report_dir / "index.html"
    return json.loads(json.dumps(summary)), str(page.relative_to(log.parent.parent.parent))


def _stop(proc: subprocess.Popen) -> None:
    """SIGINT to the mission's session (the launcher finishes its log), then SIGKILL."""
    for sig, wait_s in ((signal.SIGINT, 60.0), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
            return
        except subprocess.TimeoutExpired:
            continue


def _last_line(path: Path) -> str:
    lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower() or "failed" in ln.lower()]
    return (errors or lines or ["(no output)"])[-1][:300]
