"""The sim plant's I/O shell: the MuJoCo :class:`~cabletow.sim.plant.Plant` and the PX4
emulator on LCM and MAVLink, as the time master of a simulated run.

Every control tick (``tick_s``, 2 ms) it publishes the sensors that are due (lidar odometry
with latency, point cloud, ground truth, the operator's mission goal), the ``SIM_CLOCK`` tick
and the low-level state (in lockstep after the clock, so that what a runner waits for comes
after the tick it belongs to; in real time before it). The low-level state is LOW_STATE on the
bus, or with ``quadruped.interface=unitree_udp`` a LowState datagram from the A1 emulator. In
lockstep the plant then waits (bounded) for the tick's command — the ``LOW_CMD`` stamped with
the tick, or the LowCmd datagram whose ``reserve`` word names it — and, on px4_link's ticks,
for the SET_ATTITUDE_TARGET stamped with the tick, before stepping the physics; in real-time
mode it paces itself to the wall clock like hardware.
"""

from __future__ import annotations

import collections
import math
import signal
import threading
import time
from dataclasses import dataclass
from typing import Callable

import lcm
import numpy as np

from cabletow import codec, msgs
from cabletow.params import parse_pairs
from cabletow.runtime import wire
from cabletow.runtime.bus import Bus
from cabletow.runtime.node import to_utime
from cabletow.runtime.profiling import profiled
from cabletow.sim import scenarios as S
from cabletow.sim.a1_emulator import A1Emulator
from cabletow.sim.plant import GroundTruth, Plant, Push
from cabletow.sim.px4_emulator_udp import Px4Emulator
from cabletow.unitree.protocol import LOCAL_PORT, ROBOT_PORT


@dataclass(frozen=True)
class ServiceParams:
    tick_s: float = 0.002
    """Control tick = LOW_STATE period [s] (500 Hz)."""
    px4_link_period_s: float = 0.01
    """px4_link's period: lockstep waits for its setpoint on these ticks [s]."""
    quadruped_odom_period_s: float = 0.1
    """Lidar odometry rate of the quadruped, ~10 Hz [s]."""
    quadruped_odom_latency_s: float = 0.03
    """Lidar odometry latency of the quadruped [s]."""
    quadrotor_odom_period_s: float = 0.02
    """Lidar odometry rate of the quadrotor, ~50 Hz [s]."""
    quadrotor_odom_latency_s: float = 0.01
    cloud_period_s: float = 0.1
    """Point cloud rate [s]."""
    ground_truth_period_s: float = 0.01
    """Ground truth rate [s]."""
    goal_period_s: float = 1.0
    """Mission goal republish period [s]."""
    lockstep_timeout_s: float = 10.0
    """Longest wall-clock wait for a tick's commands before stepping without them [s]."""
    tick_repeat_s: float = 0.5
    """While waiting that long, SIM_CLOCK of the tick is repeated this often (wall) [s]."""
    transport_speed_m_s: float = 0.3
    """Commanded transport speed in the mission goal [m/s]."""
    quadrotor_height_m: float = 1.4
    """Formation flight height in the mission goal [m]."""


class SimPlantService:
    def __init__(self, scenario: S.Scenario, lc: lcm.LCM | Bus, lockstep: bool = True,
                 params: ServiceParams = ServiceParams(), duration_s: float | None = None,
                 px4_bind: tuple[str, int] = ("127.0.0.1", 14580),
                 px4_remote: tuple[str, int] = ("127.0.0.1", 14540),
                 faults: tuple = (), wait_low_cmd: bool = True, wait_mavlink: bool = True,
                 a1_bind: tuple[str, int] = ("127.0.0.1", ROBOT_PORT),
                 a1_remote: tuple[str, int] = ("127.0.0.1", LOCAL_PORT)):
        """faults: :class:`~cabletow.runtime.faults.Fault` of kind ``mavlink-loss`` (MAVLink
        blocked both ways over [t0, t1)) and ``push`` (force ``vector`` on the A1 trunk over
        [t0, t1)); others are ignored. Each is announced on FAULT_EVENT when it starts.
        wait_low_cmd / wait_mavlink: in lockstep, wait for that command source at all (False
        when the launcher runs no quadruped_wbc / px4_link).
        a1_bind / a1_remote: the A1 emulator's address and where it first sends, with
        ``quadruped.interface=unitree_udp`` (then the A1 is reached only through them)."""
        self.scenario = scenario
        self.params = params
        self.lc = lc
        self.lockstep = lockstep
        self.duration_s = scenario.duration_s if duration_s is None else duration_s
        self.plant = Plant(S.plant_params(scenario), seed=scenario.seed)
        self.px4 = Px4Emulator(S.px4_emulator_params(scenario), bind=px4_bind, remote=px4_remote)
        self.a1 = A1Emulator(a1_bind, a1_remote) if scenario.quadruped.interface == "unitree_udp" else None
        self.substeps = max(1, int(round(params.tick_s / self.plant.timestep_s)))
        self.stop_event = threading.Event()
        self.seq: dict[str, int] = collections.defaultdict(int)
        self.pending: list[tuple[float, str, object]] = []  # (publish_at, channel, message)
        self._tick_low_state: bytes | None = None
        """This tick's LOW_STATE as sent (lockstep), for repeating the tick."""
        self._tick_clock = b""
        """This tick's SIM_CLOCK as sent, for repeating the tick byte for byte."""
        self.last_cmd: msgs.low_cmd_t | None = None
        self.cmd_utime = -1
        self.dead: set[str] = set()
        self.counters = collections.Counter()
        self.mavlink_blocked_until = -1.0
        self.faults = tuple(f for f in faults if f.kind in ("mavlink-loss", "push"))
        for f in self.faults:
            if f.kind == "push":
                self.plant.add_push(Push(force_world_n=tuple(f.vector), start_s=f.t0, duration_s=f.t1 - f.t0))
        self._announced: set[str] = set()
        self.never_wait: set[str] = set()
        if not wait_low_cmd:
            self.never_wait.add("LOW_CMD")
        if not wait_mavlink:
            self.never_wait.add("MAVLINK")
        self.controllers: Callable[[int], None] | None = None
        """In-process runs (:mod:`cabletow.sim.closed_loop`): called after each tick's publish
        with its utime, in place of the lockstep wait, to step the controllers synchronously."""
        if self.a1 is None:
            lc.subscribe("LOW_CMD", self._on_low_cmd).set_queue_capacity(2000)

    # -- LCM -------------------------------------------------------------------------------------
    def _on_low_cmd(self, channel: str, data: bytes) -> None:
        try:
            m = wire.decode(data, msgs.low_cmd_t)
        except wire.DecodeError:
            self.counters["low_cmd_rejected"] += 1
            return
        if m.utime >= self.cmd_utime:
            self.last_cmd, self.cmd_utime = m, int(m.utime)
            self.dead.discard("LOW_CMD")

    def _handle(self, timeout_ms: int) -> int:
        """lc.handle_timeout surviving a signal that interrupts the wait (EINTR)."""
        try:
            return self.lc.handle_timeout(int(timeout_ms))
        except OSError:
            return 0

    def publish(self, channel: str, msg) -> bytes:
        msg.seq = self.seq[channel]
        self.seq[channel] += 1
        data = wire.encode(msg)
        self.lc.publish(channel, data)
        return data

    def _publish_fault(self, f, utime: int) -> None:
        m = msgs.fault_event_t()
        m.utime, m.spec, m.kind, m.process = utime, f.spec, "injected", "sim_plant"
        if f.kind == "push":
            m.detail = (f"push {tuple(round(x, 3) for x in f.vector)} N on the quadruped trunk "
                        f"for {f.t1 - f.t0:g} s")
        else:
            m.detail = f"MAVLink blocked both ways until t={f.t1:g} s"
        self.publish("FAULT_EVENT", m)

    # -- sensors ---------------------------------------------------------------------------------
    @staticmethod
    def _due(t: float, period: float) -> bool:
        """Whether sim time ``t`` [s] is on the ``period`` [s] grid, in whole microseconds as
        the ticks are: ``t`` is MuJoCo's float sum of physics steps, whose drift (1e-10 s by
        27 s) outgrows any tolerance taken relative to the period."""
        p = to_utime(period)
        return p > 0 and to_utime(t) % p == 0

    def _odometry(self, robot: str, idx: int) -> msgs.odometry_pose_t:
        pose = self.plant.lidar_pose(robot)
        m = msgs.odometry_pose_t()
        m.utime, m.robot = to_utime(pose.t), idx
        m.p, m.quat = [float(x) for x in pose.p_world], [float(x) for x in pose.quat_wxyz]
        m.position_std = float(self.plant.params.lidar.position_noise_m)
        return m

    def _cloud(self) -> msgs.point_cloud_t:
        cloud = self.plant.point_cloud("quadruped")
        m = msgs.point_cloud_t()
        m.utime, m.robot = to_utime(cloud.t), 0
        m.origin = [float(x) for x in cloud.origin_world]
        m.n = int(cloud.points_world.shape[0])
        m.points = [[float(v) for v in p] for p in cloud.points_world]
        return m

    def _goal(self, t: float) -> msgs.mission_goal_t:
        s = self.scenario
        m = msgs.mission_goal_t()
        m.utime = to_utime(t)
        m.payload_goal = [float(s.goal.x), float(s.goal.y), 0.0]
        m.speed = self.params.transport_speed_m_s
        m.formation_offset = [float(x) for x in s.formation.offset]
        m.quadrotor_height = self.params.quadrotor_height_m
        m.phase = 1
        return m

    def _publish_sensors(self, t: float) -> None:
        p = self.params
        if self._due(t, p.quadruped_odom_period_s):
            self.pending.append((t + p.quadruped_odom_latency_s, "QUADRUPED_ODOM", self._odometry("quadruped", 0)))
        if self._due(t, p.quadrotor_odom_period_s):
            self.pending.append((t + p.quadrotor_odom_latency_s, "QUADROTOR_ODOM", self._odometry("quadrotor", 1)))
        if self._due(t, p.cloud_period_s):
            self.publish("QUADRUPED_CLOUD", self._cloud())
        if self._due(t, p.ground_truth_period_s):
            self.publish("GROUND_TRUTH", ground_truth_to_msg(self.plant.ground_truth()))
        if self._due(t, p.goal_period_s):
            self.publish("MISSION_GOAL", self._goal(t))
        due = [x for x in self.pending if x[0] <= t + 1e-9]
        self.pending = [x for x in self.pending if x[0] > t + 1e-9]
        for _, channel, msg in due:
            self.publish(channel, msg)

    # -- loop ------------------------------------------------------------------------------------
    def tick(self) -> None:
        plant, p = self.plant, self.params
        t = plant.time
        utime = to_utime(t)
        truth = plant.quadrotor_truth()
        self.px4.observe(t, truth, plant.quadrotor_specific_force())
        for f in self.faults:
            if f.t0 <= t + 1e-9 and f.spec not in self._announced:
                self._announced.add(f.spec)
                self._publish_fault(f, utime)
            if f.kind == "mavlink-loss" and f.t0 <= t + 1e-9 < f.t1:
                self.mavlink_blocked_until = max(self.mavlink_blocked_until, f.t1)
        if t >= self.mavlink_blocked_until:
            before = self.px4.last_setpoint_time_boot_ms
            self.px4.poll(t)
            if self.px4.last_setpoint_time_boot_ms > before and "MAVLINK" not in self.never_wait:
                self.dead.discard("MAVLINK")  # px4_link heard again: wait for it again
        else:
            self.px4.conn.receive()  # link down: what px4_link sends is lost
        self.dead |= self.never_wait
        clock = msgs.sim_clock_t()
        clock.utime, clock.tick_us, clock.lockstep = utime, to_utime(p.tick_s), self.lockstep
        # The inputs nobody waits for (odometry, clouds, the goal, ground truth) go before the
        # clock, so every runner has them when it steps this tick. In lockstep the waited-for
        # LOW_STATE goes after the clock, so everything a runner waits for this tick comes after
        # its clock and a message it loses belongs to the newest tick it heard; in realtime it
        # goes before, so a runner stepping on the clock has this tick's state.
        self._publish_sensors(t)
        if not self.lockstep:
            self._send_low_state(utime)
        self._tick_clock = self.publish("SIM_CLOCK", clock)
        if self.lockstep:
            self._tick_low_state = self._send_low_state(utime)
        if self.controllers is not None:
            self.controllers(utime)
            while self._handle(0) > 0:
                pass
            if t >= self.mavlink_blocked_until:
                self.px4.poll(t)
            else:
                self.px4.conn.receive()  # link down: what px4_link sent is lost
        elif self.lockstep:
            self._wait_commands(t, utime)
        else:
            while self._handle(0) > 0:
                pass
            self._poll_a1(t)
        if self.a1 is None and self.last_cmd is not None:
            plant.apply_low_command(codec.low_cmd_from_msg(self.last_cmd), t)
        for k in range(self.substeps):
            ts = plant.time
            thrust, torque = self.px4.update(ts, plant.quadrotor_truth(), plant.quadrotor_specific_force())
            plant.apply_quadrotor_wrench(thrust, torque)
            plant.step(1)

    def _send_low_state(self, utime: int) -> bytes:
        """This tick's low-level state: LOW_STATE on the bus, or a LowState datagram from the
        A1 emulator. Returns what was sent (repeated while the tick waits)."""
        plant = self.plant
        if self.a1 is not None:
            return self.a1.send_state(plant.low_state(), utime)
        return self.publish("LOW_STATE", codec.low_state_to_msg(plant.low_state(), int(plant.motor_mode == "damping")))

    def _repeat_low_state(self) -> None:
        if self._tick_low_state is None:
            return
        if self.a1 is not None:
            self.a1.resend(self._tick_low_state)
        else:
            self.lc.publish("LOW_STATE", self._tick_low_state)

    def _poll_a1(self, t: float) -> None:
        """Hand the motors a command the A1 emulator received, as received at ``t`` (their own
        time-out counts from it)."""
        if self.a1 is not None and self.a1.poll():
            self.plant.apply_low_command(self.a1.low_command(t), t)
            if self.a1.answered_tick == to_utime(t) & 0xFFFFFFFF and "LOW_CMD" not in self.never_wait:
                self.dead.discard("LOW_CMD")  # unitree_link answers the ticks again: wait for it again

    def _need_low_cmd(self, utime: int) -> bool:
        if "LOW_CMD" in self.dead:
            return False
        if self.a1 is not None:
            return self.a1.answered_tick != utime & 0xFFFFFFFF
        return self.cmd_utime < utime

    def _wait_commands(self, t: float, utime: int) -> None:
        deadline = time.monotonic() + self.params.lockstep_timeout_s
        next_repeat = time.monotonic() + self.params.tick_repeat_s
        want_px4 = self._due(t, self.params.px4_link_period_s) and t >= self.mavlink_blocked_until
        while True:
            self._poll_a1(t)
            need_cmd = self._need_low_cmd(utime)
            need_px4 = want_px4 and "MAVLINK" not in self.dead and self.px4.last_setpoint_time_boot_ms < int(round(t * 1000))
            if not (need_cmd or need_px4):
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                if need_cmd:
                    self.dead.add("LOW_CMD")
                if need_px4:
                    self.dead.add("MAVLINK")
                self.counters["lockstep_timeouts"] += 1
                return
            if time.monotonic() >= next_repeat:
                # Still waiting: repeat the tick, so that a process started since (a restart)
                # hears it and the others repeat their outputs of it (see LcmRunner._on_clock);
                # the plant too repeats what it said at the tick: a restarted estimator waits
                # for this tick's LOW_STATE, a restarted px4_link for its telemetry.
                if self._tick_clock:
                    self.lc.publish("SIM_CLOCK", self._tick_clock)  # the same message again, byte for byte
                self._repeat_low_state()
                if need_px4:
                    self.px4.repeat_streams()  # a restarted px4_link waits for the tick's telemetry
                next_repeat = time.monotonic() + self.params.tick_repeat_s
            if need_cmd and self.a1 is not None:
                self.a1.wait(min(0.02, remaining))
            elif need_cmd:
                self._handle(max(1, min(20, int(remaining * 1000))))
            if need_px4:
                before = self.px4.last_setpoint_time_boot_ms
                self.px4.wait_for_input(min(0.02, remaining))
                self.px4.poll(t)
                if self.px4.last_setpoint_time_boot_ms > before:
                    self.dead.discard("MAVLINK")

    def run(self, realtime: bool = False) -> None:
        start_wall = time.monotonic()
        start_sim = self.plant.time
        while not self.stop_event.is_set() and self.plant.time < self.duration_s - 1e-9:
            self.tick()
            if realtime:
                ahead = (self.plant.time - start_sim) - (time.monotonic() - start_wall)
                if ahead > 0:
                    self._handle(max(1, int(ahead * 1000)))

    def close(self) -> None:
        self.px4.close()
        if self.a1 is not None:
            self.a1.close()


def _body(name: str, b, t: float, idx: int) -> msgs.body_pose_t:
    m = msgs.body_pose_t()
    m.utime, m.seq, m.name = to_utime(t), idx, name
    m.p, m.quat = [float(x) for x in b.p_world], [float(x) for x in b.quat_wxyz]
    m.v, m.omega = [float(x) for x in b.v_world], [float(x) for x in b.omega_body]
    return m


def _cable(robot: str, c, t: float, idx: int) -> msgs.cable_state_t:
    m = msgs.cable_state_t()
    m.utime, m.seq, m.robot = to_utime(t), idx, robot
    m.length, m.rest_length, m.taut, m.tension = float(c.length_m), float(c.rest_length_m), bool(c.taut), float(c.tension_n)
    m.force_on_robot = [float(x) for x in c.force_on_robot_world_n]
    m.force_on_payload = [float(x) for x in c.force_on_payload_world_n]
    return m


def ground_truth_to_msg(g: GroundTruth) -> msgs.ground_truth_t:
    m = msgs.ground_truth_t()
    m.utime = to_utime(g.t)
    com = type(g.quadruped_trunk)(g.quadruped_com_world_m, np.array([1.0, 0, 0, 0]),
                                  g.quadruped_com_vel_world_m_s, np.zeros(3))
    bodies = [("quadruped", g.quadruped_trunk), ("quadruped_com", com), ("quadrotor", g.quadrotor),
              ("payload", g.payload)]
    m.n_bodies = len(bodies)
    m.bodies = [_body(n, b, g.t, i) for i, (n, b) in enumerate(bodies)]
    m.n_cables = 2
    m.cables = [_cable("quadruped", g.cable_quadruped, g.t, 0), _cable("quadrotor", g.cable_quadrotor, g.t, 1)]
    m.foot_contact = [bool(c) for c in g.foot_contact]
    m.push_force = [float(x) for x in g.push_force_world_n]
    m.wind_force = [float(x) for x in g.wind_force_world_n]
    m.payload_mass = float(g.payload_mass_kg)
    m.quadruped_fell, m.quadrotor_crashed = bool(g.quadruped_fell), bool(g.quadrotor_crashed)
    return m


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json

    from cabletow.runtime.runner import lcm_url
    ap = argparse.ArgumentParser(prog="cabletow run sim_plant",
                                 description="MuJoCo sim plant: both robots' low-level interfaces (LCM, MAVLink) and the world.")
    ap.add_argument("scenario", nargs="?", default="indoor", choices=S.SCENARIO_NAMES)
    ap.add_argument("--lcm-url", default=lcm_url())
    ap.add_argument("--lockstep", action="store_true", help="physics waits for each tick's commands")
    ap.add_argument("--duration", type=float, default=None, help="sim seconds (default: scenario's; "
                    "run alone without --lockstep: forever)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--scenario-json", default=None, help="full scenario as JSON (launcher)")
    ap.add_argument("--viewer", action="store_true", help="open MuJoCo's passive viewer (needs a display)")
    ap.add_argument("--fault", dest="faults", action="append", default=[], metavar="SPEC",
                    help="mavlink-loss@T1-T2 or push:FX,FY,FZ:DUR@T (repeatable; other kinds ignored)")
    ap.add_argument("--no-wait-low-cmd", action="store_true",
                    help="lockstep: do not wait for LOW_CMD (no quadruped_wbc in this run)")
    ap.add_argument("--no-wait-mavlink", action="store_true",
                    help="lockstep: do not wait for MAVLink setpoints (no px4_link in this run)")
    ap.add_argument("--px4-bind", default="127.0.0.1:14580", metavar="HOST:PORT",
                    help="PX4 emulator's UDP address (default %(default)s)")
    ap.add_argument("--px4-remote", default="127.0.0.1:14540", metavar="HOST:PORT",
                    help="where the PX4 emulator sends (px4_link; default %(default)s)")
    ap.add_argument("--a1-bind", default=f"127.0.0.1:{ROBOT_PORT}", metavar="HOST:PORT",
                    help="A1 emulator's UDP address, with quadruped.interface=unitree_udp (default %(default)s)")
    ap.add_argument("--a1-remote", default=f"127.0.0.1:{LOCAL_PORT}", metavar="HOST:PORT",
                    help="where the A1 emulator sends until it hears unitree_link (default %(default)s)")
    args = ap.parse_args(argv)
    from cabletow.runtime import faults as F
    try:
        fault_list = [F.parse(spec) for spec in args.faults]
    except ValueError as exc:
        ap.error(str(exc))
    sc = S.scenario(args.scenario)
    if args.sets:
        try:
            sc = S.apply_overrides(sc, parse_pairs(args.sets))
        except ValueError as exc:  # ParamError is one
            ap.error(str(exc))
    if args.scenario_json:
        sc = S.apply_overrides(sc, {k: str(v) for k, v in json.loads(args.scenario_json).items()})
    duration = args.duration if args.duration is not None else (sc.duration_s if args.lockstep else math.inf)
    svc = SimPlantService(sc, Bus(args.lcm_url), lockstep=args.lockstep, duration_s=duration,
                          px4_bind=_host_port(args.px4_bind), px4_remote=_host_port(args.px4_remote),
                          faults=tuple(fault_list), wait_low_cmd=not args.no_wait_low_cmd,
                          wait_mavlink=not args.no_wait_mavlink,
                          a1_bind=_host_port(args.a1_bind), a1_remote=_host_port(args.a1_remote))
    signal.signal(signal.SIGINT, lambda *_: svc.stop_event.set())
    signal.signal(signal.SIGTERM, lambda *_: svc.stop_event.set())
    viewer = None
    if args.viewer:
        import mujoco.viewer
        viewer = mujoco.viewer.launch_passive(svc.plant.model, svc.plant.data)
    try:
        with profiled("sim_plant"):
            svc.run(realtime=not args.lockstep)
    finally:
        if viewer is not None:
            viewer.close()
        svc.close()
    return 0


def _host_port(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host or "0.0.0.0", int(port)
