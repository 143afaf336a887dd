"""quadrotor_observer: tau_1^q-hat by (6a)/(7a) and tau_2^q-hat by the same structure on (2b).

Inputs:
  QUADROTOR_STATE (px4_link, 100 Hz, lockstep on this tick): p^q, v^q, R^q at the sample time t,
  and ``command_utime``, the stamp of the MPC command whose setpoint px4_link had forwarded and
  the autopilot held over (previous sample, t] (0: a hover or idle setpoint).
  QUADROTOR_COMMAND (quadrotor_mpc, ``lag``, ``history``): the thrust accelerations a^q the MPC
  sent. For the interval ending at t the observer takes the command the state names (its stamp
  looked up exactly in the history), so a^q is the one applied whatever the delay from the MPC
  to the autopilot: one tick in lockstep (px4_link steps before the MPC in every tick and
  forwards its previous command), longer and varying in real time and on hardware. A state
  naming none (or a command the history lacks, counted in ``unmatched_command_stamps``) falls
  back to a fixed delay L = ``command_latency_s``: the newest command stamped at or before
  t - dt/2 - L, the one held at mid-interval if the autopilot applies a command L after its stamp.
Output:
  QUADROTOR_OBSERVER: tau_1 [m/s], tau_2 [m/s^2] (cable pull / mass), p_hat, v_hat, world ENU;
  ``enabled`` and ``valid``; stamped with the state's time.

On the ground (state ``landed`` or not armed) the observer is reset and publishes zeros: the
ground reaction is not a cable force and must not wind the estimate up before take-off.
``observer.enabled=false`` holds the estimates at zero (the ablation; ``--set observer.enabled``).

Declared safe behaviours (``self.fallback``):
  ``hold_estimate``  state missing or stale (or a step failed): the last estimate is
                     republished with valid=false;
  ``no_command``     in the air without a known command (MPC silent): the observer assumes
                     the hover thrust g that px4_link then commands, and flags valid=false.
"""

from __future__ import annotations

import bisect
import numpy as np

from cabletow import channels, codec
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.nodes.events import FAULT_EVENT, FallbackEvents
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadrotor.observer import ObserverEstimate, QuadrotorObserver, QuadrotorObserverParams
from cabletow.runtime.node import Inbox, Input, Node, Outputs, from_utime, to_utime

STATE, COMMAND, OBSERVER = "QUADROTOR_STATE", "QUADROTOR_COMMAND", "QUADROTOR_OBSERVER"
assert all(c in channels.CHANNELS for c in (STATE, COMMAND, OBSERVER))


@parameters
class QuadrotorObserverNodeParams:
    observer: QuadrotorObserverParams = QuadrotorObserverParams()
    """The observer (6a), (7a) and its analogue on (2b)."""
    period_s: float = param(0.01, "s", (1e-3, 0.1))
    """Step period = px4_link's state period."""
    state_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older quadrotor state: hold the estimate."""
    command_period_s: float = param(0.01, "s", (1e-3, 0.1))
    """The MPC's period (lockstep waits for its previous tick)."""
    command_max_age_s: float = param(0.2, "s", (1e-3, 5.0))
    """No command newer than this: assume the hover thrust (px4_link's fallback)."""
    command_latency_s: float = param(0.01, "s", (0.0, 0.5))
    """Fallback for a state that names no command: the delay assumed from a command's stamp to the
    autopilot applying it (lockstep: px4_link's one tick)."""
    hover_thrust_accel_m_s2: float = param(GRAVITY_M_S2, "m/s^2", (1.0, 30.0))
    """Thrust acceleration assumed without a command (px4_link's hover setpoint)."""
    reset_on_ground: bool = param(True, UNITLESS)
    """Reset the estimates while landed or disarmed."""


class QuadrotorObserverNode(Node):
    name = "quadrotor_observer"
    outputs = (OBSERVER, FAULT_EVENT)

    def __init__(self, params: QuadrotorObserverNodeParams = QuadrotorObserverNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.inputs = (
            Input(STATE, params.state_max_age_s, period_s=params.period_s),
            Input(COMMAND, params.command_max_age_s, period_s=params.command_period_s, lag=True, history=True),
        )
        self.observer = QuadrotorObserver(params.observer)
        self.events = FallbackEvents(self.name)
        self._cmd_utimes: list[int] = []
        self._cmd_thrust: list[float] = []
        self.last: ObserverEstimate | None = None
        self.applied_thrust = float("nan")
        self.stamped_command = False
        """The last a^q came from the command the state named (not from ``command_latency_s``)."""
        self.unmatched_command_stamps = 0
        """States naming a command the history lacks (the latency rule stood in) [-]."""
        self.in_air = False

    def on_params_changed(self) -> None:
        """New gains/epsilon: restart the observer from the next sample (the old states were
        shaped by the old gains)."""
        self.observer = QuadrotorObserver(self.params.observer)

    # ------------------------------------------------------------------ commands
    def _remember_commands(self, inbox: Inbox) -> None:
        for m in inbox.all(COMMAND) or ([inbox.get(COMMAND)] if inbox.get(COMMAND) is not None else []):
            u = int(m.utime)
            if not self._cmd_utimes or u > self._cmd_utimes[-1]:
                self._cmd_utimes.append(u)
                self._cmd_thrust.append(float(m.thrust_accel))
        keep = 64
        if len(self._cmd_utimes) > keep:
            del self._cmd_utimes[:-keep], self._cmd_thrust[:-keep]

    def _index_of(self, command_t: float) -> int | None:
        """Index of the command stamped ``command_t`` [s] in the history, None if it is not there."""
        u = to_utime(command_t)
        i = bisect.bisect_left(self._cmd_utimes, u)
        return i if i < len(self._cmd_utimes) and self._cmd_utimes[i] == u else None

    def applied_thrust_accel(self, t: float, dt: float, command_t: float | None = None) -> float | None:
        """a^q applied over the interval (t - dt, t], or None if no usable command is known.

        ``command_t`` [s]: the stamp of the command the autopilot held (the state's report), else
        None; without it, or if the history lacks it, the ``command_latency_s`` rule picks one."""
        prm = self.params
        i = self._index_of(command_t) if command_t is not None else None
        if command_t is not None and i is None:
            self.unmatched_command_stamps += 1
        self.stamped_command = i is not None
        if i is None:
            i = bisect.bisect_right(self._cmd_utimes, to_utime(t - 0.5 * dt - prm.command_latency_s)) - 1
        if i < 0:
            return None
        if t - from_utime(self._cmd_utimes[i]) > prm.command_max_age_s + prm.command_latency_s + dt:
            return None
        return self._cmd_thrust[i]

    # ------------------------------------------------------------------ step
    def step(self, t: float, inbox: Inbox) -> Outputs:
        self._remember_commands(inbox)
        state_msg = inbox.get(STATE)
        if state_msg is None:
            return self._hold(t, "hold_estimate", "no fresh quadrotor state")
        state = codec.quadrotor_state_from_msg(state_msg)
        if self.last is not None and self.last.valid and state.t <= self.last.t:
            # No new state this tick (lost on the way): nothing to observe, the estimate stands.
            return self._outputs(t, self.last)
        self.in_air = bool(state.armed and not state.landed)
        if self.params.reset_on_ground and not self.in_air:
            self.observer.reset()
            est = ObserverEstimate(state.t, np.zeros(3), np.zeros(3), np.asarray(state.p_world, float).copy(),
                                   np.asarray(state.v_world, float).copy(), True)
            self.last = est
            self.fallback = ""
            return self._outputs(t, est)
        dt = self.params.period_s
        a = self.applied_thrust_accel(state.t, dt, state.command_t)
        fallback, detail = "", ""
        if a is None:
            a, fallback, detail = self.params.hover_thrust_accel_m_s2, "no_command", "assuming hover thrust"
        self.applied_thrust = float(a)
        est = self.observer.update(state.t, state, a)
        if not est.valid:
            fallback, detail = "hold_estimate", "sample rejected (non-finite or stamp not increasing)"
        elif fallback:
            est = ObserverEstimate(est.t, est.tau_1, est.tau_2, est.p_hat, est.v_hat, False)
        self.last = est
        self.fallback = fallback
        return self._outputs(t, est, detail)

    def _hold(self, t: float, fallback: str, detail: str) -> Outputs:
        self.fallback = fallback
        e = self.last
        if e is None:
            e = ObserverEstimate(t, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), False)
        held = ObserverEstimate(e.t, e.tau_1, e.tau_2, e.p_hat, e.v_hat, False)
        return self._outputs(t, held, detail)

    def _outputs(self, t: float, est: ObserverEstimate, detail: str = "") -> Outputs:
        m = codec.quadrotor_observer_to_msg(est, self.params.observer.enabled)
        m.utime = to_utime(t)  # the tick's time (the held estimate keeps its values, not its age)
        out: Outputs = {OBSERVER: m}
        events = self.events.update(t, self.fallback, detail)
        if events:
            out[FAULT_EVENT] = events
        return out

    def safe_output(self, t: float, reason: str) -> Outputs:
        return self._hold(t, "hold_estimate", reason)

    def status_values(self) -> dict[str, float]:
        e = self.last
        if e is None:
            return {}
        return {
            "tau_2_x_m_s2": float(e.tau_2[0]), "tau_2_y_m_s2": float(e.tau_2[1]),
            "tau_2_z_m_s2": float(e.tau_2[2]), "tau_1_norm_m_s": float(np.linalg.norm(e.tau_1)),
            "applied_thrust_m_s2": self.applied_thrust, "stamped_command": float(self.stamped_command),
            "unmatched_command_stamps": float(self.unmatched_command_stamps), "in_air": float(self.in_air),
            "rejected_samples": float(self.observer.rejected_count),
        }
