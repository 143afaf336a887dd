"""The LCM shell around a node: subscriptions, clock, lockstep, publishing, status, signals.

``LcmRunner(node, url).run()`` is what every ``processes/<name>.py`` calls. In simulation the
node steps on ``SIM_CLOCK`` ticks (lockstep: it first waits, up to ``lockstep_timeout_s`` of
wall time, for the producer ticks its inputs declare); on a robot it steps on the host's
monotonic clock. Bad input is handled by :class:`~cabletow.runtime.driver.NodeDriver`.
"""

from __future__ import annotations

import collections
import heapq
import math
import os
import signal
import sys
import threading
import time
from typing import Callable

import lcm

from cabletow import channels, msgs
from cabletow.runtime import wire
from cabletow.runtime.bus import Bus
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.faults import TransportFaults
from cabletow.runtime.node import Node, to_utime
from cabletow.runtime.profiling import profiled
from cabletow.runtime.sdnotify import SdNotify

DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
QUEUE_CAPACITY = 2000
"""Per-subscription queue [messages] (LCM's default of 30 silently drops bursts)."""
REMOTE_CHANNELS_ENV = "CABLETOW_REMOTE_CHANNELS"
"""Comma-separated channels produced on the other robot, across the Wi-Fi link (set by the
launcher for ``sim --split``): lockstep never waits for them, since the link may drop them."""


def remote_channels(env: dict[str, str] | None = None) -> frozenset[str]:
    text = (os.environ if env is None else env).get(REMOTE_CHANNELS_ENV, "")
    return frozenset(c.strip() for c in text.split(",") if c.strip())


CPU_PHASES = ("receive", "step", "encode", "publish")
"""Phases of a step whose CPU each status report gives per step (``cpu_<phase>_ms``), besides
``cpu_other_ms``."""

LOCKSTEP_TIMEOUT_ENV = "CABLETOW_LOCKSTEP_TIMEOUT_S"
LOCKSTEP_TIMEOUT_S = 10.0
"""Longest wall-clock wait for one step's inputs in lockstep [s]. Generous on purpose: in
lockstep a late input means a slow machine (or a process being restarted, which the
supervisor handles), not a lost one; waiting keeps the run identical whatever the load."""


CLOCK_JUMP_US = 10_000_000
"""A SIM_CLOCK tick further ahead of the newest than this is garbled, not time [us]."""
CLOCK_RESTART_US = 1_000_000
"""A tick further behind the newest than this starts a new timeline (plant restarted) [us]."""
LAG_WAIT_S = 1.0
"""Longest wall-clock wait for a ``lag`` or delayed input in lockstep [s] (see ``_wait_inputs``)."""


def lockstep_timeout_default() -> float:
    return float(os.environ.get(LOCKSTEP_TIMEOUT_ENV, LOCKSTEP_TIMEOUT_S))


def lcm_url() -> str:
    return os.environ.get("LCM_DEFAULT_URL", DEFAULT_LCM_URL)


class LcmRunner:
    """Run one node over LCM.

    clock: ``"sim"`` (step on SIM_CLOCK ticks) or ``"host"`` (monotonic clock).
    lockstep: wait for each step's producer ticks (sim clock only).
    pre_step / post_step: hooks for a shell that owns another link (px4_link's MAVLink).
    routes: output channels published elsewhere than on ``lc`` (see ``self.routes``).
    shell_inputs: input channels the shell delivers itself (``driver.on_message``: what its own
        link received), not subscribed here; the shell may publish them for the log.
    """

    def __init__(self, node: Node, url: str | None = None, clock: str = "sim",
                 lockstep: bool = True, status_period_s: float = 0.5,
                 lockstep_timeout_s: float | None = None,
                 pre_step: Callable[[int], None] | None = None,
                 post_step: Callable[[int], None] | None = None,
                 lc: lcm.LCM | Bus | None = None, log: Callable[[str], None] | None = None,
                 routes: dict[str, Callable[[str, bytes], None]] | None = None,
                 shell_inputs: tuple[str, ...] = ()):
        self.node = node
        self.lc = lc or Bus(url or lcm_url())
        self.clock = clock
        self.lockstep = lockstep and clock == "sim"
        self.status_period_us = to_utime(status_period_s)
        self.lockstep_timeout_s = lockstep_timeout_default() if lockstep_timeout_s is None else lockstep_timeout_s
        self.pre_step, self.post_step = pre_step, post_step
        self.routes = dict(routes or {})
        """Output channel -> where it goes instead of this LCM (the robot link's datagrams to its
        socket, its republished messages to the robot's own bus). Routed outputs are not
        repeated on a repeated tick."""
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.driver = NodeDriver(node, self.log)
        self.notify = SdNotify()
        self.stop_event = threading.Event()
        self.ticks: collections.deque[int] = collections.deque()
        self.dead: set[str] = set()
        self._timings_ms: list[float] = []
        self._last_status_utime = -1
        self._steps_at_status = 0
        self._wall_at_status = time.monotonic()
        self._status_seq = 0
        self._cpu_at_status = time.process_time()
        self.clock_errors = 0
        self.faults = TransportFaults.from_env()
        self.remote = remote_channels()
        self._delayed: list[tuple[float, int, str, bytes]] = []
        self._lost_at: dict[str, int] = {}
        """Input channel -> tick [us] at which a message of it was last lost here: dropped by the
        fault injector or rejected at decode (garbled). Lockstep does not wait for it then."""
        self._now_utime = 0
        self._last_outputs: list[tuple[str, bytes]] = []
        self._last_step_utime = -1
        self._newest_tick = -1
        """Newest SIM_CLOCK tick heard [us]; an older or equal one is a repeat."""
        # the clock first: the inputs that travel with it join its lane (bus.py)
        if self.clock == "sim":
            subscribe_clock = getattr(self.lc, "subscribe_clock", None)  # (an lcm.LCM has no lanes)
            sub = subscribe_clock(self._on_clock, to_utime(node.period_s)) if subscribe_clock else \
                self.lc.subscribe("SIM_CLOCK", self._on_clock)
            sub.set_queue_capacity(QUEUE_CAPACITY)
        for spec in node.inputs:
            if spec.channel in shell_inputs:
                continue
            sub = self.lc.subscribe(spec.channel, self._on_input)
            sub.set_queue_capacity(QUEUE_CAPACITY)
        self.lc.subscribe("PARAM_REQUEST", self._on_param).set_queue_capacity(100)

    # -- handlers --------------------------------------------------------------------------------
    def _on_input(self, channel: str, data: bytes) -> None:
        if self.faults:
            tick = self._message_tick(channel, data)
            t = tick / 1e6
            out = self.faults.apply(channel, data, t)
            if not out:
                self._lost_at[channel] = tick
            for deliver_at, payload in out:
                if deliver_at <= t + 1e-7:
                    self._deliver(channel, payload, tick)
                else:
                    heapq.heappush(self._delayed, (deliver_at, len(self._delayed), channel, payload, tick))
            return
        self._deliver(channel, data)

    def _deliver(self, channel: str, data: bytes, tick: int | None = None) -> None:
        """Hand one payload to the node; ``tick``: its producer tick, when known before a fault
        garbled it."""
        cpu0 = time.process_time()
        accepted = self.driver.on_message(channel, data) is not None
        self.driver.cpu_s["receive"] += time.process_time() - cpu0
        if accepted:
            self.dead.discard(channel)
        else:
            self._lost_at[channel] = self._message_tick(channel, data) if tick is None else tick

    def _release_delayed(self, utime: int) -> None:
        while self._delayed and self._delayed[0][0] <= utime / 1e6 + 1e-7:  # 0.1 us: float sums of stamps
            _, _, channel, payload, tick = heapq.heappop(self._delayed)
            self._deliver(channel, payload, tick)

    def _on_clock(self, channel: str, data: bytes) -> None:
        try:
            tick = wire.decode(data, msgs.sim_clock_t)
        except wire.DecodeError:
            self.clock_errors += 1
            return
        utime = int(tick.utime)
        newest = self._newest_tick
        if newest >= 0 and utime == newest:
            # The plant repeats a tick while it waits (a process restarted and missed it):
            # say again the newest thing this node said, so the newcomer can step.
            for ch, payload in self._last_outputs:
                if ch not in self.routes:
                    self.lc.publish(ch, payload)
            return
        if newest >= 0 and newest - CLOCK_RESTART_US < utime < newest:
            return  # an old tick (out of order): nothing to do
        if newest >= 0 and utime > newest + CLOCK_JUMP_US:
            self.clock_errors += 1  # no plant jumps that far ahead: a garbled clock
            return
        # (a tick far behind the newest: the plant was restarted; follow its new timeline)
        self._newest_tick = utime
        self.ticks.append(int(tick.utime))

    def _on_param(self, channel: str, data: bytes) -> None:
        try:
            req = wire.decode(data, msgs.param_request_t)
        except wire.DecodeError:
            return
        if req.process not in (self.node.name, "*"):
            return
        resp = msgs.param_response_t()
        resp.seq = req.seq
        resp.process = self.node.name
        try:
            if req.action == 2:
                lo, hi = self.node.param_bounds(req.name)
                if not (lo <= req.value <= hi):
                    raise ValueError(f"{req.name}={req.value} outside [{lo}, {hi}]")
                self.node.set_param(req.name, req.value)
            names = list(self.node.tunable) if req.action == 0 else [req.name]
            values = [self.node.get_param(n) for n in names]
            bounds = [self.node.param_bounds(n) for n in names]
            resp.ok = True
            resp.n = len(names)
            resp.names = names
            resp.values = values
            resp.min_values = [b[0] for b in bounds]
            resp.max_values = [b[1] for b in bounds]
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            resp.ok = False
            resp.error = str(exc)
        resp.utime = self.ticks[-1] if self.ticks else 0
        self.lc.publish("PARAM_RESPONSE", wire.encode(resp))

    def _handle(self, timeout_ms: int, until_tick: bool = False) -> int:
        """lc.handle_timeout that survives a signal interrupting the wait (EINTR).
        ``until_tick``: between steps, wake up for the next clock tick alone, and take the
        messages that came meanwhile with it (a Bus; an lcm.LCM wakes for every message)."""
        wait = getattr(self.lc, "handle_clock_timeout", None) if until_tick else None
        try:
            return (wait or self.lc.handle_timeout)(int(timeout_ms))
        except OSError:
            if not self.stop_event.is_set():
                self.log(f"{self.node.name}: lcm_handle_timeout failed; retrying")
                time.sleep(0.001)
            return 0

    # -- loop ------------------------------------------------------------------------------------
    def install_signal_handlers(self) -> None:
        def stop(signum, frame):  # noqa: ARG001
            self.stop_event.set()
        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)

    def run(self) -> None:
        # Announce ourselves (state starting) once subscribed: launchers wait for this.
        self._publish_status(0, starting=True)
        self.notify.ready(f"{self.node.name} running")
        try:
            with profiled(self.node.name):
                if self.clock == "sim":
                    self._run_sim()
                else:
                    self._run_host()
        finally:
            self.notify.stopping()

    def _run_sim(self) -> None:
        while not self.stop_event.is_set():
            if not self.ticks:
                self._handle(50, until_tick=True)
                # No clock (plant not started, or paused): the loop is alive, keep systemd's
                # watchdog fed on wall time; a hung loop still stops feeding it.
                if time.monotonic() - self._wall_at_status > 1.0:
                    self.notify.watchdog()
                    self._wall_at_status = time.monotonic()
                continue
            utime = self.ticks.popleft()
            self._now_utime = utime
            self._release_delayed(utime)
            if not self.driver.due(utime):
                continue
            if self.lockstep:
                self._wait_inputs(utime)
                if self.stop_event.is_set():
                    break  # stopped while waiting: a step without its inputs is not a step to publish
            self._step(utime)

    def _wait_inputs(self, utime: int) -> None:
        start = time.monotonic()
        deadline = start + self.lockstep_timeout_s
        lag_channels = {i.channel for i in self.node.inputs if i.before_step}
        while not self.stop_event.is_set():
            delays = self.faults.delays(utime / 1e6, self.driver.inputs) if self.faults else {}
            shift = {c: to_utime(d) for c, d in delays.items()}
            # an input whose message for this tick was dropped or garbled will not come: as on a
            # lossy link, step without it (deterministic: the loss is seen, not timed out)
            lost = {c for c, u in self._lost_at.items() if u >= self._required(c, utime)}
            excused = self.dead | self.remote | lost
            missing = self.driver.missing(utime, excused, shift)
            late_lag = [c for c in missing if c in lag_channels]
            if late_lag and time.monotonic() - start > LAG_WAIT_S:
                # A lag input comes from a node that first needs this node's previous output; a
                # producer that has just been restarted (or does not exist) never made it and
                # may be waiting for us: stop waiting for it until it is heard again.
                self.dead.update(late_lag)
                self.driver.counters.lockstep_timeouts += 1
                self.log(f"{self.node.name}: no {', '.join(late_lag)} after {LAG_WAIT_S:g}s at "
                         f"t={utime / 1e6:.3f}s; stepping without it until it is heard")
                continue
            if not missing:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.driver.counters.lockstep_timeouts += 1
                self.dead.update(missing)
                self.log(f"{self.node.name}: lockstep wait timed out at t={utime / 1e6:.3f}s "
                         f"for {', '.join(missing)}; stepping without them")
                return
            self._handle(max(1, min(int(remaining * 1000), 100)))
            self._release_delayed(utime)

    def _arrival_tick(self) -> int:
        """The tick a message arriving now belongs to, at the least: the newest clock tick heard.
        In lockstep everything a runner waits for at tick U is sent after the clock U (the plant
        sends the clock before LOW_STATE, the nodes answer the clock), though on another lane
        it may be read before the clock. So a loss at L means the message of a producer tick
        <= L is not coming: every step waiting for that producer tick steps without it."""
        return max(self._now_utime, self._newest_tick)

    def _message_tick(self, channel: str, data: bytes) -> int:
        """The producer tick of a message, for a loss or a fault: its own stamp (so a delay
        counts from when it was sent, and a message read before its tick's clock belongs to
        that tick), or the arrival tick when the stamp is unreadable or implausible (garbled)."""
        arrival = self._arrival_tick()
        stamp = wire.stamp_of(data, channels.type_of(channel))
        if stamp is None or abs(stamp - arrival) > CLOCK_RESTART_US:
            return arrival
        return stamp

    def _required(self, channel: str, utime: int) -> float:
        """Earliest tick [us] at which a loss of ``channel`` means the message step ``utime``
        waits for was lost (a lag input's comes from the producer's previous tick)."""
        need = self.driver.required_utime(self.driver.inputs[channel], utime)
        return math.inf if need is None else need

    def _run_host(self) -> None:
        period_us = to_utime(self.node.period_s)
        next_tick = (time.monotonic_ns() // 1000 // period_us + 1) * period_us
        while not self.stop_event.is_set():
            now = time.monotonic_ns() // 1000
            if now < next_tick:
                # sleep to the tick, then take what came meanwhile: one wake-up per step, not
                # one per message (the node reads its inputs at its step only)
                time.sleep((next_tick - now) / 1e6)
                continue
            self._drain()
            self._now_utime = next_tick
            self._release_delayed(next_tick)
            self._step(next_tick)
            next_tick += period_us
            if next_tick < now:  # fell behind: skip missed ticks, count them
                missed = (now - next_tick) // period_us + 1
                self.driver.counters.deadline_misses += int(missed)
                next_tick += missed * period_us

    def _drain(self) -> None:
        """Dispatch every message waiting, without waiting."""
        drain = getattr(self.lc, "drain", None)
        if drain is not None:
            try:
                drain()
            except OSError:
                pass  # a signal during select: the rest waits for the next step
            return
        while self._handle(0) > 0:
            pass

    def _step(self, utime: int) -> None:
        start = time.perf_counter()
        if self.pre_step:
            self.pre_step(utime)
        self._last_outputs = self.driver.step(utime)
        self._last_step_utime = utime
        cpu0 = time.process_time()
        for channel, data in self._last_outputs:
            self.routes.get(channel, self.lc.publish)(channel, data)
        self.driver.cpu_s["publish"] += time.process_time() - cpu0
        if self.post_step:
            self.post_step(utime)
        elapsed_ms = (time.perf_counter() - start) * 1e3
        self._timings_ms.append(elapsed_ms)
        if elapsed_ms > self.node.period_s * 1e3:
            self.driver.counters.deadline_misses += 1
        if utime - self._last_status_utime >= self.status_period_us:
            self._publish_status(utime)

    def _add_cpu_figures(self, status, steps: int) -> None:
        """CPU per step since the last report, by phase: receiving and decoding the inputs, the
        node's step, encoding and publishing its outputs, and the rest (clock, lockstep bookkeeping,
        the shell's own link, status) [ms]; and the process's CPU so far [s]."""
        total = time.process_time()
        spent = self.driver.cpu_s
        other = (total - self._cpu_at_status) - sum(spent.values())
        per_step = 1e3 / max(steps, 1)
        figures = {f"cpu_{phase}_ms": spent[phase] * per_step for phase in CPU_PHASES}
        figures["cpu_other_ms"] = max(other, 0.0) * per_step
        figures["cpu_s"] = total
        status.keys = list(status.keys) + list(figures)
        status.values = list(status.values) + list(figures.values())
        status.n_values = len(status.keys)
        spent.clear()
        self._cpu_at_status = total

    def _publish_status(self, utime: int, starting: bool = False) -> None:
        wall = time.monotonic()
        steps = self.driver.counters.steps
        rate = (steps - self._steps_at_status) / max(wall - self._wall_at_status, 1e-6)
        status = self.driver.status_message(utime, os.getpid(), self._timings_ms, rate)
        self._add_cpu_figures(status, steps - self._steps_at_status)
        if starting:
            status.state = 0
        status.seq = self._status_seq
        self._status_seq += 1
        self.lc.publish(channels.status_channel(self.node.name), wire.encode(status))
        self._timings_ms = []
        self._last_status_utime = utime
        self._steps_at_status, self._wall_at_status = steps, wall
        self.notify.watchdog()
