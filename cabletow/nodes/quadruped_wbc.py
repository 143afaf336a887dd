"""quadruped_wbc: the MPC's plan to joint torques with the full rigid-body dynamics (500 Hz).

Declared safe behaviours: a plan older than ``plan_max_age_s`` (3 MPC periods) ->
hold a stand (PD to the stand posture with gravity compensation); a stale base state -> damping
(Unitree's protection); a failed QP -> the WBC's own gravity-compensation fallback. Leaving a
fallback, the command is blended from the fallback's over ``blend_s`` so a restarted MPC (or a
restarted WBC) does not make the joints jump. A transition blends over ``blend_s`` or the time
spent in the state being left, whichever is shorter: a one-tick glitch (one state sample
missing) is undone in one tick instead of leaving the robot half-damped for ``blend_s``.
"""

from __future__ import annotations

import numpy as np

from cabletow import codec
from cabletow.quadruped.kinematics import GRAVITY_M_S2
from cabletow.nodes.events import FAULT_EVENT, FallbackEvents
from cabletow.params import param, parameters
from cabletow.quadruped.wbc import (SafeParams, WbcParams, WholeBodyController, damping_command, gravity_torques,
                                    stand_command)
from cabletow.runtime.node import Inbox, Input, Node, Outputs
from cabletow.types import LowCommand

BASE_STATE, PLAN, LOW_CMD, GRF = "BASE_STATE", "QUADRUPED_PLAN", "LOW_CMD", "QUADRUPED_GRF"


@parameters
class QuadrupedWbcNodeParams:
    period_s: float = param(0.002, "s", (1e-4, 0.1))
    """Step period (500 Hz)."""
    state_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older base state: damping. A younger one that is late (a slow or delayed link) is
    carried forward to the step time at its velocities (latency compensation)."""
    mpc_period_s: float = param(0.03, "s", (1e-3, 1.0))
    """The MPC's period: in lockstep the WBC waits for the plan of each MPC tick."""
    plan_max_age_s: float = param(0.09, "s", (1e-3, 10.0))
    """Older plan (3 MPC periods): hold a stand."""
    blend_s: float = param(0.2, "s", (0.0, 2.0), tunable=True)
    """Blend from a fallback's command back to the nominal one over this time."""
    wbc: WbcParams = WbcParams()
    """The whole-body QP: gains, weights, limits."""
    safe: SafeParams = SafeParams()
    """The safe behaviours (stand, damping)."""


def blend(a: LowCommand, b: LowCommand, alpha: float) -> LowCommand:
    """(1 - alpha) a + alpha b, field by field (alpha in [0, 1])."""
    mix = lambda x, y: (1.0 - alpha) * np.asarray(x) + alpha * np.asarray(y)  # noqa: E731
    return LowCommand(b.t, mix(a.tau_ff, b.tau_ff), mix(a.q_des, b.q_des), mix(a.dq_des, b.dq_des),
                      mix(a.kp, b.kp), mix(a.kd, b.kd))


class QuadrupedWbcNode(Node):
    name = "quadruped_wbc"
    outputs = (LOW_CMD, GRF, FAULT_EVENT)

    def __init__(self, params: QuadrupedWbcNodeParams = QuadrupedWbcNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.inputs = (
            Input(BASE_STATE, params.state_max_age_s, period_s=params.period_s),
            Input(PLAN, params.plan_max_age_s, period_s=params.mpc_period_s),
        )
        self.wbc = WholeBodyController(params.wbc, safe=params.safe)
        self.events = FallbackEvents(self.name)
        self.last_command: LowCommand | None = None
        self._blend_from: LowCommand | None = None
        self._blend_start = 0.0
        self._blend_len = 0.0
        """Length of the blend in progress [s]."""
        self._state_since = 0.0
        """When the current fallback (or normal control, "") began [s]."""
        self.status = ""
        self.n_qp_failures = 0
        self._plan_msg = None
        self._plan = None

    def step(self, t: float, inbox: Inbox) -> Outputs:
        base_msg, plan_msg = inbox.get(BASE_STATE), inbox.get(PLAN)
        if base_msg is None:
            return self._emit(t, damping_command(t, self.params.safe), None, "damp_no_state")
        base = codec.base_state_from_msg(base_msg)
        if t - base.t > 0.5 * self.params.period_s:
            base = base.extrapolated(t)  # late state: predict it to now rather than act on the past
        if self.last_command is None:
            # First command of this process (start-up or a restart mid-gait): hold the joints
            # where they are and blend from there, so a leg in the air is not slammed down.
            self._blend_from, self._blend_start = self._hold_here(t, base), t
            self._blend_len, self._state_since = self.params.blend_s, t
        if plan_msg is None:
            cmd = stand_command(base, self.params.safe, self.wbc.kin)
            # The stand command carries the weight on all four feet.
            forces = np.zeros((4, 3))
            forces[:, 2] = self.wbc.kin.mass_kg * GRAVITY_M_S2 / 4.0
            return self._emit(t, LowCommand(t, cmd.tau_ff, cmd.q_des, cmd.dq_des, cmd.kp, cmd.kd),
                              forces, "stand_no_plan", np.ones(4, bool))
        if plan_msg is not self._plan_msg:  # a new plan comes at 33 Hz: convert it once
            self._plan_msg, self._plan = plan_msg, codec.plan_from_msg(plan_msg)
        res = self.wbc.step(t, base, self._plan)
        self.status = res.status
        if not res.ok:
            self.n_qp_failures += 1
        return self._emit(t, res.command, res.contact_forces_world, "" if res.ok else f"wbc_{res.status}",
                          base.contact)

    def _emit(self, t: float, cmd: LowCommand, forces: np.ndarray | None, fallback: str,
              contact: np.ndarray | None = None) -> Outputs:
        if fallback != self.fallback and self.last_command is not None:
            remaining = self._blend_len - (t - self._blend_start) if self._blend_from is not None else 0.0
            self._blend_from, self._blend_start = self.last_command, t
            self._blend_len = max(remaining, min(self.params.blend_s, max(0.0, t - self._state_since)))
            self._state_since = t
        if self._blend_from is not None and self._blend_len > 0:
            alpha = (t - self._blend_start) / self._blend_len
            if alpha >= 1.0 - 1e-9:
                self._blend_from = None
            else:
                cmd = blend(self._blend_from, cmd, max(0.0, alpha))
        self.fallback = fallback
        self.last_command = cmd
        out: Outputs = {LOW_CMD: codec.low_cmd_to_msg(cmd)}
        if forces is not None or contact is not None:
            f = np.zeros((4, 3)) if forces is None else np.asarray(forces)
            c = np.ones(4, bool) if contact is None else np.asarray(contact, bool)
            out[GRF] = codec.contact_forces_to_msg(t, f, c)
        events = self.events.update(t, fallback)
        if events:
            out[FAULT_EVENT] = events
        return out

    def _hold_here(self, t: float, base) -> LowCommand:
        """PD on the measured joint positions with gravity compensation on the feet in contact."""
        contact = np.asarray(base.contact, bool)
        tau = gravity_torques(self.wbc.kin, base, contact) if contact.any() else np.zeros(12)
        if not np.all(np.isfinite(tau)):
            tau = np.zeros(12)
        safe = self.params.safe
        return LowCommand(t, np.clip(tau, -safe.torque_limit_nm, safe.torque_limit_nm), np.asarray(base.q, float).copy(),
                          np.zeros(12), np.full(12, safe.stand_kp_nm_rad), np.full(12, safe.stand_kd_nm_s_rad))

    def safe_output(self, t: float, reason: str) -> Outputs:
        return self._emit(t, damping_command(t, self.params.safe), None, "damp_exception")

    def status_values(self) -> dict[str, float]:
        return {"qp_failures": float(self.n_qp_failures), "qp_solves": float(self.wbc.n_solves)}
