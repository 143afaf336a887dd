"""quadruped_observer: tau_1-hat, tau_2-hat of (1c), (1d) by (6b), (6c), (7b), (7c).

Steps with every BASE_STATE (500 Hz) using the feet's contact forces, world axes, rotated into
the body frame here: by default the estimator's, from the joint torques (BASE_STATE
foot_force); with ``force_source=commanded`` the ones the WBC commanded for the previous tick
(QUADRUPED_GRF), which miss the touchdown forces and the joints' PD action (a bias of
several newtons on the payload estimate). ``observer.enabled=false`` holds the
estimates at zero (the ablation). Safe behaviour: with a stale state or force input the last
estimate is held and flagged ``valid=false`` (fallback ``hold_estimate``).
"""

from __future__ import annotations

import numpy as np

from cabletow import codec, msgs
from cabletow.math.so3 import quat_to_rot
from cabletow.nodes.events import FAULT_EVENT, FallbackEvents
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadruped.observer import QuadrupedObserver, QuadrupedObserverEstimate, QuadrupedObserverParams
from cabletow.runtime.node import Inbox, Input, Node, Outputs, to_utime

BASE_STATE, GRF, OBSERVER = "BASE_STATE", "QUADRUPED_GRF", "QUADRUPED_OBSERVER"


@parameters
class QuadrupedObserverNodeParams:
    observer: QuadrupedObserverParams = QuadrupedObserverParams()
    """The observer (6b), (6c), (7b), (7c)."""
    force_source: str = param("estimated", UNITLESS, choices=("estimated", "commanded"))
    """Contact forces of (1c), (1d): the estimator's from the joint torques ("estimated") or
    the WBC's commanded ones ("commanded")."""
    period_s: float = param(0.002, "s", (1e-4, 0.1))
    """Step period = BASE_STATE period."""
    state_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older base state or forces are stale: hold the estimate (younger late samples are
    observed at their own stamps)."""


class QuadrupedObserverNode(Node):
    name = "quadruped_observer"
    outputs = (OBSERVER, FAULT_EVENT)

    def __init__(self, params: QuadrupedObserverNodeParams = QuadrupedObserverNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.commanded_forces = params.force_source == "commanded"
        self.inputs = (Input(BASE_STATE, params.state_max_age_s, period_s=params.period_s),)
        if self.commanded_forces:
            self.inputs += (Input(GRF, params.state_max_age_s, period_s=params.period_s, lag=True),)
        self.observer = QuadrupedObserver(params.observer)
        self.last: QuadrupedObserverEstimate | None = None
        self.events = FallbackEvents(self.name)

    def on_params_changed(self) -> None:
        # Keep the observer states; only gains and epsilon change.
        fresh = QuadrupedObserver(self.params.observer, self.observer.kin)
        for old, new in ((self.observer.obs_1, fresh.obs_1), (self.observer.obs_2, fresh.obs_2)):
            new.__dict__.update({k: v for k, v in old.__dict__.items() if k not in ("params", "_cache")})
        self.observer = fresh

    def step(self, t: float, inbox: Inbox) -> Outputs:
        base_msg, grf_msg = inbox.get(BASE_STATE), inbox.get(GRF)
        if base_msg is None:
            return self._hold(t, "hold_estimate", "no base state")
        base = codec.base_state_from_msg(base_msg)
        if self.last is not None and base.t <= self.last.t:
            # No new state this tick (lost on the way): nothing to observe, keep the estimate.
            return self._outputs(t, self.last, True)
        if not self.commanded_forces:
            force_world = base.foot_force_world
        elif grf_msg is None:
            # Before the WBC's first tick (or with it gone) the forces are unknown.
            return self._hold(t, "hold_estimate", "no contact forces")
        else:
            force_world, _ = codec.contact_forces_from_msg(grf_msg)
        rot = quat_to_rot(np.asarray(base.quat_wxyz, float) / np.linalg.norm(base.quat_wxyz))
        est = self.observer.step(base, np.asarray(force_world).reshape(4, 3) @ rot)  # R^T f per foot
        if not est.ok:
            # A bad sample got through (or the estimate ran away): restart both observers from
            # the next sample, keeping the last good estimate, and say so.
            good = self.last
            self.observer.obs_1.reset(tau0=None if good is None else good.tau_1)
            self.observer.obs_2.reset(tau0=None if good is None else good.tau_2)
            return self._hold(t, "estimate_out_of_bounds", "observer restarted from the last good estimate")
        self.last = est
        self.fallback = ""
        return self._outputs(t, est, True)

    def _hold(self, t: float, fallback: str, detail: str) -> Outputs:
        self.fallback = fallback
        return self._outputs(t, self.last, False, detail)

    def _outputs(self, t: float, est: QuadrupedObserverEstimate | None, valid: bool, detail: str = "") -> Outputs:
        m = msgs.quadruped_observer_t()
        m.utime = to_utime(t)
        if est is not None:
            m.tau_1, m.tau_2 = [float(x) for x in est.tau_1], [float(x) for x in est.tau_2]
            m.force_world = [float(x) for x in est.force_world_n]
            m.omega_hat, m.v_hat = [float(x) for x in est.omega_hat], [float(x) for x in est.v_hat]
        m.enabled, m.valid = bool(self.params.observer.enabled), bool(valid)
        out: Outputs = {OBSERVER: m}
        events = self.events.update(t, self.fallback, detail)
        if events:
            out[FAULT_EVENT] = events
        return out

    def safe_output(self, t: float, reason: str) -> Outputs:
        return self._hold(t, "hold_estimate", reason)

    def status_values(self) -> dict[str, float]:
        if self.last is None:
            return {}
        return {"force_world_x_n": float(self.last.force_world_n[0]),
                "force_world_y_n": float(self.last.force_world_n[1]),
                "force_world_z_n": float(self.last.force_world_n[2])}


