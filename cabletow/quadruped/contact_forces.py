"""Ground reaction forces of the A1's feet from its joint torques: a generalized-momentum observer.

The whole-body dynamics M(q) v' + C(q, v) v + g(q) = S^T tau + tau_ext, with the generalized
momentum p = M v and M' = C + C^T, give

    p' = S^T tau + C^T v - g + tau_ext

which needs no acceleration. Over a sample interval (t_(k-1), t_k] its integral gives the
interval's mean of tau_ext from the torques held over it and the trapezoid of the state's terms
(second order; C^T v - g at the new sample alone left 0.18 N RMS on the swing feet of a tumbling
robot),

    e_k = Delta p / dt - S^T tau_k - ((C^T v - g)_(k-1) + (C^T v - g)_k) / 2.

The cable pulls on the trunk, so a leg's three rows of tau_ext hold only its own foot's contact
force: e_leg_i = J_i^T f_i, with J_i the leg's (3, 3) block of the contact point's linear
Jacobian. The contact point is the bottom of the foot sphere (one foot radius below its centre,
world z), where the ground force acts; the foot-centre Jacobian would attribute the horizontal
force's moment arm about the sphere centre to the joints (a bias of several newtons on the legs'
sum at walking). e_k is a mean over the interval, so it is mapped through the interval's mean
Jacobian J_mid = (J(q_(k-1)) + J(q_k)) / 2, and the forces, not the joint-space residual, are
filtered (first order, bandwidth K [1/s], stepped exactly):

    f_k = a f_(k-1) + (1 - a) J_mid^-T e_leg,   a = exp(-K dt),

stable at any dt (an explicit Euler step, a = 1 - K dt, diverges once dt > 2 / K: 2.5 ms at
K = 800, one late sample's gap). Why: a walking stance leg sweeps backwards under the trunk,
so its Jacobian turns steadily, and a joint-space quantity mapped through a later Jacobian turns
the force with it (tangentially, by the leg's rate times the lag). De Luca's residual
r = K (p - p(0) - int (S^T tau + C^T v - g + r) ds), filtered in joint space and mapped through
the sample's own Jacobian, lags it by half an interval plus the filter's delay (1 + 0.5 ms at
2 ms samples and K = 800): towing alone at 0.3 m/s (in-process closed loop, ``indoor``) that
put +0.33 N on the legs' x sum (+0.08 N on each leg), where this form leaves +0.11 N, whatever
K (0.11-0.12 N for K 400-2000).

Swing legs come out near zero by themselves (their inertia is in M), so no contact flag is
needed. Why it exists: the commanded GRFs of the WBC miss the touchdown forces and the PD part
of the joint torques, which biased the payload observer (1d) by several newtons.

Inputs per :meth:`MomentumContactObserver.update`: the sample time [s], the pinocchio (q, v)
of the estimated state (:func:`cabletow.quadruped.kinematics.configuration`) and the 12
measured joint torques [N m] (Unitree order), taken as those that acted over the interval since
the previous sample. Output: (4, 3) contact forces on the feet, world axes [N], Unitree leg
order.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from cabletow.bench_timing import summarise
from cabletow.models import a1
from cabletow.params import param, parameters
from cabletow.quadruped.kinematics import A1Kinematics, leg_velocity_columns


@parameters
class MomentumObserverParams:
    """Parameters of :class:`MomentumContactObserver`."""

    gain_1_s: float = param(800.0, "1/s", (0.1, 1e5))
    """Bandwidth K: the forces are the contact forces through 1/(1 + s/K) (at the A1's 2 ms
    samples, a = 0.20: each sample's force is 80 % new)."""
    dt_min_s: float = param(1e-4, "s", (1e-6, 0.01))
    """Lower clamp of the sample interval."""
    dt_max_s: float = param(0.02, "s", (1e-3, 1.0))
    """Upper clamp of the sample interval; a longer gap restarts the forces from zero."""

    def __post_init__(self) -> None:
        if self.dt_max_s < self.dt_min_s:
            raise ValueError("dt_max_s must be >= dt_min_s")


class MomentumContactObserver:
    """See the module docstring. ``update(t, q, v, tau_unitree) -> (4, 3)``; ``reset()``."""

    def __init__(self, params: MomentumObserverParams = MomentumObserverParams(),
                 kinematics: A1Kinematics | None = None) -> None:
        self.params = params
        self.kin = A1Kinematics() if kinematics is None else kinematics
        self.model = self.kin.model
        self.data = self.model.createData()
        self._cols = leg_velocity_columns()
        self._tau = np.zeros(self.model.nv)
        self._zero_v = np.zeros(self.model.nv)
        self.reset()

    def reset(self) -> None:
        """Restart: the next sample is the starting momentum; the forces restart from zero."""
        self._t_prev: float | None = None
        self._p_prev = np.zeros(self.model.nv)
        self._jt_prev = np.zeros((4, 3, 3))   # J_cp^T per leg at the previous sample
        self._known_prev = np.zeros(self.model.nv)   # C^T v - g at the previous sample
        self.forces_world = np.zeros((4, 3))

    def _contact_jacobians_t(self, q: np.ndarray) -> np.ndarray:
        """(4, 3, 3) per leg J_cp^T at ``q`` (jt[i][:, k] = row k of J_cp, world axes): the
        contact point is one foot radius below the foot frame's origin, d = (0, 0, -rho), and
        v_cp = v_foot + omega_foot x d, so J_cp = J_v - [d]x J_w."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        jt = np.empty((4, 3, 3))
        lwa, rho = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, a1.FOOT_RADIUS_M
        for i, (fid, cols) in enumerate(zip(self.kin.foot_ids, self._cols)):
            jac = pin.getFrameJacobian(m, d, fid, lwa)[:, cols]
            # rows of J_cp: (x - rho w_y, y + rho w_x, z)
            jt[i, :, 0] = jac[0] - rho * jac[4]
            jt[i, :, 1] = jac[1] + rho * jac[3]
            jt[i, :, 2] = jac[2]
        return jt

    def update(self, t: float, q: np.ndarray, v: np.ndarray, tau_unitree: np.ndarray) -> np.ndarray:
        """Advance to the sample at ``t`` [s]; returns the (4, 3) foot forces (a new array). A
        non-finite input returns the last forces and leaves the state as it was."""
        m, d, p = self.model, self.data, self.params
        tau = self._tau
        tau[6:] = a1.unitree_to_pin(np.asarray(tau_unitree, dtype=float))
        if not math.isfinite(t + float(q.sum()) + float(v.sum()) + float(tau.sum())):
            return self.forces_world.copy()
        # p = M v, as the inverse dynamics of acceleration v at rest minus gravity (one RNEA
        # pass instead of forming M)
        gravity = pin.computeGeneralizedGravity(m, d, q).copy()
        momentum = pin.rnea(m, d, q, self._zero_v, v) - gravity
        known = v @ pin.computeCoriolisMatrix(m, d, q, v) - gravity   # C^T v - g (v C = C^T v)
        jt = self._contact_jacobians_t(q)
        dt = None if self._t_prev is None else t - self._t_prev
        if dt is None or dt <= 0.0 or dt > p.dt_max_s:
            # first sample, or a gap too long to integrate over: restart from here
            self._p_prev, self._known_prev, self._jt_prev = momentum, known, jt
            self._t_prev = float(t)
            self.forces_world = np.zeros((4, 3))
            return self.forces_world.copy()
        dt = max(dt, p.dt_min_s)
        # the interval's mean tau_ext: Delta p / dt less the torques held over it and the
        # trapezoid of C^T v - g; and the interval's Jacobian (module docstring)
        tau_ext = (momentum - self._p_prev) / dt - tau - 0.5 * (known + self._known_prev)
        jt_mid = 0.5 * (jt + self._jt_prev)
        self._p_prev, self._known_prev, self._jt_prev = momentum, known, jt
        self._t_prev = float(t)
        try:
            f_interval = np.linalg.solve(jt_mid, tau_ext[self._cols][..., None])[..., 0]   # J^T f = e_leg
        except np.linalg.LinAlgError:   # a singular leg (fully stretched): no estimate
            self.forces_world = np.zeros((4, 3))
            return self.forces_world.copy()
        a = math.exp(-p.gain_1_s * dt)
        self.forces_world = a * self.forces_world + (1.0 - a) * f_interval
        return self.forces_world.copy()


def bench_contact_forces(n: int = 2000) -> dict:
    """Timing of :meth:`MomentumContactObserver.update` (a standing, swaying robot)."""
    import time

    from cabletow.quadruped.kinematics import configuration
    from cabletow.types import BaseState

    dut = MomentumContactObserver()
    rng = np.random.default_rng(0)
    times = []
    for k in range(n):
        t = k * 0.002
        base = BaseState(t=t, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.array([0, 0, 0.3]),
                         v_world=rng.normal(0, 0.05, 3), omega_body=rng.normal(0, 0.1, 3),
                         q=a1.STAND_JOINT_POSITIONS_RAD + 0.1 * np.sin(2 * np.pi * t + np.arange(12)),
                         dq=rng.normal(0, 0.5, 12), contact=np.ones(4, bool))
        q, v = configuration(base)
        tau = np.tile([0.0, 3.0, -8.0], 4) + rng.normal(0, 0.2, 12)
        t0 = time.perf_counter()
        dut.update(t, q, v, tau)
        times.append(time.perf_counter() - t0)
    return {"contact_forces.update": summarise(times, warmup=100, rate_hz=500)}
