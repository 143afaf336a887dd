"""High-gain disturbance observers of the quadrotor (paper III-C, (6a)/(7a)), plus the same
structure on the velocity equation (2b): two instances of the one high-gain observer
(:mod:`cabletow.observers.disturbance`) side by side:

* position level, tau_1^q on (2a): y = p^q, f_nominal = delta v^q + v^qd = v^q (the measured
  velocity, as in (7a)), gains ``alpha_1``, ``alpha_2``. tau_1^q is the part of dp/dt that the
  measured velocity does not explain (velocity bias / estimator inconsistency).
* velocity level, tau_2^q on (2b): y = v^q, f_nominal = -g e3 + a^q R^q e3 (commanded thrust
  acceleration, measured attitude), gains ``gamma_1``, ``gamma_2``. tau_2^q is the cable's pull
  divided by the quadrotor's mass, plus unmodelled drag [m/s^2].

Frame mapping to the paper: the paper writes (2b) as dv/dt = g - a R e3 + tau_2 with
g = [0, 0, 9.81] and R "from the global to body frame" (a NED-like reading). Here the world is
ENU and R^q maps body (FLU) to world, so the physically identical equation is
dv/dt = -g e3 + a R e3 + tau_2; tau_2 has the same physical meaning (world-frame acceleration).

Discretisation: exact over the measured interval (clamped to [dt_min_s, dt_max_s]), with a
first-order hold on y, f_nominal and phi_hat between the two samples (``hold="foh"``); for
(2b) the thrust a is held over the interval and the attitude interpolated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.observers.disturbance import HighGainObserver, HighGainParams
from cabletow.params import UNITLESS, param, parameters
from cabletow.types import QuadrotorState

PhiHat = Callable[[float, QuadrotorState, float], np.ndarray]
"""Known/learned model of d tau/dt (Remark 2): (t [s], state, thrust accel [m/s^2]) -> (3,)."""


@parameters
class QuadrotorObserverParams:
    """Gains of (6a), (7a) and of the same structure on (2b)."""

    enabled: bool = param(True, UNITLESS)
    """False: both estimates held at zero (the ablation; ``--set observer.enabled``)."""
    epsilon: float = param(0.05, "s", (1e-3, 1.0), tunable=True)
    """High-gain time scale eps of (6a), (7a): smaller is faster, with a smaller steady error
    bound (8a) and more noise (``--set observer.epsilon``)."""
    alpha_1: float = param(1.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """(6a) gain on the position innovation. With alpha_2 = 2 alpha_1 = 2: a double pole at
    -1/eps."""
    alpha_2: float = param(2.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """(7a) gain on the position innovation."""
    gamma_1: float = param(1.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """Velocity-level analogue of alpha_1, for tau_2^q."""
    gamma_2: float = param(2.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """Velocity-level analogue of alpha_2, for tau_2^q."""
    dt_min_s: float = param(1e-4, "s", (1e-6, 0.01))
    """Sample intervals shorter than this are rejected as duplicates."""
    dt_max_s: float = param(0.05, "s", (1e-3, 1.0))
    """Sample intervals are clamped to this (a gap is not integrated blindly)."""
    max_tau_1_m_s: float = param(5.0, "m/s", (0.01, 100.0))
    """Saturation of |tau_1^q| per axis."""
    max_tau_2_m_s2: float = param(30.0, "m/s^2", (0.1, 1000.0))
    """Saturation of |tau_2^q| per axis."""

    def __post_init__(self) -> None:
        if self.dt_max_s < self.dt_min_s:
            raise ValueError("dt_max_s must be >= dt_min_s")


@dataclass(frozen=True)
class ObserverEstimate:
    """Observer output at time ``t`` [s] (world ENU)."""

    t: float
    tau_1: np.ndarray
    """tau_1^q hat, position-level disturbance (2a) [m/s] (3,)."""
    tau_2: np.ndarray
    """tau_2^q hat, velocity-level disturbance (2b) [m/s^2] (3,) (cable pull / mass + drag)."""
    p_hat: np.ndarray
    """Auxiliary position estimate p^q hat (7a) [m] (3,)."""
    v_hat: np.ndarray
    """Auxiliary velocity estimate v^q hat [m/s] (3,)."""
    valid: bool
    """False if this sample was rejected (non-finite, duplicate/out-of-order stamp) or the
    observer is not initialised; the other fields then hold the last accepted estimate."""




class QuadrotorObserver:
    """tau_1^q (6a)/(7a) and tau_2^q (same structure on (2b)) estimator.

    ``update(t, state, applied_thrust_accel)``: ``t`` [s] is the sample stamp (normally
    ``state.t``); ``state`` the measured quadrotor state (world ENU, attitude body->world);
    ``applied_thrust_accel`` [m/s^2] the thrust acceleration a^q that was commanded during the
    interval ending at ``t``. Returns an :class:`ObserverEstimate`. Non-finite inputs and
    non-increasing stamps are rejected: the held estimate is returned with ``valid=False``.
    """

    def __init__(self, params: QuadrotorObserverParams | None = None, phi_hat_1: PhiHat | None = None,
                 phi_hat_2: PhiHat | None = None) -> None:
        self.params = params or QuadrotorObserverParams()
        p = self.params
        common = dict(epsilon=p.epsilon, dim=3, hold="foh", dt_min_s=p.dt_min_s, dt_max_s=p.dt_max_s)
        self._pos = HighGainObserver(HighGainParams(k1=p.alpha_1, k2=p.alpha_2, tau_max=p.max_tau_1_m_s, **common))
        self._vel = HighGainObserver(HighGainParams(k1=p.gamma_1, k2=p.gamma_2, tau_max=p.max_tau_2_m_s2, **common))
        self._phi_1 = phi_hat_1  # (6a) hat phi_1^q; None = 0 (Remark 2)
        self._phi_2 = phi_hat_2
        self._t_prev: float | None = None
        self._zb_prev = [0.0, 0.0, 1.0]
        self._last: ObserverEstimate = ObserverEstimate(
            0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), False)
        self.rejected_count = 0
        """Number of rejected samples (for the node's status message)."""

    @property
    def last(self) -> ObserverEstimate:
        return self._last

    def reset(self) -> None:
        self._t_prev = None
        self._last = ObserverEstimate(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), False)

    def _phi(self, fn: PhiHat | None, t: float, state: QuadrotorState, a: float) -> list[float]:
        if fn is None:
            return [0.0, 0.0, 0.0]
        out = np.asarray(fn(t, state, a), dtype=float).reshape(3)
        return [float(x) for x in out] if np.all(np.isfinite(out)) else [0.0, 0.0, 0.0]

    def _reject(self) -> ObserverEstimate:
        self.rejected_count += 1
        e = self._last
        self._last = ObserverEstimate(e.t, e.tau_1, e.tau_2, e.p_hat, e.v_hat, False)
        return self._last

    def update(self, t: float, state: QuadrotorState, applied_thrust_accel: float) -> ObserverEstimate:
        prm = self.params
        try:
            px, py, pz = (float(x) for x in state.p_world)
            vx, vy, vz = (float(x) for x in state.v_world)
            qw, qx, qy, qz = (float(x) for x in state.quat_wxyz)
            a = float(applied_thrust_accel)
            t = float(t)
        except (TypeError, ValueError):
            return self._reject()
        isf = math.isfinite
        qn2 = qw * qw + qx * qx + qy * qy + qz * qz
        if not (isf(t) and isf(a) and isf(px) and isf(py) and isf(pz) and isf(vx) and isf(vy) and isf(vz)
                and isf(qn2) and qn2 > 0.25):
            return self._reject()
        p = [px, py, pz]
        v = [vx, vy, vz]
        if not prm.enabled:
            self._t_prev = t
            self._last = ObserverEstimate(t, np.zeros(3), np.zeros(3), np.array(p), np.array(v), True)
            return self._last
        # body z axis in the world, R e3 of the normalised quaternion
        s = 2.0 / qn2
        zb = [s * (qx * qz + qw * qy), s * (qy * qz - qw * qx), 1.0 - s * (qx * qx + qy * qy)]
        g = GRAVITY_M_S2
        f_vel = [a * zb[0], a * zb[1], a * zb[2] - g]  # (2b) nominal, ENU
        phi1 = self._phi(self._phi_1, t, state, a)
        phi2 = self._phi(self._phi_2, t, state, a)
        if self._t_prev is None:
            self._pos.reset()
            self._vel.reset()
            f_vel0 = f_vel
        else:
            if t - self._t_prev < prm.dt_min_s:
                return self._reject()
            # same structure on (2b): the thrust a held over the interval, attitude interpolated
            zp = self._zb_prev
            f_vel0 = [a * zp[0], a * zp[1], a * zp[2] - g]
        # (6a), (7a): f = delta v^q + v^qd = v^q (measured), first-order hold between samples
        tau_1, p_hat, _ = self._pos.advance(t, p, v, phi1)
        tau_2, v_hat, _ = self._vel.advance(t, v, f_vel, phi2, f_start=f_vel0)
        self._t_prev = t
        self._zb_prev = zb
        self._last = ObserverEstimate(t, np.array(tau_1), np.array(tau_2), np.array(p_hat),
                                      np.array(v_hat), True)
        return self._last
