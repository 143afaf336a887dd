"""Run ``cabletow sim`` as a subprocess and read what it left behind."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

from cabletow import msgs
from cabletow.mcaplog.reader import iter_lcm_messages

REPO = pathlib.Path(__file__).resolve().parents[2]
TOYS = "toy_source,toy_filter"


def cabletow_argv() -> list[str]:
    script = pathlib.Path(sys.executable).parent / "cabletow"
    if script.exists():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from cabletow.cli import main; sys.exit(main())"]


def sim(args: list[str], timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cabletow_argv() + ["sim", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO, **kw)


def sim_popen(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(cabletow_argv() + ["sim", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO)


def summary(log: pathlib.Path) -> dict:
    return json.loads(pathlib.Path(f"{log}.summary.json").read_text())


def fault_events(log: pathlib.Path) -> list[msgs.fault_event_t]:
    return [msgs.fault_event_t.decode(m.data) for m in iter_lcm_messages(log, ["FAULT_EVENT"])]


def status_pids(log: pathlib.Path, process: str) -> list[int]:
    out: list[int] = []
    for m in iter_lcm_messages(log, [f"STATUS_{process.upper()}"]):
        pid = msgs.node_status_t.decode(m.data).pid
        if pid not in out:
            out.append(pid)
    return out
