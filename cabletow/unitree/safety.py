"""Safety at the A1's motors: what unitree_link applies to every command before it leaves.

* **Limits.** Position targets within the URDF's joint range, velocity targets within the
  motors' ±21 rad/s, feed-forward torque within ±33.5 N·m, gains within ``kp_max``/``kd_max``.
  A non-finite value is no command at all.
* **A stale or missing command** (the WBC died, stalls, or sent garbage) becomes damping
  (kp = 0, kd = ``damping_kd_nm_s_rad``, no feed-forward), as Unitree's own protection does, at
  the first step where the newest command is older than ``command_timeout_s``.
* **A ramp, never a jump**: when commands (re)start, after start-up or damping, the position
  targets move from the pose the joints hold at that moment to the commanded ones over
  ``ramp_s`` (within the joint range), and the velocity targets scale up alike. The first
  command's PD torque is then only its velocity term (-kd dq), no pull towards a distant pose;
  the feed-forward torque (the controller's gravity compensation, which the stance legs need
  at once) is applied as commanded, within its limit.

:class:`MotorSafety` is pure: it turns (time, newest command, measured joints) into the
command to send, and remembers only its mode and the ramp's start.
"""

from __future__ import annotations

import collections

import numpy as np

from cabletow.models import a1
from cabletow.params import param, parameters
from cabletow.types import LowCommand

TIME_EPS_S = 1e-9
"""Float sums of µs stamps: a command exactly ``command_timeout_s`` old is still in time [s]."""
START, DAMPING, RAMP, NORMAL = "start", "damping", "ramp", "normal"
"""Modes: no command yet (damping), damping after commands stopped, ramping in, commanded."""


@parameters
class MotorSafetyParams:
    """Limits, damping and ramp applied to every command at the A1's motors."""

    command_timeout_s: float = param(0.02, "s", (0.004, 0.5))
    """A newest LOW_CMD older than this means the WBC is gone: damping (10 WBC periods)."""
    damping_kd_nm_s_rad: float = param(5.0, "N m s/rad", (0.5, 20.0))
    """Velocity gain of damping (the sim plant's own protection uses 5)."""
    ramp_s: float = param(0.5, "s", (0.0, 10.0))
    """Ramp of the position targets when commands (re)start."""
    torque_limit_nm: float = param(a1.MOTOR_TORQUE_LIMIT_NM, "N m", (0.0, a1.MOTOR_TORQUE_LIMIT_NM))
    """|feed-forward torque| bound (the A1 motor's peak)."""
    velocity_limit_rad_s: float = param(a1.MOTOR_VELOCITY_LIMIT_RAD_S, "rad/s", (0.0, a1.MOTOR_VELOCITY_LIMIT_RAD_S))
    """|velocity target| bound."""
    kp_max_nm_rad: float = param(150.0, "N m/rad", (0.0, 1000.0))
    """Position gain bound."""
    kd_max_nm_s_rad: float = param(10.0, "N m s/rad", (0.0, 100.0))
    """Velocity gain bound."""


def damping(t: float, params: MotorSafetyParams) -> LowCommand:
    return LowCommand(t, np.zeros(12), np.zeros(12), np.zeros(12), np.zeros(12),
                      np.full(12, params.damping_kd_nm_s_rad))


class MotorSafety:
    def __init__(self, params: MotorSafetyParams = MotorSafetyParams()):
        self.params = params
        self.lower, self.upper = a1.joint_position_limits()
        self.mode = START
        self.ramp_t0 = 0.0
        self.ramp_q0 = np.zeros(12)
        self.counts: collections.Counter = collections.Counter()
        """Commands clamped per limit (``clamped_q``, ...), damping entries (``damping_entries``)."""

    def command(self, t: float, cmd: LowCommand | None, q: np.ndarray | None) -> LowCommand:
        """What to send at ``t`` [s] given the newest command (None: none valid) and the measured
        joint positions (None: no state from the robot yet)."""
        p = self.params
        usable = cmd is not None and q is not None and t - cmd.t <= p.command_timeout_s + TIME_EPS_S and _finite(cmd)
        if not usable:
            if self.mode in (RAMP, NORMAL):
                self.mode = DAMPING
                self.counts["damping_entries"] += 1
            return damping(t, p)
        assert cmd is not None and q is not None
        if self.mode in (START, DAMPING):
            self.mode, self.ramp_t0, self.ramp_q0 = RAMP, t, np.asarray(q, float).copy()
        limited = self._limit(cmd)
        alpha = 1.0 if p.ramp_s <= 0.0 else min(1.0, max(0.0, (t - self.ramp_t0) / p.ramp_s))
        if alpha >= 1.0:
            self.mode = NORMAL
            return LowCommand(t, limited.tau_ff, limited.q_des, limited.dq_des, limited.kp, limited.kd)
        q_des = np.clip(self.ramp_q0 + alpha * (limited.q_des - self.ramp_q0), self.lower, self.upper)
        return LowCommand(t, limited.tau_ff, q_des, alpha * limited.dq_des, limited.kp, limited.kd)

    def force_damping(self) -> None:
        """Damp from now on (the caller sends :func:`damping`); the next command ramps in."""
        if self.mode in (RAMP, NORMAL):
            self.counts["damping_entries"] += 1
        self.mode = DAMPING

    def _limit(self, c: LowCommand) -> LowCommand:
        p = self.params
        out = []
        for name, value, lo, hi in (
                ("q", c.q_des, self.lower, self.upper),
                ("dq", c.dq_des, -p.velocity_limit_rad_s, p.velocity_limit_rad_s),
                ("tau", c.tau_ff, -p.torque_limit_nm, p.torque_limit_nm),
                ("kp", c.kp, 0.0, p.kp_max_nm_rad),
                ("kd", c.kd, 0.0, p.kd_max_nm_s_rad)):
            v = np.asarray(value, float)
            clipped = np.clip(v, lo, hi)
            if np.any(clipped != v):
                self.counts[f"clamped_{name}"] += 1
            out.append(clipped)
        q_des, dq_des, tau_ff, kp, kd = out
        return LowCommand(c.t, tau_ff, q_des, dq_des, kp, kd)


def _finite(c: LowCommand) -> bool:
    return bool(np.all(np.isfinite(np.concatenate([c.tau_ff, c.q_des, c.dq_des, c.kp, c.kd]))))
