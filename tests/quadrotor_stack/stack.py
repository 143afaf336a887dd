"""The quadrotor stack (px4_link, quadrotor_observer, quadrotor_mpc) in the sim plant, one process.

px4_link's MAVLink goes over real loopback UDP to the plant's PX4 emulator on private ports;
the quadruped is not controlled (it stands where it starts). ``QuadrotorRun`` wraps
:class:`cabletow.sim.closed_loop.ClosedLoop` with the measurements the tests assert on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cabletow import codec, msgs
from cabletow.nodes.px4_link import MAVLINK_RX, MAVLINK_TX, Px4LinkNode, Px4LinkNodeParams
from cabletow.nodes.quadrotor_mpc import QuadrotorMpcNode, QuadrotorMpcNodeParams
from cabletow.nodes.quadrotor_observer import QuadrotorObserverNode, QuadrotorObserverNodeParams
from cabletow.quadrotor.px4_protocol import MavlinkConnection, mavlink_codec, parse_frames
from cabletow.runtime import wire
from cabletow.runtime.node import Inbox, Node, Outputs
from cabletow.sim import scenarios as S
from cabletow.sim.closed_loop import ClosedLoop
from cabletow.sim.full_stack import attach_mavlink
from cabletow.types import PredictedTrajectory

KEEP = ("QUADROTOR_STATE", "QUADROTOR_OBSERVER", "QUADROTOR_COMMAND", "QUADROTOR_TRAJECTORY", "GROUND_TRUTH",
        "FAULT_EVENT", "MISSION_GOAL")


class SyntheticQuadruped(Node):
    """Publishes QUADRUPED_TRAJECTORY like quadruped_mpc (every 30 ms, 0.03 s knots): a CoM
    at ``p0`` moving with ``velocity`` from ``t_start`` on (a stand-in for the quadruped)."""

    name = "synthetic_quadruped"
    outputs = ("QUADRUPED_TRAJECTORY",)

    def __init__(self, p0, velocity=(0.0, 0.0, 0.0), t_start: float = 0.0, knots: int = 16,
                 dt: float = 0.03, stop_after_s: float = float("inf")):
        super().__init__()
        self.p0 = np.asarray(p0, float)
        self.velocity = np.asarray(velocity, float)
        self.t_start = t_start
        self.knots, self.dt = knots, dt
        self.period_s = dt
        self.stop_after_s = stop_after_s
        self.params = None

    def com(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        s = max(0.0, t - self.t_start)
        moving = t >= self.t_start
        return self.p0 + s * self.velocity, (self.velocity if moving else np.zeros(3))

    def step(self, t: float, inbox: Inbox) -> Outputs:
        if t >= self.stop_after_s:
            return {}
        ts = t + self.dt * np.arange(self.knots)
        pv = [self.com(s) for s in ts]
        tr = PredictedTrajectory(t, self.dt, np.array([p for p, _ in pv]), np.array([v for _, v in pv]))
        return {"QUADRUPED_TRAJECTORY": codec.trajectory_to_msg(tr, robot=0)}

    def safe_output(self, t: float, reason: str) -> Outputs:
        return {}


IDEAL_PX4 = {"px4.estimator": "ideal", "px4.thrust_error": 0.0, "px4.battery_sag_per_min": 0.0}
"""The emulated PX4 before issue 19 (its telemetry the truth, its thrust px4_link's curve): these
tests measure the stack's own exactness, so they fly it unless their overrides say otherwise."""
REAL_PX4 = {"px4.estimator": "vision", "px4.thrust_error": 0.08, "px4.battery_sag_per_min": 0.02}
"""The scenario's default PX4 (EKF2 with vision, motors 8 % short, battery sag)."""


@dataclass
class StackConfig:
    overrides: dict = field(default_factory=dict)
    """Scenario overrides (apply_overrides keys), over :data:`IDEAL_PX4`."""
    link: Px4LinkNodeParams = field(default_factory=lambda: Px4LinkNodeParams(calibrate=False))
    observer: QuadrotorObserverNodeParams = field(default_factory=QuadrotorObserverNodeParams)
    mpc: QuadrotorMpcNodeParams = field(default_factory=QuadrotorMpcNodeParams)
    extra_nodes: tuple = ()
    """Nodes stepped before the stack (e.g. a SyntheticQuadruped)."""
    with_mpc: bool = True
    with_observer: bool = True
    record: str | None = None
    """Write the run's LCM traffic to this MCAP file (replay tests)."""


class QuadrotorRun:
    def __init__(self, cfg: StackConfig | None = None) -> None:
        cfg = cfg or StackConfig()
        sc = S.apply_overrides(S.scenario("indoor"), {k: str(v) for k, v in {**IDEAL_PX4, **cfg.overrides}.items()})
        self.scenario = sc
        self.conn = MavlinkConnection("127.0.0.1", 0)
        self.link = Px4LinkNode(cfg.link)
        self.observer = QuadrotorObserverNode(cfg.observer)
        self.mpc = QuadrotorMpcNode(cfg.mpc)
        self.sent: list[tuple[float, object]] = []
        self._parser = mavlink_codec(0, 0)
        self.received: list[tuple[float, object]] = []
        stack = [self.link] + ([self.observer] if cfg.with_observer else []) + ([self.mpc] if cfg.with_mpc else [])
        self.loop = ClosedLoop(sc, [*cfg.extra_nodes, *stack], keep=KEEP,
                               record=cfg.record, px4_remote=self.conn.local_address)
        self.shell = attach_mavlink(self.loop, self.link, self.conn)
        # what px4_link received and sent, parsed back from its MAVLink channels
        for channel, into in ((MAVLINK_RX, self.received), (MAVLINK_TX, self.sent)):
            self.loop.lc.subscribe(channel, self._frames_into(into)).set_queue_capacity(1000)

    def _frames_into(self, into: list):
        def record(channel: str, data: bytes) -> None:
            m = wire.decode(data, msgs.mavlink_frames_t, check_finite=False)
            into.extend((m.utime / 1e6, f) for f in parse_frames(self._parser, bytes(m.data))[0])
        return record

    # ------------------------------------------------------------------ running
    @property
    def t(self) -> float:
        return self.loop.plant.time

    def run(self, seconds: float) -> None:
        self.loop.run(seconds)

    def run_until(self, cond, timeout_s: float, chunk_s: float = 0.1) -> bool:
        end = self.t + timeout_s
        while self.t < end - 1e-9:
            self.loop.run(chunk_s)
            if cond(self):
                return True
        return False

    def close(self) -> None:
        self.loop.close()
        self.conn.close()

    def block_mavlink(self, seconds: float) -> None:
        """Cut MAVLink both ways for ``seconds`` from now (the emulator neither sends nor hears)."""
        self.loop.service.mavlink_blocked_until = self.t + seconds

    def driver_counters(self, name: str):
        return self.loop.driver(name).counters

    # ------------------------------------------------------------------ measurements
    def truth(self) -> list[msgs.ground_truth_t]:
        return self.loop.log["GROUND_TRUTH"]

    @staticmethod
    def body(gt: msgs.ground_truth_t, name: str):
        return next(b for b in gt.bodies if b.name == name)

    @staticmethod
    def cable(gt: msgs.ground_truth_t, robot: str):
        return next(c for c in gt.cables if c.robot == robot)

    def quadrotor_track(self, t0: float, t1: float = float("inf")) -> tuple[np.ndarray, np.ndarray]:
        """(times, positions) of the true quadrotor over [t0, t1] [s, m]."""
        rows = [(g.utime / 1e6, self.body(g, "quadrotor").p) for g in self.truth() if t0 <= g.utime / 1e6 <= t1]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows], float)

    def phase(self) -> str:
        return self.mpc.phase.value


def rms(x: np.ndarray) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(np.sum(x * x, axis=-1))))


def initial_truth(overrides: dict | None = None):
    """Ground truth of the scenario's start layout (no stepping)."""
    from cabletow.sim.plant import Plant
    sc = S.apply_overrides(S.scenario("indoor"), {k: str(v) for k, v in (overrides or {}).items()})
    return Plant(S.plant_params(sc), seed=sc.seed).ground_truth()


def taut_hover_target(delta_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(target quadrotor position, p^d) that puts the quadrotor ``delta_m`` beyond its cable's
    length straight above the payload's attachment, measured from the quadruped's start CoM."""
    g = initial_truth()
    c = g.cable_quadrotor
    tow_offset = np.asarray(g.quadrotor.p_world) - np.asarray(c.robot_end_world_m)  # centre above tow point
    target = np.asarray(c.payload_end_world_m) + np.array([0.0, 0.0, c.rest_length_m + delta_m]) + tow_offset
    return target, np.asarray(g.quadruped_com_world_m) - target


def offset_override(p_d) -> str:
    return ",".join(f"{x:.6f}" for x in p_d)
