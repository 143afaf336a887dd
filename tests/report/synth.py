"""A hand-built MCAP log whose summary figures are known exactly (see :data:`EXPECTED`).

Timeline (sim time, GROUND_TRUTH at 100 Hz for 0..10 s, recorded at half real-time speed):

* The quadruped CoM stands at (0.5, 0, 0.3) until 2 s, walks +x at 0.3 m/s until 8 s, then
  stands at (2.3, 0, 0.3). The trunk is 2 cm ahead of the CoM.
* QUADRUPED_PLAN every 30 ms with t0 on the ground-truth grid: p_ref = CoM + (0, 0.5, 0)
  before the walk (constant), CoM + (0, 0.05, 0) from 2.01 s on -> towing phase 2.01..8.01 s,
  track RMS 0.05 m (0.5 m outside the phase, which must not count).
* MISSION_GOAL: payload goal (1.4, 0.4), p^d = (0.6, 0, -1.4), phase 1, and phase 2 at 9.5 s.
* Quadrotor = CoM - p^d + e: e = (0, 0, 0.5) before towing, (0.06, 0.08, 0) while towing
  (formation RMS 0.1), (0, 0.02, 0) after (hover RMS 0.02); from 9.5 s it sits at (2, 1, 2.5),
  right above the wall (which must be ignored there).
* Wall centre (2.0, 1.0), size (0.2, 1.0, 2.0) (scenario record).
* Cables (towing only): quadruped force_on_robot (-20, 0, 5) N, quadrotor (-2, 0, -8) N; the
  sim plant's quadrotor mass is 2.0 kg (cabletow.params).
* QUADRUPED_OBSERVER at 500 Hz: truth + (1, 2, 2) on the ground-truth grid (error 3 N), junk
  (+100 N) in between (must not be matched). QUADROTOR_OBSERVER at 100 Hz, 4 ms after each
  ground-truth sample: truth / m + (0.3, 0.4, 0) (error 0.5 m/s^2).
* STATUS_QUADRUPED_MPC: pid 100 for 0..4 s, restarted as pid 200 (seq from 0) for 4.5..10 s;
  STATUS_QUADROTOR_MPC: pid 300.
* BASE_STATE at 100 Hz with seq 50..52 missing (3 dropped) and seq 80 garbled in the log (one
  undecodable, not a drop); one JUNK message of unknown type (undecodable).
* FAULT_EVENT from two publishers (launcher, quadruped_wbc).
* QUADRUPED_TRAJECTORY every 30 ms with nothing between 6.0 and 6.51 s; QUADROTOR_TRAJECTORY
  every 10 ms.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

from cabletow import msgs
from cabletow.mcaplog.writer import McapLcmWriter
from cabletow.runtime import wire

WALL_BASE_NS = 1_700_000_000_000_000_000
DURATION_S = 10.0
TOW_START_S, TOW_END_S = 2.01, 8.01
PD = np.array([0.6, 0.0, -1.4])
GOAL = (1.4, 0.4, 0.1)
WALL = {"center": (2.0, 1.0), "size": (0.2, 1.0, 2.0)}
QR_MASS = 2.0
F_QP = np.array([-20.0, 0.0, 5.0])
F_QR = np.array([-2.0, 0.0, -8.0])


def us(t: float) -> int:
    return int(round(t * 1e6))


def towing(t: float) -> bool:
    return TOW_START_S - 1e-9 <= t <= TOW_END_S + 1e-9


def com(t: float) -> np.ndarray:
    return np.array([0.5 + 0.3 * min(max(t - 2.0, 0.0), 6.0), 0.0, 0.3])


def quadrotor(t: float) -> np.ndarray:
    if t >= 9.5 - 1e-9:
        return np.array([2.0, 1.0, 2.5])
    if t < TOW_START_S - 1e-9:
        e = np.array([0.0, 0.0, 0.5])
    elif towing(t):
        e = np.array([0.06, 0.08, 0.0])
    else:
        e = np.array([0.0, 0.02, 0.0])
    return com(t) - PD + e


def quat_axis(axis: int, deg: float) -> list[float]:
    q = [math.cos(math.radians(deg) / 2), 0.0, 0.0, 0.0]
    q[1 + axis] = math.sin(math.radians(deg) / 2)
    return q


def _body(name: str, p: np.ndarray, quat: list[float], t: float, i: int) -> msgs.body_pose_t:
    b = msgs.body_pose_t()
    b.utime, b.seq, b.name = us(t), i, name
    b.p, b.quat = [float(x) for x in p], quat
    return b


def _cable(robot: str, f: np.ndarray, on: bool, t: float, i: int) -> msgs.cable_state_t:
    c = msgs.cable_state_t()
    c.utime, c.seq, c.robot = us(t), i, robot
    c.taut = on
    c.tension = float(np.linalg.norm(f)) if on else 0.0
    c.force_on_robot = [float(x) for x in (f if on else np.zeros(3))]
    return c


def ground_truth(t: float, k: int, fell: bool = False) -> msgs.ground_truth_t:
    m = msgs.ground_truth_t()
    m.utime, m.seq = us(t), k
    quat = quat_axis(0, 12.0) if abs(t - 5.0) < 1e-9 else quat_axis(1, 5.0)
    pc = com(t)
    m.bodies = [_body("quadruped", pc + [0.02, 0, 0], quat, t, 0),
                _body("quadruped_com", pc, [1.0, 0, 0, 0], t, 1),
                _body("quadrotor", quadrotor(t), [1.0, 0, 0, 0], t, 2),
                _body("payload", pc - [1.2, 0, 0.2], [1.0, 0, 0, 0], t, 3)]
    m.n_bodies = 4
    on = towing(t)
    m.cables = [_cable("quadruped", F_QP, on, t, 0), _cable("quadrotor", F_QR, on, t, 1)]
    m.n_cables = 2
    m.push_force = [0.0, 40.0, 0.0] if 5.0 <= t < 5.3 else [0.0, 0.0, 0.0]
    m.payload_mass = 1.5
    m.quadruped_fell = fell
    return m


def metadata(scenario_encoding: str = "json") -> dict[str, dict[str, str]]:
    sc = {"name": "obstacle", "duration_s": DURATION_S,
          "goal": {"x": GOAL[0], "y": GOAL[1]},
          "formation": {"offset": list(PD)},
          "obstacle": {"enabled": True, "x": WALL["center"][0], "y": WALL["center"][1],
                       "size": list(WALL["size"])}}
    if scenario_encoding == "json":
        rec = {"json": json.dumps(sc)}
    else:  # flattened dotted keys
        rec = {"name": "obstacle", "duration_s": str(DURATION_S), "goal.x": str(GOAL[0]),
               "goal.y": str(GOAL[1]), "formation.offset": json.dumps(list(PD)),
               "obstacle.enabled": "true", "obstacle.x": "2.0", "obstacle.y": "1.0",
               "obstacle.size": "[0.2, 1.0, 2.0]"}
    return {
        "cabletow.run": {"scenario": "obstacle", "duration_s": str(DURATION_S), "seed": "3",
                         "lockstep": "true", "interrupted": "false",
                         "faults": json.dumps(["kill:quadruped_mpc@4", "drop:BASE_STATE:0.5@2-3",
                                               "nan:QUADRUPED_PLAN@20"])},
        "cabletow.scenario": rec,
        "cabletow.params": {"sim_plant": json.dumps({"world": {"quadrotor": {"mass_kg": QR_MASS}}}),
                            "quadrotor_mpc": json.dumps({"model": {"mass_kg": 1.8}})},
    }


def _status(t: float, seq: int, pid: int, process: str, p50: float, p99: float,
            misses: int, dec: int, nonfinite: int, starting: bool) -> msgs.node_status_t:
    s = msgs.node_status_t()
    s.utime, s.seq, s.process, s.pid = us(t), seq, process, pid
    s.state = 0 if starting else 1
    if not starting:
        s.steps = 10
        s.step_p50_ms, s.step_p99_ms, s.step_max_ms = p50, p99, p99 + 1.0
    s.deadline_misses, s.decode_errors, s.nonfinite = misses, dec, nonfinite
    return s


def _fault(t: float, seq: int, spec: str, kind: str, process: str, detail: str) -> msgs.fault_event_t:
    f = msgs.fault_event_t()
    f.utime, f.seq, f.spec, f.kind, f.process, f.detail = us(t), seq, spec, kind, process, detail
    return f


def _traj(t: float, seq: int, robot: int) -> msgs.predicted_trajectory_t:
    m = msgs.predicted_trajectory_t()
    m.utime, m.seq, m.robot, m.t0_utime, m.dt, m.n = us(t), seq, robot, us(t), 0.1, 1
    m.p, m.v = [[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]]
    return m


def events(fell_at: float | None = None) -> list[tuple[int, str, bytes]]:
    """All messages as (utime, channel, payload), unsorted."""
    out: list[tuple[int, str, bytes]] = []

    def add(t: float, ch: str, m: object) -> None:
        out.append((us(t), ch, wire.encode(m)))  # type: ignore[attr-defined]

    n_gt = int(round(DURATION_S * 100))
    for k in range(n_gt + 1):
        t = k * 0.01
        add(t, "GROUND_TRUTH", ground_truth(t, k, fell=fell_at is not None and t >= fell_at))
        # quadrotor observer 4 ms after the ground truth it matches
        o = msgs.quadrotor_observer_t()
        o.utime, o.seq = us(t) + 4000, k
        truth = F_QR / QR_MASS if towing(t) else np.zeros(3)
        o.tau_2 = [float(x) for x in truth + [0.3, 0.4, 0.0]]
        out.append((o.utime, "QUADROTOR_OBSERVER", wire.encode(o)))
        # BASE_STATE: seq gap 50..52 (not published), seq 80 garbled in the log
        if k not in (50, 51, 52):
            b = msgs.base_state_t()
            b.utime, b.seq = us(t), k
            data = wire.encode(b)
            if k == 80:
                data = data[:40]
            out.append((us(t), "BASE_STATE", data))
        add(t, "QUADROTOR_TRAJECTORY", _traj(t, k, 1))
    for k in range(int(round(DURATION_S * 500)) + 1):
        t = k * 0.002
        o = msgs.quadruped_observer_t()
        o.utime, o.seq = us(t), k
        on_grid = k % 5 == 0
        truth = F_QP if towing(round(t, 6)) else np.zeros(3)
        err = np.array([1.0, 2.0, 2.0]) if on_grid else np.array([100.0, 0.0, 0.0])
        o.force_world = [float(x) for x in truth + err]
        o.enabled = o.valid = True
        add(t, "QUADRUPED_OBSERVER", o)
    seq_traj = 0
    for k in range(int(round(DURATION_S / 0.03)) + 1):
        t0 = k * 0.03
        p = msgs.quadruped_plan_t()
        p.utime, p.seq, p.t0_utime, p.dt, p.n = k * 30000, k, k * 30000, 0.03, 1
        c = com(t0)
        p.x = [[0.0] * 3 + [float(v) for v in c] + [0.0] * 18]
        p.u, p.contact, p.foot_pos, p.foot_vel = [[0.0] * 24], [[True] * 4], [[0.0] * 12], [[0.0] * 12]
        offset = 0.5 if t0 < TOW_START_S - 1e-9 else 0.05
        p.p_ref = [float(c[0]), float(c[1] + offset), float(c[2])]
        out.append((k * 30000, "QUADRUPED_PLAN", wire.encode(p)))
        if not (6.0 + 1e-9 < t0 < 6.5):
            out.append((k * 30000, "QUADRUPED_TRAJECTORY", wire.encode(_traj(t0, seq_traj, 0))))
            seq_traj += 1
    for k, tg in enumerate([float(i) for i in range(10)] + [9.5]):
        g = msgs.mission_goal_t()
        g.utime, g.seq = us(tg), k
        g.payload_goal, g.speed = list(GOAL), 0.3
        g.formation_offset, g.quadrotor_height = [float(x) for x in PD], 1.4
        g.phase = 2 if tg >= 9.5 else 1
        add(tg, "MISSION_GOAL", g)
    # status: quadruped_mpc pid 100 (0..4 s) then pid 200 (4.5..10 s); quadrotor_mpc pid 300
    for i in range(9):
        t = 0.5 * i
        add(t, "STATUS_QUADRUPED_MPC", _status(t, i, 100, "quadruped_mpc", 2.0, 5.0 + i,
                                               misses=i, dec=min(i, 3), nonfinite=1 if i else 0,
                                               starting=i == 0))
    for i in range(12):
        t = 4.5 + 0.5 * i
        add(t, "STATUS_QUADRUPED_MPC", _status(t, i, 200, "quadruped_mpc", 4.0, 20.0 + i,
                                               misses=min(i, 2), dec=2 if i else 0, nonfinite=0,
                                               starting=i == 0))
    for i in range(21):
        t = 0.5 * i
        add(t, "STATUS_QUADROTOR_MPC", _status(t, i, 300, "quadrotor_mpc", 1.0, 3.0,
                                               misses=0, dec=1 if i else 0, nonfinite=0,
                                               starting=i == 0))
    # faults: two publishers, each with its own seq
    add(2.0, "FAULT_EVENT", _fault(2.0, 0, "drop:BASE_STATE:0.5@2-3", "injected", "quadruped_observer", "drop 50%"))
    add(4.0, "FAULT_EVENT", _fault(4.0, 0, "kill:quadruped_mpc@4", "injected", "launcher", "SIGKILL"))
    add(4.1, "FAULT_EVENT", _fault(4.1, 0, "kill:quadruped_mpc@4", "detected", "quadruped_wbc", "plan stale"))
    add(4.12, "FAULT_EVENT", _fault(4.12, 1, "", "fallback", "quadruped_wbc", "stand"))
    add(4.6, "FAULT_EVENT", _fault(4.6, 1, "kill:quadruped_mpc@4", "recovered", "launcher", "restarted"))
    out.append((us(3.0), "JUNK", b"\x01\x02\x03\x04\x05\x06\x07\x08" + b"\x00" * 16))
    return out


def write_log(path: str | pathlib.Path, meta: dict[str, dict[str, str]] | None = None,
              evs: list[tuple[int, str, bytes]] | None = None, realtime_factor: float = 0.5) -> pathlib.Path:
    """Write the log (messages sorted by sim time, received at ``realtime_factor`` speed)."""
    evs = events() if evs is None else evs
    evs = sorted(evs, key=lambda e: e[0])
    w = McapLcmWriter(path, metadata() if meta is None else meta)
    for utime, ch, data in evs:
        w.write(ch, data, WALL_BASE_NS + int(round(utime * 1000 / realtime_factor)))
    return w.close()


def count_messages() -> int:
    return len(events())


def quadruped_trajectory_times() -> list[float]:
    return [k * 0.03 for k in range(int(round(DURATION_S / 0.03)) + 1)
            if not (6.0 + 1e-9 < k * 0.03 < 6.5)]


def expected() -> dict[str, float]:
    """Figures computed by hand from the construction above."""
    def box_xy(x: float, y: float) -> float:
        (cx, cy), (sx, sy, _) = WALL["center"], WALL["size"]
        dx = max(abs(x - cx) - sx / 2, 0.0)
        dy = max(abs(y - cy) - sy / 2, 0.0)
        return math.hypot(dx, dy)

    p99_qp = list(range(6, 14)) + list(range(21, 32))  # timed p99 reports of quadruped_mpc
    return {
        "track_rms_m": 0.05,
        "formation_rms_m": 0.1,
        "hover_rms_m": 0.02,
        "final_error_m": math.hypot(1.4 - (2.3 - 1.2), 0.4),
        "min_separation_m": math.sqrt(0.56 ** 2 + 0.08 ** 2 + 1.4 ** 2),
        "quadruped_clearance_m": 0.5,
        "quadrotor_clearance_m": box_xy(2.3 - 0.6 + 0.06, 0.08),
        "max_tilt_deg": 12.0,
        "qp_err": 3.0,
        "qp_truth": float(np.linalg.norm(F_QP)),
        "qr_err": 0.5,
        "qr_truth": float(np.linalg.norm(F_QR)) / QR_MASS,
        "p99_qp": float(np.percentile(p99_qp, 99)),
    }
