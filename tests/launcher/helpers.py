"""Run ``cabletow sim`` as a subprocess and read what it left behind."""

from __future__ import annotations

import concurrent.futures as cf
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


def sim_runs(runs: dict[str, list[str]], tmp: pathlib.Path, timeout: float = 1500) -> dict[str, dict]:
    """``cabletow sim`` once per entry of ``runs`` (name -> arguments), all at once, each logging
    to ``tmp/<name>.mcap`` in its own network namespace; their summaries by name. Lockstep makes
    each one's messages the same however the machine is shared."""
    with cf.ThreadPoolExecutor(len(runs)) as pool:
        outs = {name: pool.submit(sim, [*args, "--log", str(tmp / f"{name}.mcap")], timeout=timeout)
                for name, args in runs.items()}
    done = {}
    for name, future in outs.items():
        out = future.result()
        assert out.returncode == 0, f"{name}: {out.stderr[-3000:]}"
        done[name] = summary(tmp / f"{name}.mcap")
    return done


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
