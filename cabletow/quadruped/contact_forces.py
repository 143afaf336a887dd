"""Ground reaction forces of the A1's feet from its joint torques: a generalized-momentum observer.

The whole-body dynamics M(q) v' + C(q, v) v + g(q) = S^T tau + tau_ext, with the generalized
momentum p = M v and M' = C + C^T, give

    p' = S^T tau + C^T v - g + tau_ext

which needs no acceleration. The observer (De Luca's residual, as used for legged contact
estimation, e.g. Bledt et al. 2018)

    r = K (p - p(0) - int_0^t (S^T tau + C^T v - g + r) ds)

is a first-order filter of tau_ext with bandwidth K [1/s]. Sampled, it is stepped exactly,

    r_k = a r_(k-1) + (1 - a) (Delta p / dt - (S^T tau + C^T v - g)),   a = exp(-K dt),

stable at any dt (an explicit Euler step, a = 1 - K dt, diverges once dt > 2 / K: 2.5 ms at
K = 800, one late sample's gap). The cable pulls on the trunk, so a
leg's three rows of tau_ext hold only its own foot's contact force: r_leg_i = J_i^T f_i, with
J_i the leg's (3, 3) block of the contact point's linear Jacobian. The contact point is the
bottom of the foot sphere (one foot radius below its centre, world z), where the ground force
acts; the foot-centre Jacobian would attribute the horizontal force's moment arm about the
sphere centre to the joints (a bias of several newtons on the legs' sum at walking).

Swing legs come out near zero by themselves (their inertia is in M), so no contact flag is
needed. Why it exists: the commanded GRFs of the WBC miss the touchdown forces and the PD part
of the joint torques, which biased the payload observer (1d) by several newtons.

Inputs per :meth:`MomentumContactObserver.update`: the sample time [s], the pinocchio (q, v)
of the estimated state (:func:`cabletow.quadruped.kinematics.configuration`) and the 12
measured joint torques [N m] (Unitree order). Output: (4, 3) contact forces on the feet,
world axes [N], Unitree leg order.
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
    """Residual bandwidth K: the forces are tau_ext through 1/(1 + s/K) (at the A1's 2 ms
    samples, a = 0.20: each sample's force is 80 % new)."""
    dt_min_s: float = param(1e-4, "s", (1e-6, 0.01))
    """Lower clamp of the sample interval."""
    dt_max_s: float = param(0.02, "s", (1e-3, 1.0))
    """Upper clamp of the sample interval; a longer gap restarts the residual."""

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
        # the contact point is one foot radius below the foot frame's origin (world axes) d:
        # v_cp = v_foot + omega_foot x d, so J_cp = J_v - [d]x J_w (in update)
        self._tau = np.zeros(self.model.nv)
        self._zero_v = np.zeros(self.model.nv)
        self._jt = np.empty((4, 3, 3))   # per leg J_cp^T: jt[i][:, k] = row k of J_cp
        self.reset()

    def reset(self) -> None:
        """Restart: the next sample is the starting momentum; the forces restart from zero."""
        self._t_prev: float | None = None
        self._p_prev = np.zeros(self.model.nv)
        self._r = np.zeros(self.model.nv)
        self.forces_world = np.zeros((4, 3))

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
        dt = None if self._t_prev is None else t - self._t_prev
        if dt is None or dt <= 0.0 or dt > p.dt_max_s:
            # first sample, or a gap too long to integrate over: restart from here
            self._p_prev = momentum
            self._r[:] = 0.0
            self._t_prev = float(t)
            self.forces_world = np.zeros((4, 3))
            return self.forces_world.copy()
        dt = max(dt, p.dt_min_s)
        coriolis = pin.computeCoriolisMatrix(m, d, q, v)
        # tau_ext over the interval = Delta p / dt - (S^T tau + C^T v - g), through the lag
        tau_ext = (momentum - self._p_prev) / dt - (tau + v @ coriolis - gravity)   # v C = C^T v
        a = math.exp(-p.gain_1_s * dt)
        self._r = a * self._r + (1.0 - a) * tau_ext
        self._p_prev = momentum
        self._t_prev = float(t)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        jt = self._jt
        lwa, rho = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED, a1.FOOT_RADIUS_M
        for i, (fid, cols) in enumerate(zip(self.kin.foot_ids, self._cols)):
            jac = pin.getFrameJacobian(m, d, fid, lwa)[:, cols]
            # J_cp = J_v - [d]x J_w with d = (0, 0, -rho): rows (x - rho w_y, y + rho w_x, z)
            jt[i, :, 0] = jac[0] - rho * jac[4]
            jt[i, :, 1] = jac[1] + rho * jac[3]
            jt[i, :, 2] = jac[2]
        rhs = self._r[self._cols]                                           # (4, 3)
        try:
            forces = np.linalg.solve(jt, rhs[..., None])[..., 0]           # J_cp^T f = r_leg
        except np.linalg.LinAlgError:   # a singular leg (fully stretched): no estimate
            forces = np.zeros((4, 3))
        self.forces_world = forces
        return forces.copy()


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
