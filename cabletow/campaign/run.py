"""Running a campaign: which runs are left, where they run, what is kept.

``DIR/campaign.json`` is rewritten (atomically) after every finished run, so it always holds
every run finished so far; ``DIR/runs/<id>/result.json`` is the same entry beside the run's
log. A campaign started again with the same spec and ``--out`` keeps what finished and runs
the rest; a different spec in the same folder is refused.

Local runs go through a thread pool of ``workers`` threads, each waiting on one `cabletow sim`
subprocess; ``ray_address`` submits each run as a Ray task instead (one CPU request per run,
:data:`RAY_CPUS_PER_RUN`), gathered as they finish with ``ray.wait``.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import json
import fcntl
import os
import sys
from pathlib import Path
from typing import Any, Callable, Iterator

from cabletow.campaign.execute import Interrupted, run_dir, run_mission, stop_all
from cabletow.campaign.spec import CampaignSpec, RunPlan

RAY_CPUS_PER_RUN = 2
"""CPUs a Ray task asks for: a lockstep mission keeps about two cores busy (nine processes)."""

TIMING_KEYS_PREFIXES = ("timing.", "plant.")
TIMING_KEYS = ("wall_time_s", "realtime_factor", "wall_s", "launcher.wall_time_s")
"""What differs between two runs of the same mission: wall-clock figures (lockstep makes the rest equal)."""


class CampaignError(RuntimeError):
    """A campaign that cannot go on (the message is for the user)."""


def default_workers() -> int:
    """Missions at once on this machine: one per two cores (each keeps ~2 busy in lockstep)."""
    return max(1, (os.cpu_count() or 1) // 2)


@dataclasses.dataclass
class Progress:
    total: int
    done: int = 0
    passed: int = 0
    failed: int = 0
    errors: int = 0

    def add(self, entry: dict[str, Any]) -> None:
        self.done += 1
        if entry["status"] == "passed":
            self.passed += 1
        elif entry["status"] == "failed":
            self.failed += 1
        else:
            self.errors += 1


def prepare(spec: CampaignSpec, out_dir: Path) -> tuple[list[RunPlan], dict[str, dict[str, Any]]]:
    """(every run's plan, the entries of those already finished in ``out_dir``)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = out_dir / "spec.json"
    mine = {"digest": spec.digest, "spec": spec.path, "text": spec.text}
    if stamp.exists():
        theirs = json.loads(stamp.read_text())
        if theirs.get("digest") != spec.digest:
            raise CampaignError(f"{out_dir} holds another campaign (from {theirs.get('spec')}); "
                                "give a new --out, or delete it to start over")
    else:
        _write_json(stamp, mine)
    plans = spec.plans()
    finished = {}
    for p in plans:
        result = run_dir(out_dir, p) / "result.json"
        if result.exists():
            try:
                finished[p.id] = json.loads(result.read_text())
            except json.JSONDecodeError:  # written atomically; a bad one is rerun
                continue
    return plans, finished


def execute(spec: CampaignSpec, out_dir: str | Path, *, workers: int | None = None,
            ray_address: str | None = None,
            on_result: Callable[[dict[str, Any], Progress], None] | None = None) -> dict[str, Any]:
    """Run what is left of the campaign; returns the campaign document (``campaign.json``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    try:
        return _execute(spec, out, lock, workers, ray_address, on_result)
    finally:
        os.close(lock)


def _lock(out: Path) -> int:
    """An exclusive lock on ``out``, held by this campaign and by each of its missions' launchers
    (inherited), so a campaign resumed while the missions of a killed one are still shutting
    down waits for them instead of writing over their logs."""
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        print(f"cabletow campaign: {out} is in use (a campaign, or the missions of one that was "
              "stopped, still running); waiting for it", file=sys.stderr, flush=True)
        fcntl.flock(fd, fcntl.LOCK_EX)
    return fd


def _execute(spec: CampaignSpec, out: Path, lock: int, workers: int | None, ray_address: str | None,
             on_result: Callable[[dict[str, Any], Progress], None] | None) -> dict[str, Any]:
    plans, finished = prepare(spec, out)
    todo = [p for p in plans if p.id not in finished]
    progress = Progress(total=len(plans))
    for entry in finished.values():
        progress.add(entry)
    criteria = [dataclasses.asdict(c) for c in spec.criteria]
    default_duration = _default_duration(spec)
    args = [(p.to_dict(), str(out.resolve()), criteria, default_duration) for p in todo]
    source = (_ray_results(args, ray_address) if ray_address is not None
              else _local_results([(*a, (lock,)) for a in args], workers or default_workers()))
    doc = _document(spec, plans, finished, progress)
    _write_json(out / "campaign.json", doc)
    for entry in source:
        _write_json(out / entry["log"].rsplit("/", 1)[0] / "result.json", entry)
        finished[entry["id"]] = entry
        progress.add(entry)
        doc = _document(spec, plans, finished, progress)
        _write_json(out / "campaign.json", doc)
        if on_result is not None:
            on_result(entry, progress)
    from cabletow.campaign.report import write_index
    write_index(out, doc)
    return doc


def _local_results(args: list[tuple], workers: int) -> Iterator[dict[str, Any]]:
    pool = cf.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="mission")
    futures = [pool.submit(run_mission, *a) for a in args]
    try:
        for f in cf.as_completed(futures):
            try:
                yield f.result()
            except Interrupted:
                continue
    finally:  # Ctrl-C or an error: cancel what has not started, interrupt what runs
        for f in futures:
            f.cancel()
        stop_all()
        pool.shutdown(wait=True, cancel_futures=True)


def _ray_results(args: list[tuple], address: str) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise CampaignError("--ray needs Ray: pip install 'cabletow[cluster]'") from None
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False, include_dashboard=False)
    task = ray.remote(num_cpus=RAY_CPUS_PER_RUN, max_retries=0)(run_mission)
    pending = [task.remote(*a) for a in args]
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(ready[0])
            except ray.exceptions.RayTaskError as exc:
                if isinstance(exc.cause, Interrupted):
                    continue
                raise CampaignError(f"a Ray task failed outside its mission: {exc}") from None
    finally:
        for ref in pending:
            ray.cancel(ref, force=False)


def _document(spec: CampaignSpec, plans: list[RunPlan], finished: dict[str, dict[str, Any]],
              progress: Progress) -> dict[str, Any]:
    runs = [finished[p.id] for p in plans if p.id in finished]
    return {
        "spec": spec.path,
        "digest": spec.digest,
        "scenarios": list(spec.scenarios),
        "varied": [v.key for v in spec.vary],
        "criteria": {c.key: c.text for c in spec.criteria},
        "total": progress.total,
        "finished": progress.done,
        "passed": progress.passed,
        "failed": progress.failed,
        "errors": progress.errors,
        "pass_rate": progress.passed / progress.done if progress.done else None,
        "runs": runs,
    }


def without_timings(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` less its wall-clock figures: what two runs of the same campaign share."""
    def strip(d: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in d.items() if k not in TIMING_KEYS and not k.startswith(TIMING_KEYS_PREFIXES)
                and not k.endswith("max_wall_gap_s")}
    runs = [{**strip(r), "summary": strip(r["summary"]), "launcher": strip(r["launcher"])} for r in doc["runs"]]
    return {**doc, "runs": runs}


def _default_duration(spec: CampaignSpec) -> float:
    from cabletow.sim.scenarios import scenario
    return max(scenario(s).duration_s for s in spec.scenarios)


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


