"""What acts on the robots and the payload: the A1's motor drivers and the two cables.

* Motors (Unitree style): ``tau = tau_ff + kp (q_des - q) + kd (dq_des - dq)`` from the latest
  command, a PD hold of the stand posture before the first command, damping mode
  ``tau = -kd_damp · dq`` once commands stop; the torque available in the direction of motion
  falls to zero at the speed limit and all torques are clamped to ±MOTOR_TORQUE_LIMIT_NM
  (:func:`motor_torque`).
* Cables: a rigid cable is a tendon length limit, its tension the limit constraint's force; an
  elastic one is a spring with a dead band up to its length L, damped only while taut
  (:func:`cable_tension`, :func:`damp_taut_cables`). The world builds both
  (:mod:`cabletow.sim.world`).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from cabletow.models import a1
from cabletow.sim import world as W
from cabletow.sim.plant.params import LowLevelParams
from cabletow.types import LowCommand

def motor_torque(
    mode: str,
    cmd: LowCommand | None,
    q: np.ndarray,
    dq: np.ndarray,
    p: LowLevelParams,
) -> np.ndarray:
    """Motor torques [N·m] (12,), Unitree order, of the A1 drivers in ``mode``
    ("normal": Unitree PD law with ``cmd``; "hold": PD to the stand posture; "damping"),
    derated near the speed limit and clamped to ±MOTOR_TORQUE_LIMIT_NM. Non-finite results
    fall back to damping."""
    if mode == "normal" and cmd is not None:
        tau = cmd.tau_ff + cmd.kp * (cmd.q_des - q) + cmd.kd * (cmd.dq_des - dq)
    elif mode == "hold":
        tau = p.hold_kp_nm_rad * (a1.STAND_JOINT_POSITIONS_RAD - q) - p.hold_kd_nm_s_rad * dq
    else:
        tau = -p.damping_kd_nm_s_rad * dq
    if not np.isfinite(tau).all():
        tau = -p.damping_kd_nm_s_rad * np.nan_to_num(dq)
    lim = a1.MOTOR_TORQUE_LIMIT_NM
    speed = np.abs(dq)
    if speed.max() > p.derate_start_rad_s:
        span = max(p.velocity_limit_rad_s - p.derate_start_rad_s, 1e-9)
        avail = lim * np.clip((p.velocity_limit_rad_s - speed) / span, 0.0, 1.0)
        tau = np.where(tau * dq > 0.0, np.clip(tau, -avail, avail), tau)
    return np.clip(tau, -lim, lim)


def stand_hold_command(t: float, kp: float = 60.0, kd: float = 2.0) -> LowCommand:
    """A PD hold of the stand posture (kp [N·m/rad], kd [N·m·s/rad]) as a LowCommand."""
    return LowCommand(t=t, q_des=a1.STAND_JOINT_POSITIONS_RAD.copy(), kp=np.full(12, kp),
                      kd=np.full(12, kd))


def cable_tension(m: mujoco.MjModel, d: mujoco.MjData, idx: W.WorldIndex, name: str) -> float:
    """Tension of cable ``name`` in the last step [N] (pull only; 0 when slack or non-finite):
    a rigid cable's tendon limit-constraint force in ``d.efc_force``; an elastic one's spring
    and damper, k (l - L) + c dl/dt beyond its length L, at the state the step's forces were
    computed at (``d.ten_length``, ``d.ten_velocity``)."""
    tid = idx.cable_tendons[name]
    if m.tendon_limited[tid]:
        n = d.nefc
        rows = (d.efc_type[:n] == mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON) & (d.efc_id[:n] == tid)
        tension = float(np.sum(np.maximum(d.efc_force[:n][rows], 0.0)))
    else:
        stretch = float(d.ten_length[tid]) - float(m.tendon_lengthspring[tid, 1])
        tension = 0.0 if stretch <= 0.0 else max(0.0, float(m.tendon_stiffness[tid]) * stretch
                                                  + float(m.tendon_damping[tid]) * float(d.ten_velocity[tid]))
    return tension if math.isfinite(tension) else 0.0


def rest_length(m: mujoco.MjModel, tid: int) -> float:
    """Length L of a cable tendon [m]: where its limit or its spring's dead band ends."""
    return float(m.tendon_range[tid, 1] if m.tendon_limited[tid] else m.tendon_lengthspring[tid, 1])


def cable_direction(kin: mujoco.MjData, idx: W.WorldIndex, name: str
                    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(robot end, payload end, length [m], unit vector robot -> payload) of cable ``name``
    from the end sites in ``kin``, world [m]."""
    s_robot, s_payload = idx.cable_sites[name]
    a, b = kin.site_xpos[s_robot].copy(), kin.site_xpos[s_payload].copy()
    diff = b - a
    length = float(np.linalg.norm(diff))
    return a, b, length, (diff / length if length > 1e-9 else np.zeros(3))


def taut_damping(cp: W.CableParams, idx: W.WorldIndex) -> dict[int, float]:
    """Elastic cables: tendon id -> its damping while taut [N·s/m] (empty for rigid cables)."""
    return {} if cp.model != "elastic" else {
        idx.cable_tendons[W.CABLE_QUADRUPED]: cp.quadruped_damping_n_s_m,
        idx.cable_tendons[W.CABLE_QUADROTOR]: cp.quadrotor_damping_n_s_m}


def damp_taut_cables(m: mujoco.MjModel, d: mujoco.MjData, damping: dict[int, float]) -> None:
    """An elastic cable's damper acts only while it is taut (a slack line damps nothing):
    MuJoCo's tendon damping (``damping``: tendon id -> [N·s/m]) is switched on for the step
    when the cable was beyond its length at the last step's state (1 ms earlier)."""
    for tid, c in damping.items():
        m.tendon_damping[tid] = c if d.ten_length[tid] > m.tendon_lengthspring[tid, 1] else 0.0
