"""The whole ``cabletow sim`` run: namespace, processes, faults, progress, shutdown, summary.

Two layers, so that every process — the launcher's own LCM listener included — is inside the
run's network namespace:

* :func:`launch` (outside, what the CLI calls): builds the namespace — a private one
  (``unshare -rn``, :mod:`cabletow.runtime.netns`) or, for ``--split``, the three-namespace
  topology of :mod:`cabletow.launcher.split` — and runs the core in it as a child
  (``python -m cabletow.launcher.run --config-json …``), forwarding SIGINT/SIGTERM to it and
  tearing the topology down afterwards whatever happens. Returns a :class:`RunResult`.
* :class:`Launcher` (inside): starts the recorder (waits for ``recorder: ready``), for
  ``--split`` the emulated Wi-Fi (:mod:`cabletow.launcher.wifi`) and a fresh link key, the
  control processes (with ``--split`` each robot's link among them; waits until each
  announced itself on ``STATUS_<P>``), then the sim plant; follows SIM_CLOCK for progress and fault times; supervises; and stops
  everything in order at the end: control processes and plant first (SIGINT; SIGTERM after
  2 s; SIGKILL after 10 s), then the recorder (up to 30 s to finish and rename its file),
  then the Wi-Fi.

Exit codes (also of ``cabletow sim``): 0 = the run reached --duration with every process up;
1 = a process failed (startup timeout, start limit hit, plant or recorder died); 2 = bad
command line or no namespace support; 130 = interrupted (SIGINT/SIGTERM); the log is finished
and summarised in every case where the recorder started.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable


from cabletow import msgs, nodes
from cabletow.launcher import record, stack
from cabletow.launcher.fault_schedule import FaultSchedule
from cabletow.launcher.settings import RunConfig, from_json
from cabletow.launcher.run_summary import cpu_summary, wifi_summary
from cabletow.launcher.split import SplitError, Topology
from cabletow.launcher.supervisor import Supervisor
from cabletow.launcher.wifi import READY_LINE as WIFI_READY
from cabletow.mcaplog.recorder import recorder_url
from cabletow.runtime import faults as F
from cabletow.runtime import wire
from cabletow.runtime.bus import Bus

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
RECORDER_READY_TIMEOUT_S = 30.0
STARTUP_TIMEOUT_S = 120.0
"""Longest wait for every control process's first STATUS_ (7 Python processes importing
numpy/pinocchio/OSQP on 2 cores) [s]."""
PLANT_START_TIMEOUT_S = 60.0
RECORDER_STOP_TIMEOUT_S = 30.0
CONTROL_STOP_TIMEOUT_S = 10.0
CPU_SAMPLE_PERIOD_S = 1.0
CLOCK_PERIOD_US = 10_000
"""The SIM_CLOCK ticks the launcher hears (its lane, :meth:`cabletow.runtime.bus.Bus.subscribe_clock`) [us]."""
"""How often each child's CPU time is read from /proc [s]."""


class LaunchError(RuntimeError):
    """The run cannot start here (message for the user; exit 2)."""


@dataclass
class RunResult:
    log_path: str
    summary_path: str
    summary: dict[str, Any] = field(default_factory=dict)
    exit_code: int = EXIT_FAILED


# ================================================================================ core (inside)
class _Progress:
    """tqdm bar in sim seconds on stderr (only on a terminal); messages go above it."""

    def __init__(self, total_s: float):
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm
            size = shutil.get_terminal_size((100, 24))  # 0 x 0 on an unsized pty
            self.bar = tqdm(total=round(total_s, 3), unit="sim s", file=sys.stderr,
                            ncols=min(size.columns or 100, 120), nrows=size.lines or 24,
                            bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}{postfix}]")
        self._last = 0.0

    def update(self, t_s: float, rtf: float | None) -> None:
        if self.bar is None or time.monotonic() - self._last < 0.2:
            return
        self._last = time.monotonic()
        self.bar.n = min(round(t_s, 3), self.bar.total)
        if rtf is not None:
            self.bar.set_postfix_str(f"{rtf:.2f}x real time", refresh=False)
        self.bar.refresh()

    def write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self, t_s: float | None = None) -> None:
        if self.bar is not None:
            if t_s is not None:
                self.bar.n = min(round(t_s, 3), self.bar.total)
                self.bar.refresh()
            self.bar.close()
            self.bar = None


class Launcher:
    """Runs one simulated mission; must be started inside the run's network namespace."""

    def __init__(self, cfg: RunConfig, topology: Topology | None = None):
        self.cfg = cfg
        self.topo = topology
        self.log_path = Path(cfg.log_path)
        self.run_dir = Path(f"{cfg.log_path}.d")
        self.progress = _Progress(cfg.duration_s)
        self.sup = Supervisor(self.run_dir, self.say, sim_time=lambda: self.sim_utime / 1e6 if self.sim_utime >= 0 else None)
        self.lc = Bus(recorder_url(cfg.lcm_url))  # big receive buffers: the clock's lane is busy
        self.faults = FaultSchedule(cfg.parsed_faults(), self.sup, self._publish_fault, self.say)
        self.sim_utime = -1
        self.clock_wall: list[tuple[float, int]] = []
        self.announced: dict[str, int] = {}
        self.interrupted: str | None = None
        self.failure: str | None = None
        self.failed_processes: list[str] = []
        self.plant_done = False
        self.t_start = time.monotonic()
        self.t_plant = None
        self.cpu_at_first_tick: dict[str, float] = {}
        # progress, faults and the real-time factor need no finer time than 10 ms
        self.lc.subscribe_clock(self._on_clock, CLOCK_PERIOD_US).set_queue_capacity(5000)
        self.lc.subscribe("STATUS_.*", self._on_status).set_queue_capacity(1000)

    # -- small helpers -------------------------------------------------------------------
    def say(self, text: str) -> None:
        self.progress.write(f"cabletow sim: {text}")

    def _publish_fault(self, m: msgs.fault_event_t) -> None:
        self.lc.publish("FAULT_EVENT", wire.encode(m))

    def _on_clock(self, channel: str, data: bytes) -> None:
        try:
            tick = wire.decode(data, msgs.sim_clock_t)
        except wire.DecodeError:
            return
        if tick.utime > self.sim_utime:
            self.sim_utime = int(tick.utime)
            now = time.monotonic()
            if self.t_plant is None:
                self.t_plant = now
                self.sup.sample_cpu()  # what start-up (imports, model building) cost is not per tick
                self.cpu_at_first_tick = {n: c.cpu_s for n, c in self.sup.children.items()}
            if not self.clock_wall or now - self.clock_wall[-1][0] >= 0.25:
                self.clock_wall.append((now, self.sim_utime))
                del self.clock_wall[:-20]
            self.faults.on_time(self.sim_utime)

    def _on_status(self, channel: str, data: bytes) -> None:
        try:
            s = wire.decode(data, msgs.node_status_t)
        except wire.DecodeError:
            return
        self.announced[s.process] = int(s.pid)
        self.faults.on_status(s.process, int(s.pid), int(s.seq))

    def _rtf(self) -> float | None:
        if len(self.clock_wall) < 2:
            return None
        (w0, u0), (w1, u1) = self.clock_wall[0], self.clock_wall[-1]
        return (u1 - u0) / 1e6 / (w1 - w0) if w1 > w0 else None

    def _handle(self, timeout_ms: int) -> None:
        """Handle LCM traffic for up to ``timeout_ms`` (returns early once the queue is empty)."""
        try:
            if self.lc.handle_timeout(max(0, int(timeout_ms))) > 0:
                for _ in range(2000):
                    if self.lc.handle_timeout(0) <= 0:
                        break
        except OSError:
            pass  # a signal interrupted the wait

    def _idle(self, dt_s: float) -> None:
        self._handle(int(dt_s * 1000))

    def _on_signal(self, signum: int, frame: object) -> None:  # noqa: ARG002
        if self.interrupted is None:
            self.interrupted = signal.Signals(signum).name
        else:
            self.say(f"{signal.Signals(signum).name}: already shutting down, please wait")

    def _supervise(self) -> None:
        for kind, child in self.sup.poll():
            name, role = child.spec.name, child.spec.role
            if kind == "failed":  # start limit hit: nothing will step its ticks, so the run ends
                self.failed_processes.append(name)
                self.failure = f"{name} keeps failing ({child.last_exit_reason}, start limit hit)"
                self.say(f"{self.failure}: the run cannot go on; the end of {child.log_path}:\n"
                         f"{self._log_tail(child.log_path, 5)}")
            elif kind == "exited":
                if role == stack.PLANT and child.returncode == 0:
                    self.plant_done = True
                elif role == stack.CONTROL:
                    self.say(f"{name} exited with status 0 on its own; not restarted (Restart=on-failure)")
                else:
                    tail = self._log_tail(child.log_path)
                    self.failure = f"{name} {child.last_exit_reason}"
                    self.say(f"{name} {child.last_exit_reason}: the run cannot go on (see {child.log_path})\n{tail}")

    @staticmethod
    def _log_tail(path: Path, n: int = 15) -> str:
        try:
            lines = path.read_text(errors="replace").splitlines()[-n:]
        except OSError:
            return ""
        return "\n".join("    " + line for line in lines)

    def _wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> bool:
        deadline = time.monotonic() + timeout_s
        while not cond():
            if self.interrupted or self.failure:
                return False
            if time.monotonic() > deadline:
                self.failure = f"timed out after {timeout_s:g}s waiting for {what}"
                self.say(self.failure)
                return False
            self._handle(50)
            self._supervise()
        return True

    # -- the run -------------------------------------------------------------------------
    def run(self) -> RunResult:
        cfg = self.cfg
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)
        for w in cfg.warnings:
            self.say(f"warning: {w}")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        meta_path, final_meta_path = self.run_dir / "meta.json", self.run_dir / "final-meta.json"
        final_meta_path.unlink(missing_ok=True)
        link = self.topo.describe() if self.topo else None
        record.write_json(meta_path, record.start_metadata(cfg, link))
        ns = (lambda side: self.topo.ns(side)) if self.topo else (lambda side: None)  # noqa: E731
        recorder_started = False
        try:
            rec = self.sup.start(stack.recorder_spec(cfg, str(meta_path), str(final_meta_path)))
            recorder_started = True
            ok = self._wait(rec.ready.is_set, RECORDER_READY_TIMEOUT_S, "the recorder")
            if ok and self.topo is not None:
                wifi_faults = [f.spec for f in cfg.parsed_faults() if f.kind in F.WIFI_KINDS]
                air = self.sup.start(stack.ProcessSpec(
                    "wifi", stack.wrap(self.topo.wifi_argv(cfg.seed, wifi_faults), self.topo.ns("wifi")),
                    stack.LINK, stack.base_env(cfg), ready_line=WIFI_READY))
                ok = self._wait(air.ready.is_set, 30.0, "the emulated Wi-Fi")
            if ok:
                key_file = write_link_key(self.run_dir) if self.topo is not None else ""
                for name in cfg.processes:
                    extra = None
                    if self.topo and name == "px4_link":
                        extra = self.topo.px4_link_args()
                    elif name == "unitree_link":
                        extra = self.topo.unitree_link_args() if self.topo else stack.UNITREE_LINK_LOCAL_ARGS
                    elif self.topo and name in nodes.LINK_PROCESSES.values():
                        extra = self.topo.link_args(cfg.sides[name], key_file)
                    self.sup.start(stack.control_spec(cfg, name, ns(cfg.sides.get(name, "")), extra))
                ok = self._wait(self._all_announced, STARTUP_TIMEOUT_S,
                                "every control process to report on STATUS_ (" + ", ".join(cfg.processes) + ")")
            if ok:
                self.say(f"{len(cfg.processes)} control processes up after {time.monotonic() - self.t_start:.1f}s; "
                         f"starting the sim plant ({cfg.scenario}, {cfg.duration_s:g}s, "
                         f"{'lockstep' if cfg.lockstep else 'real time'})")
                bind, remote = self.topo.px4_addresses() if self.topo else (None, None)
                a1 = self.topo.a1_addresses() if self.topo else None
                self.sup.start(stack.plant_spec(cfg, None, bind, remote, a1))
                ok = self._wait(lambda: self.sim_utime >= 0 or self.plant_done, PLANT_START_TIMEOUT_S,
                                "the sim plant's first SIM_CLOCK tick")
            if ok:
                self._main_loop()
        except Exception as exc:  # noqa: BLE001 - shut down cleanly, then report
            self.failure = f"launcher error: {type(exc).__name__}: {exc}"
            self.say(self.failure)
        finally:
            self.progress.close(self.sim_utime / 1e6 if self.sim_utime >= 0 else None)
            result = self._shutdown(final_meta_path, recorder_started)
        return result

    def _all_announced(self) -> bool:
        return all(self.announced.get(n) == self.sup.pid(n) and self.sup.pid(n) is not None
                   for n in self.cfg.processes)

    def _main_loop(self) -> None:
        last_cpu = 0.0
        while not (self.plant_done or self.interrupted or self.failure):
            self._handle(50)
            self._supervise()
            if time.monotonic() - last_cpu >= CPU_SAMPLE_PERIOD_S:
                self.sup.sample_cpu()
                last_cpu = time.monotonic()
            if self.sim_utime >= 0:
                self.progress.update(self.sim_utime / 1e6, self._rtf())

    # -- the end -------------------------------------------------------------------------
    def _shutdown(self, final_meta_path: Path, recorder_started: bool) -> RunResult:
        cfg = self.cfg
        sim_s = self.sim_utime / 1e6 if self.sim_utime >= 0 else 0.0
        reason = ("interrupted by " + self.interrupted if self.interrupted else
                  self.failure or ("completed" if self.plant_done else "stopped"))
        self.say(f"stopping ({reason}) at t={sim_s:.2f}s sim")
        self.sup.sample_cpu()
        self.faults.resume_all()
        controls = [n for n in list(cfg.processes) + ["sim_plant"] if n in self.sup.children]
        self.sup.stop(controls, CONTROL_STOP_TIMEOUT_S, idle=self._idle)
        sim_s = self.sim_utime / 1e6 if self.sim_utime >= 0 else 0.0  # the last ticks are in now
        interrupted = self.interrupted is not None
        completed = (self.plant_done and not interrupted and not self.failure and not self.failed_processes
                     and sim_s >= cfg.duration_s - 0.01)
        exit_code = (EXIT_INTERRUPTED if interrupted else EXIT_OK if completed else EXIT_FAILED)
        restarts = [vars(r) for r in self.sup.restarts]
        outcome = {"interrupted": interrupted, "completed": completed, "exit_code": str(exit_code),
                   "reason": reason, "restarts": restarts, "failed_processes": self.failed_processes,
                   "wall_time_s": repr(round(time.monotonic() - self.t_start, 3))}
        record.write_json(final_meta_path, {"cabletow.run": record.run_record(cfg, **outcome)})
        recorder_counts: dict[str, Any] = {}
        if "recorder" in self.sup.children:
            self.sup.stop(["recorder"], RECORDER_STOP_TIMEOUT_S, idle=self._idle)
            for line in reversed(self.sup.children["recorder"].stdout_tail):
                if line.startswith("{"):
                    try:
                        recorder_counts = json.loads(line)
                    except ValueError:
                        pass
                    break
        air_stats: dict[str, Any] = {}
        if "wifi" in self.sup.children:
            self.sup.stop(["wifi"], 5.0)
            for line in reversed(self.sup.children["wifi"].stdout_tail):
                if line.startswith("{"):
                    try:
                        air_stats = json.loads(line)
                    except ValueError:
                        pass
                    break
        self.sup.kill_all()
        result = RunResult(str(self.log_path), cfg.summary_path, {}, exit_code)
        if not recorder_started:
            return result
        self._finish_log()
        if not self.log_path.exists():
            self.say(f"no log was written ({self.log_path})")
            result.exit_code = exit_code if exit_code != EXIT_OK else EXIT_FAILED
            return result
        for name in set(cfg.processes) - set(nodes.CONTROL_PROCESSES):  # extra channels (a test fixture's)
            try:
                importlib.import_module(nodes.REGISTRY[name].module)
            except Exception:  # noqa: BLE001 - only for decoding; the summary copes
                pass
        summary, why = record.summarize(str(self.log_path))
        if why:
            self.say(why)
        summary.setdefault("interrupted", interrupted)
        summary.setdefault("completed", completed)
        summary.update({
            "log": str(self.log_path),
            "launcher.completed": completed,
            "launcher.exit_code": exit_code,
            "launcher.reason": reason,
            "launcher.wall_time_s": round(time.monotonic() - self.t_start, 3),
            "launcher.restarts": len(restarts),
            "launcher.restart_events": restarts,
            "launcher.failed_processes": list(self.failed_processes),
            "launcher.processes": list(cfg.processes),
            "launcher.split": cfg.split,
            "recorder.counts": recorder_counts,
        })
        summary.update(cpu_summary({n: c.cpu_s - self.cpu_at_first_tick.get(n, 0.0)
                                    for n, c in self.sup.children.items()}, cfg.sides, summary.get("sim_time_s")))
        if self.topo is not None:
            summary.update(wifi_summary(air_stats, self.topo, cfg, summary.get("sim_time_s")))
        record.write_json(cfg.summary_path, summary)
        result.summary = summary
        print(record.format_table(summary), flush=True)
        print(f"log: {self.log_path}\nsummary: {cfg.summary_path}\nprocess logs: {self.run_dir}/", flush=True)
        return result

    def _finish_log(self) -> None:
        """If the recorder could not finish its file, make a readable one from the ``.part``."""
        part = self.log_path.with_name(self.log_path.name + ".part")
        if self.log_path.exists() or not part.exists():
            return
        from cabletow.mcaplog.tools import recover
        unfinished = self.log_path.with_name(self.log_path.name + ".unfinished")
        part.replace(unfinished)
        try:
            recover(unfinished, self.log_path)
            unfinished.unlink()
            self.say("the recorder did not finish the log; recovered it from its .part")
        except Exception as exc:  # noqa: BLE001
            self.say(f"could not recover the log ({exc}); the raw file is {unfinished}")


def write_link_key(run_dir: Path) -> str:
    """A fresh key for this run's two robot links (mode 0600, as deploy/install.sh makes it)."""
    path = run_dir / "link.key"
    path.unlink(missing_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32) + "\n")
    return str(path)


def main(argv: list[str] | None = None) -> int:
    """The core, run inside the namespace by :func:`launch`."""
    ap = argparse.ArgumentParser(prog="python -m cabletow.launcher.run")
    ap.add_argument("--config-json", required=True)
    ap.add_argument("--topology-json", default=None)
    args = ap.parse_args(argv)
    cfg = from_json(args.config_json)
    topo = Topology.from_json(args.topology_json) if args.topology_json else None
    return Launcher(cfg, topo).run().exit_code


# ================================================================================ outside
def _inner_argv(cfg: RunConfig, topo: Topology | None) -> list[str]:
    argv = [sys.executable, "-m", "cabletow.launcher.run", "--config-json", cfg.to_json()]
    if topo is not None:
        argv += ["--topology-json", topo.to_json()]
    # The core stops the run cleanly (SIGINT) if this process dies without telling it.
    return (["setpriv", "--pdeathsig", "INT", "--"] if shutil.which("setpriv") else []) + argv


def launch(cfg: RunConfig, log: Callable[[str], None] = record.note, quiet: bool = False) -> RunResult:
    """Run ``cfg`` in its own network namespace(s); blocks until the run is over.

    quiet: the core's stdout and stderr (progress, table) go to ``<log>.d/launcher.log``.

    Raises :class:`LaunchError` if the namespace(s) cannot be made here."""
    from cabletow.runtime import netns
    if not cfg.split and not netns.available():
        raise LaunchError("cannot create a private network namespace (`unshare -rn` with `ip`): "
                          "install util-linux and iproute2 and allow unprivileged user namespaces "
                          "(sysctl kernel.unprivileged_userns_clone=1), or run as root")
    Path(cfg.log_path).parent.mkdir(parents=True, exist_ok=True)
    Path(cfg.summary_path).unlink(missing_ok=True)
    topo: Topology | None = None
    proc: subprocess.Popen | None = None
    early: list[int] = []
    old: dict[int, Any] = {}
    rc = EXIT_FAILED

    def forward(signum: int, frame: object) -> None:  # noqa: ARG001
        if proc is None:
            early.append(signum)
        elif proc.poll() is None:
            try:
                os.kill(proc.pid, signum)
            except ProcessLookupError:
                pass

    try:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            old[sig] = signal.signal(sig, forward)
        if cfg.split:
            try:
                topo = Topology.create(cfg.link)
            except SplitError as exc:
                raise LaunchError(str(exc)) from None
            argv = ["ip", "netns", "exec", topo.hub] + _inner_argv(cfg, topo)
            log(f"--split: namespaces {', '.join(topo.names)}; Wi-Fi link {cfg.link.delay_ms:g} ms "
                f"± {cfg.link.jitter_ms:g} ms, {cfg.link.loss:.1%} loss ({topo.backend} backend)")
        else:
            argv = netns.in_private_netns(_inner_argv(cfg, None))
        if early:
            return RunResult(cfg.log_path, cfg.summary_path, {}, EXIT_INTERRUPTED)
        out = None
        if quiet:
            Path(f"{cfg.log_path}.d").mkdir(parents=True, exist_ok=True)
            out = open(f"{cfg.log_path}.d/launcher.log", "ab")  # noqa: SIM115 - closed below
        try:
            proc = subprocess.Popen(argv, start_new_session=True, stdout=out, stderr=out)
        finally:
            if out is not None:
                out.close()
        while True:
            try:
                rc = proc.wait()
                break
            except InterruptedError:
                continue
    finally:
        if proc is not None and proc.poll() is None:  # we are leaving on an exception
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if topo is not None:
            topo.destroy()
    summary: dict[str, Any] = {}
    if os.path.exists(cfg.summary_path):
        try:
            summary = json.loads(Path(cfg.summary_path).read_text())
        except ValueError:
            pass
    if rc < 0:
        rc = 128 - rc
    return RunResult(cfg.log_path, cfg.summary_path, summary, rc)


if __name__ == "__main__":
    sys.exit(main())
