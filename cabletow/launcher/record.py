"""What the launcher writes about a run: the log's metadata records and the summary.

Metadata (MCAP records, all values strings; read back by :mod:`cabletow.summary` and
:mod:`cabletow.replay`):

* ``cabletow.run`` — scenario, duration_s, seed, lockstep / interrupted / split ("true" /
  "false"), faults (JSON list of specs), processes (JSON list), sets (JSON list of the
  ``--set`` pairs). Written at the start with interrupted="false" and again when the
  recorder closes (``--final-meta-json``) with the outcome (interrupted, completed,
  exit_code, restarts); readers keep the last record of a name.
* ``cabletow.scenario`` — one key per top-level field of
  :func:`cabletow.sim.scenarios.to_dict`; strings as they are, everything else JSON.
* ``cabletow.params`` — node name -> JSON of its params dataclass after ``--set``.
* ``cabletow.launcher`` — sides, node ``--set`` routing, restart policy.
* ``cabletow.link`` (``--split`` only) — backend, delay_ms, jitter_ms, loss, namespaces.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from cabletow.launcher import supervisor as SV
from cabletow.launcher.settings import RunConfig


def _b(x: bool) -> str:
    return "true" if x else "false"


def run_record(cfg: RunConfig, **outcome: Any) -> dict[str, str]:
    rec = {
        "scenario": cfg.scenario,
        "duration_s": repr(float(cfg.duration_s)),
        "seed": str(cfg.seed),
        "lockstep": _b(cfg.lockstep),
        "faults": json.dumps(list(cfg.faults)),
        "interrupted": "false",
        "split": _b(cfg.split),
        "processes": json.dumps(list(cfg.processes)),
        "sets": json.dumps(list(cfg.user_sets)),
    }
    for key, value in outcome.items():
        rec[key] = _b(value) if isinstance(value, bool) else (value if isinstance(value, str) else json.dumps(value))
    return rec


def scenario_record(cfg: RunConfig) -> dict[str, str]:
    return {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in cfg.scenario_dict.items()}


def start_metadata(cfg: RunConfig, link: dict[str, str] | None = None) -> dict[str, dict[str, str]]:
    meta = {
        "cabletow.run": run_record(cfg),
        "cabletow.scenario": scenario_record(cfg),
        "cabletow.params": dict(cfg.node_params),
        "cabletow.launcher": {
            "sides": json.dumps(cfg.sides),
            "node_sets": json.dumps(cfg.node_sets),
            "scenario_sets": json.dumps(cfg.scenario_sets),
            "restart": json.dumps({"policy": "on-failure", "delay_s": SV.RESTART_DELAY_S,
                                   "start_limit_burst": SV.START_LIMIT_BURST,
                                   "start_limit_interval_s": SV.START_LIMIT_INTERVAL_S}),
            "lcm_url": cfg.lcm_url,
        },
    }
    if link is not None:
        meta["cabletow.link"] = dict(link)
    return meta


def write_json(path: str | Path, data: Any) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2, sort_keys=False) + "\n")
    tmp.replace(p)


def _clean(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


# ------------------------------------------------------------------------------- summary
def summarize(log_path: str) -> tuple[dict[str, Any], str | None]:
    """(summary, note): :func:`cabletow.summary.summarize` if available, else a minimal one."""
    try:
        from cabletow.summary import summarize as full
    except ImportError as exc:
        return minimal_summary(log_path), f"cabletow.summary not available ({exc}); minimal summary"
    try:
        return full(log_path), None
    except Exception as exc:  # noqa: BLE001 - the run's outcome must still be reported
        return minimal_summary(log_path), f"cabletow.summary failed ({type(exc).__name__}: {exc}); minimal summary"


def minimal_summary(log_path: str) -> dict[str, Any]:
    """Sim time, wall time, message counts and fault events straight from the log."""
    from cabletow import msgs
    from cabletow.mcaplog.reader import iter_lcm_messages, read_metadata
    s: dict[str, Any] = {"log": Path(log_path).name}
    try:
        meta = read_metadata(log_path)
    except Exception:  # noqa: BLE001
        meta = {}
    run = meta.get("cabletow.run", {})
    s["scenario"] = run.get("scenario")
    n, first, last, sim = 0, None, None, None
    faults: list[dict[str, Any]] = []
    try:
        for m in iter_lcm_messages(log_path):
            n += 1
            first = m.publish_time_ns if first is None else first
            last = m.publish_time_ns
            if m.channel == "SIM_CLOCK":
                sim = msgs.sim_clock_t.decode(m.data).utime / 1e6
            elif m.channel == "FAULT_EVENT":
                e = msgs.fault_event_t.decode(m.data)
                faults.append({"spec": e.spec, "kind": e.kind, "t": e.utime / 1e6, "process": e.process,
                               "detail": e.detail})
    except Exception as exc:  # noqa: BLE001
        s["log_error"] = f"{type(exc).__name__}: {exc}"
    wall = (last - first) * 1e-9 if first is not None and last is not None else None
    s["sim_time_s"] = sim
    s["wall_time_s"] = wall
    s["realtime_factor"] = sim / wall if sim and wall else None
    s["messages.recorded"] = n
    s["faults"] = faults
    return s


def format_table(summary: dict[str, Any]) -> str:
    try:
        from cabletow.summary import format_table as full
    except ImportError:
        full = None
    shown = {k: v for k, v in summary.items() if not isinstance(v, (dict, list)) or k == "faults"}
    if full is not None:
        try:
            return full(shown)
        except Exception:  # noqa: BLE001
            pass
    return "\n".join(f"{k:<44} {v}" for k, v in shown.items() if k != "faults")


def note(text: str) -> None:
    print(f"cabletow sim: {text}", file=sys.stderr, flush=True)
