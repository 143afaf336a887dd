"""Start, watch, restart and stop the run's OS processes, like systemd would on a robot.

Each child runs in its own session (the terminal's Ctrl-C reaches only the launcher, which
then stops everything in order) and dies with the launcher (``setpriv --pdeathsig``, see
:mod:`cabletow.launcher.stack`). Its stdout and stderr go to ``<log dir>/<process>.log``.

Restart policy (systemd ``Restart=on-failure``, ``RestartSec``, ``StartLimitBurst`` within
``StartLimitIntervalSec``, defaults from deploy/cabletow@.service except a shorter delay): a
child with ``restart`` that exits non-zero or dies by a signal the launcher's shutdown did not
send is started again after ``restart_delay_s``, unless it has already been started
``start_limit_burst`` times within ``start_limit_interval_s`` — then it is ``failed``.
Children without ``restart`` (plant, recorder, link) are reported and left for the caller.
"""

from __future__ import annotations

import collections
import os
import signal
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from cabletow.launcher.stack import ProcessSpec, environ

RESTART_DELAY_S = 0.5
START_LIMIT_BURST = 5
START_LIMIT_INTERVAL_S = 60.0
STOP_TIMEOUT_S = 10.0
"""TimeoutStopSec: SIGINT, then SIGKILL after this long [s]."""
TERM_AFTER_S = 2.0
"""SIGTERM to whoever ignored the SIGINT this long [s] (OSQP's solve-time SIGINT handler eats a
SIGINT that lands during a solve: "Solver interrupted")."""


@dataclass
class Restart:
    process: str
    old_pid: int
    new_pid: int
    reason: str
    wall_s: float
    """Launcher wall time of the restart, since the supervisor started [s]."""
    sim_time_s: float | None


@dataclass
class Child:
    spec: ProcessSpec
    log_path: Path
    popen: subprocess.Popen | None = None
    state: str = "new"
    """new | running | restarting | exited | failed | stopped (by the launcher's shutdown)."""
    starts: collections.deque = field(default_factory=collections.deque)
    restarts: int = 0
    returncode: int | None = None
    restart_at: float | None = None
    stopping: bool = False
    ready: threading.Event = field(default_factory=threading.Event)
    stdout_tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=50))
    pump: threading.Thread | None = None
    last_exit_reason: str = ""
    cpu_s_before: float = 0.0
    """CPU time [s] of this process's earlier runs (before restarts)."""
    cpu_s_now: float = 0.0
    """CPU time [s] of the current run at the last sample (:meth:`Supervisor.sample_cpu`)."""

    @property
    def cpu_s(self) -> float:
        return self.cpu_s_before + self.cpu_s_now

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen is not None else None

    @property
    def alive(self) -> bool:
        return self.popen is not None and self.popen.poll() is None


def describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with status {rc}"


_CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU time of ``pid`` [s] (/proc/PID/stat fields 14 and 15), None if gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS


def _exited_unreaped(pid: int | None) -> bool:
    """Whether child ``pid`` has exited and is still a zombie (``waitid`` with WNOWAIT reaps nothing)."""
    if pid is None:
        return False
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:
        return False


class Supervisor:
    """Owns the child processes. Single-threaded API: call :meth:`poll` from the launcher loop."""

    def __init__(self, log_dir: str | os.PathLike, log: Callable[[str], None],
                 sim_time: Callable[[], float | None] = lambda: None,
                 restart_delay_s: float = RESTART_DELAY_S, start_limit_burst: int = START_LIMIT_BURST,
                 start_limit_interval_s: float = START_LIMIT_INTERVAL_S):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.log = log
        self.sim_time = sim_time
        self.restart_delay_s = restart_delay_s
        self.start_limit_burst = start_limit_burst
        self.start_limit_interval_s = start_limit_interval_s
        self.children: dict[str, Child] = {}
        self.restarts: list[Restart] = []
        self.t0 = time.monotonic()

    # -- starting ----------------------------------------------------------------------------
    def start(self, spec: ProcessSpec) -> Child:
        child = Child(spec, self.log_dir / f"{spec.name}.log")
        self.children[spec.name] = child
        self._spawn(child)
        return child

    def _spawn(self, child: Child) -> None:
        child.cpu_s_before, child.cpu_s_now = child.cpu_s, 0.0
        spec = child.spec
        now = time.monotonic()
        child.starts.append(now)
        with open(child.log_path, "ab") as f:
            f.write(f"# launcher: start #{len(child.starts)} at +{now - self.t0:.3f}s: "
                    f"{' '.join(spec.argv)}\n".encode())
        logf = open(child.log_path, "ab", buffering=0)  # noqa: SIM115 - owned by the child's pump/popen
        try:
            child.ready.clear()
            child.popen = subprocess.Popen(
                spec.argv, env=environ(spec), stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE if spec.ready_line else logf, stderr=logf,
                start_new_session=True)
        except OSError:
            logf.close()
            raise
        child.state = "running"
        child.returncode = None
        child.restart_at = None
        if spec.ready_line:
            child.pump = threading.Thread(target=self._pump, args=(child, child.popen, logf),
                                          name=f"pump-{spec.name}", daemon=True)
            child.pump.start()
        else:
            logf.close()  # the child holds its own descriptor

    @staticmethod
    def _pump(child: Child, popen: subprocess.Popen, logf) -> None:
        assert popen.stdout is not None
        try:
            for raw in popen.stdout:
                logf.write(raw)
                line = raw.decode(errors="replace").rstrip("\n")
                child.stdout_tail.append(line)
                if line.strip() == child.spec.ready_line:
                    child.ready.set()
        finally:
            logf.close()

    # -- watching ----------------------------------------------------------------------------
    def poll(self) -> list[tuple[str, Child]]:
        """Reap exits and start due restarts. Returns events (kind, child) with kind one of
        ``exited`` (no restart: role decides), ``restarting``, ``restarted``, ``failed``."""
        events: list[tuple[str, Child]] = []
        now = time.monotonic()
        for child in self.children.values():
            if child.state == "running" and child.popen is not None:
                if _exited_unreaped(child.pid):  # its last CPU figure, while /proc still has it
                    child.cpu_s_now = process_cpu_s(child.pid) or child.cpu_s_now
                rc = child.popen.poll()
                if rc is None:
                    continue
                child.returncode = rc
                child.last_exit_reason = describe_exit(rc)
                if child.stopping:
                    child.state = "stopped"
                    continue
                if not child.spec.restart or rc == 0:
                    child.state = "exited"
                    events.append(("exited", child))
                    continue
                recent = [t for t in child.starts if now - t <= self.start_limit_interval_s]
                if len(recent) >= self.start_limit_burst:
                    child.state = "failed"
                    self.log(f"{child.spec.name} {child.last_exit_reason}; start limit hit "
                             f"({self.start_limit_burst} starts within {self.start_limit_interval_s:g}s): "
                             f"not restarted (see {child.log_path})")
                    events.append(("failed", child))
                    continue
                child.state = "restarting"
                child.restart_at = now + self.restart_delay_s
                self.log(f"{child.spec.name} (pid {child.pid}) {child.last_exit_reason}; "
                         f"restarting in {self.restart_delay_s:g}s")
                events.append(("restarting", child))
            elif child.state == "restarting" and child.restart_at is not None and now >= child.restart_at:
                old = child.pid or -1
                if child.pump is not None:
                    child.pump.join(timeout=1.0)
                self._spawn(child)
                child.restarts += 1
                r = Restart(child.spec.name, old, child.pid or -1, child.last_exit_reason,
                            now - self.t0, self.sim_time())
                self.restarts.append(r)
                self.log(f"restarted {child.spec.name}: pid {old} -> {child.pid} "
                         f"(restart {child.restarts}, {child.last_exit_reason})")
                events.append(("restarted", child))
        return events

    def pid(self, name: str) -> int | None:
        child = self.children.get(name)
        return child.pid if child is not None and child.alive else None

    def sample_cpu(self) -> None:
        """Read each running child's CPU time (user + system) from /proc: what it cost so far."""
        for child in self.children.values():
            if child.alive and child.pid is not None:
                cpu = process_cpu_s(child.pid)
                if cpu is not None:
                    child.cpu_s_now = cpu

    def send(self, name: str, sig: int) -> int | None:
        """Send ``sig`` to ``name`` if it runs; returns the pid signalled."""
        child = self.children.get(name)
        if child is None or not child.alive or child.pid is None:
            return None
        try:
            os.kill(child.pid, sig)
        except ProcessLookupError:
            return None
        return child.pid

    # -- stopping ----------------------------------------------------------------------------
    def stop(self, names: list[str], timeout_s: float = STOP_TIMEOUT_S,
             idle: Callable[[float], None] | None = None) -> list[str]:
        """SIGINT (and SIGCONT, for stopped ones) to ``names``; SIGTERM after
        :data:`TERM_AFTER_S`, SIGKILL whoever still runs after ``timeout_s``. ``idle(dt)`` is
        called while waiting. Returns the names SIGKILLed."""
        todo = [self.children[n] for n in names if n in self.children]
        for child in todo:
            child.stopping = True
            child.restart_at = None
            if child.state == "restarting":
                child.state = "stopped"
            if child.alive and child.pid is not None:
                for sig in (signal.SIGINT, signal.SIGCONT):
                    try:
                        os.kill(child.pid, sig)
                    except ProcessLookupError:
                        pass
        t0 = time.monotonic()
        termed = False
        while any(c.alive for c in todo) and time.monotonic() < t0 + timeout_s:
            if idle is not None:
                idle(0.05)
            else:
                time.sleep(0.05)
            if not termed and time.monotonic() > t0 + min(TERM_AFTER_S, timeout_s / 2):
                termed = True
                for child in todo:
                    if child.alive and child.pid is not None:
                        try:
                            os.kill(child.pid, signal.SIGTERM)
                        except ProcessLookupError:
                            pass
        killed = []
        for child in todo:
            if child.alive and child.pid is not None:
                killed.append(child.spec.name)
                self.log(f"{child.spec.name} did not stop within {timeout_s:g}s: SIGKILL")
                try:
                    os.kill(child.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for child in todo:
            if child.popen is not None:
                try:
                    child.popen.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    pass
                child.returncode = child.popen.returncode
            if child.pump is not None:
                child.pump.join(timeout=5.0)
            if child.state in ("running", "restarting"):
                child.state = "stopped"
        return killed

    def kill_all(self) -> None:
        """Last resort (launcher error): SIGKILL every child still running."""
        for child in self.children.values():
            child.stopping = True
            if child.alive and child.pid is not None:
                try:
                    os.kill(child.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for child in self.children.values():
            if child.popen is not None:
                try:
                    child.popen.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    pass
