"""Process faults at sim times, and the FAULT_EVENT records of what the launcher injects.

Driven by the launcher loop: :meth:`FaultSchedule.on_time` with every SIM_CLOCK tick seen,
:meth:`FaultSchedule.on_status` with every ``STATUS_*`` report.

* ``kill:P@T`` — SIGKILL to P at the first tick >= T (the supervisor then restarts it, as
  systemd would); ``recovered`` once P reports with a new pid.
* ``stop:P@T1-T2`` — SIGSTOP at T1, SIGCONT at T2; ``recovered`` once P reports again after
  SIGCONT (a status sequence number it had not reached when stopped).
* ``drop``/``delay``/``corrupt``/``nan`` — applied by every control process's runner from the
  ``CABLETOW_FAULTS`` environment; the launcher only announces them (``injected`` at T1).
* ``mavlink-loss``/``push`` — done and announced by the sim plant.

Events: kind ``injected`` with process ``launcher``; ``recovered`` with process = the process
that came back. utime = the sim time of the tick at which the launcher acted [us].
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass
from typing import Callable

from cabletow import msgs
from cabletow.launcher.supervisor import Supervisor
from cabletow.runtime import faults as F

LAUNCHER = "launcher"


@dataclass
class _Action:
    t: float
    fault: F.Fault
    what: str  # kill | stop | cont | announce
    done: bool = False


@dataclass
class _Pending:
    fault: F.Fault
    kind: str  # kill | stop
    pid: int
    seq: int
    since_wall: float


def _describe(f: F.Fault) -> str:
    if f.kind == "drop":
        return f"drop {f.amount:.0%} of {f.target} received by every control process, t={f.t0:g}-{f.t1:g}s"
    if f.kind == "corrupt":
        return f"garble {f.amount:.0%} of {f.target} received by every control process, t={f.t0:g}-{f.t1:g}s"
    if f.kind == "delay":
        return f"delay {f.target} by {f.amount:g} ms in every control process, t={f.t0:g}-{f.t1:g}s"
    if f.kind == "forge":
        return f"messages on {f.target} without the key, from a third namespace on the Wi-Fi until t={f.t1:g}s"
    if f.kind == "replay":
        return f"authentic {f.target} datagrams captured earlier, sent again until t={f.t1:g}s"
    if f.kind == "nan":
        return f"NaN-fill {f.target} for {F.NAN_BURST_S:g}s in every control process"
    return f.spec


class FaultSchedule:
    def __init__(self, faults: list[F.Fault], supervisor: Supervisor,
                 publish: Callable[[msgs.fault_event_t], None], log: Callable[[str], None]):
        self.supervisor = supervisor
        self.publish_msg = publish
        self.log = log
        self.seq = 0
        self.actions: list[_Action] = []
        for f in faults:
            if f.kind == "kill":
                self.actions.append(_Action(f.t0, f, "kill"))
            elif f.kind == "stop":
                self.actions.append(_Action(f.t0, f, "stop"))
                self.actions.append(_Action(f.t1, f, "cont"))
            elif f.kind in F.MESSAGE_KINDS + F.WIFI_KINDS:
                self.actions.append(_Action(f.t0, f, "announce"))
        self.actions.sort(key=lambda a: a.t)
        self.pending: dict[str, _Pending] = {}
        self.last_seq: dict[str, int] = {}
        self.last_pid: dict[str, int] = {}
        self.utime = 0
        self.recovered: list[tuple[str, str, float]] = []
        self.stopped: set[str] = set()

    def event(self, kind: str, f: F.Fault, process: str, detail: str) -> None:
        m = msgs.fault_event_t()
        m.utime, m.seq, m.spec, m.kind, m.process, m.detail = self.utime, self.seq, f.spec, kind, process, detail
        self.seq += 1
        self.publish_msg(m)
        self.log(f"fault {kind}: {f.spec} ({detail}) at t={self.utime / 1e6:.3f}s")

    # -- inputs ----------------------------------------------------------------------------
    def on_time(self, utime: int) -> None:
        self.utime = max(self.utime, int(utime))
        t = self.utime / 1e6
        for a in self.actions:
            if a.done or a.t > t + 1e-9:
                continue
            a.done = True
            f = a.fault
            if a.what == "announce":
                self.event("injected", f, LAUNCHER, _describe(f))
            elif a.what == "kill":
                pid = self.supervisor.send(f.target, signal.SIGKILL)
                if pid is None:
                    self.log(f"fault {f.spec}: {f.target} is not running; nothing to kill")
                    continue
                self.pending[f.target] = _Pending(f, "kill", pid, self.last_seq.get(f.target, -1), time.monotonic())
                self.event("injected", f, LAUNCHER, f"SIGKILL to {f.target} pid {pid}")
            elif a.what == "stop":
                pid = self.supervisor.send(f.target, signal.SIGSTOP)
                if pid is None:
                    self.log(f"fault {f.spec}: {f.target} is not running; nothing to stop")
                    continue
                self.stopped.add(f.target)
                self.event("injected", f, LAUNCHER, f"SIGSTOP to {f.target} pid {pid} until t={f.t1:g}s")
            elif a.what == "cont":
                if f.target not in self.stopped:
                    continue
                self.stopped.discard(f.target)
                pid = self.supervisor.send(f.target, signal.SIGCONT)
                if pid is None:
                    continue
                self.log(f"fault {f.spec}: SIGCONT to {f.target} pid {pid} at t={t:.3f}s")
                self.pending[f.target] = _Pending(f, "stop", pid, self.last_seq.get(f.target, -1), time.monotonic())

    def on_status(self, process: str, pid: int, seq: int) -> None:
        p = self.pending.get(process)
        if p is not None:
            back = (p.kind == "kill" and pid != p.pid and pid == self.supervisor.pid(process)) or (
                p.kind == "stop" and pid == p.pid and seq > p.seq)
            if back:
                del self.pending[process]
                waited = time.monotonic() - p.since_wall
                how = (f"restarted: pid {p.pid} -> {pid}" if p.kind == "kill"
                       else f"reporting again after SIGCONT (pid {pid})")
                self.event("recovered", p.fault, process, f"{how}, {waited:.3f}s wall after the fault action")
                self.recovered.append((p.fault.spec, process, self.utime / 1e6))
        self.last_seq[process] = seq
        self.last_pid[process] = pid

    def resume_all(self) -> None:
        """SIGCONT to everything still stopped (before a shutdown)."""
        for name in list(self.stopped):
            self.supervisor.send(name, signal.SIGCONT)
        self.stopped.clear()
