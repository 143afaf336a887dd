"""The quadruped's payload observers (6b)/(7b) for tau_1 and (6c)/(7c) for tau_2.

Nominal model (paper (1c), (1d)), body frame:
    omega_dot = I^-1 (-omega x I omega + sum_i r_i(q) x f_i) + tau_1          (1c)
    v_dot     = g(theta) + (1/m) sum_i f_i + tau_2                              (1d)
with omega the trunk angular velocity [rad/s], v the CoM velocity in body axes [m/s], f_i the
ground reaction forces on the feet in body axes [N], r_i the foot positions relative to the CoM
in body axes [m], I the composite inertia about the CoM in body axes [kg m^2] (pinocchio),
m the total mass [kg], g(theta) = R^T [0, 0, -9.81]. As in the paper, (1d) omits the
-omega x v transport term; tau_2 absorbs it (small at walking rates).

Inputs per step: a :class:`BaseState` (estimator output) and the GRFs applied over the last
interval (the WBC's commanded contact forces of the previous tick), body frame, (4, 3).
Output: :class:`QuadrupedObserverEstimate`, including the estimated external force on the
robot in world axes, m R tau_2 [N], which the run summary compares with the true cable force.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cabletow.bench_timing import summarise
from cabletow.models import a1
from cabletow.observers.disturbance import HighGainObserver, HighGainParams
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadruped.kinematics import GRAVITY_M_S2, A1Kinematics
from cabletow.types import BaseState


@parameters
class QuadrupedObserverParams:
    """Gains of (6b), (6c), (7b), (7c)."""

    enabled: bool = param(True, UNITLESS)
    """False: both estimates held at zero (the ablation; ``--set observer.enabled``)."""
    epsilon: float = param(0.1, "s", (1e-3, 1.0), tunable=True)
    """High-gain time scale eps of (6b)-(7c): error poles at about -1/eps; the steady error
    bound (8) scales with it (``--set observer.epsilon`` sets both robots'). 0.1, not the
    quadrotor's 0.05: the estimated velocity's noise at the trot's 3-15 Hz already dominates at
    0.05 (implementation error 0.54 in ``indoor``, 0.22 at 0.1; docs/observers.md)."""
    beta_1: float = param(1.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """(6b) gain on omega - omega_hat. With beta_2 = 2 beta_1 = 2: a double pole at -1/eps."""
    beta_2: float = param(2.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """(7b) gain on omega - omega_hat."""
    gamma_1: float = param(1.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """(6c) gain on v - v_hat."""
    gamma_2: float = param(2.0, UNITLESS, (1e-3, 100.0), tunable=True)
    """(7c) gain on v - v_hat."""
    dt_min_s: float = param(1e-4, "s", (1e-6, 0.01))
    """Lower clamp of the sample interval."""
    dt_max_s: float = param(0.05, "s", (1e-3, 1.0))
    """Upper clamp of the sample interval (a longer gap is integrated as this long)."""
    max_tau_1_rad_s2: float = param(200.0, "rad/s^2", (1.0, 1e4))
    """Sanity bound on |tau_1| components; beyond it the estimate is flagged."""
    max_tau_2_m_s2: float = param(50.0, "m/s^2", (1.0, 1e3))
    """Sanity bound on |tau_2| components; beyond it the estimate is flagged."""

    def __post_init__(self) -> None:
        if self.dt_max_s < self.dt_min_s:
            raise ValueError("dt_max_s must be >= dt_min_s")


@dataclass(frozen=True)
class QuadrupedObserverEstimate:
    """Output of :class:`QuadrupedObserver` at one sample."""

    t: float
    """Sample time [s]."""
    tau_1: np.ndarray
    """Angular disturbance (1c), body axes [rad/s^2] (3,)."""
    tau_2: np.ndarray
    """Linear disturbance (1d), body axes [m/s^2] (3,)."""
    force_world_n: np.ndarray
    """Estimated external force on the robot m R tau_2, world axes [N] (3,)."""
    omega_hat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """(7b) state: trunk angular velocity estimate, body [rad/s] (3,)."""
    v_hat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """(7c) state: CoM velocity estimate, body [m/s] (3,)."""
    ok: bool = True
    """False when this sample was rejected (estimate held) or is out of bounds."""
    enabled: bool = True


class QuadrupedObserver:
    """tau_1, tau_2 observers of the A1; one :meth:`step` per estimator sample.

    The step runs at the estimator rate on 3-vectors, so after the pinocchio pass (ccrba) its
    arithmetic is done on Python floats: numpy's per-call overhead on (3,) arrays dominated it
    (bench ``quadruped_observer.step``). The nominal model only needs body-frame quantities
    (I, r_i, v_com in body axes), so pinocchio evaluates it at the trunk-at-origin
    configuration (base pose identity, v = [R^T v_world, omega, dq]), where world axes are
    body axes: no rotation to world and back (the same values up to rounding)."""

    def __init__(self, params: QuadrupedObserverParams = QuadrupedObserverParams(),
                 kinematics: A1Kinematics | None = None) -> None:
        self.params = params
        self.kin = A1Kinematics() if kinematics is None else kinematics
        common = dict(epsilon=params.epsilon, dim=3, enabled=params.enabled,
                      dt_min_s=params.dt_min_s, dt_max_s=params.dt_max_s)
        self.obs_1 = HighGainObserver(HighGainParams(k1=params.beta_1, k2=params.beta_2, **common))
        self.obs_2 = HighGainObserver(HighGainParams(k1=params.gamma_1, k2=params.gamma_2, **common))
        # pinocchio (q, v) of the current sample, trunk at the origin: one buffer, whose
        # q[0:7] stay the identity pose; [7:] is filled in place
        nq, nv = self.kin.model.nq, self.kin.model.nv
        self._qv = np.zeros(nq + nv)
        self._q, self._v = self._qv[:nq], self._qv[nq:]
        self._q[:] = pin.neutral(self.kin.model)

    def reset(self) -> None:
        self.obs_1.reset()
        self.obs_2.reset()

    def _nominal(self, base: BaseState, f: list[float], quat: tuple[float, float, float, float],
                 check_finite: bool = True
                 ) -> tuple[list[float], list[float], list[float], list[float], tuple, float]:
        """The nominal model on floats: (omega, v_com_body, f_nominal_1c, f_nominal_1d, R (rows),
        sum of the configuration (p, q, v_body, omega, dq), for the finiteness check). ``f``:
        the 12 GRF components (foot-major, body axes), ``quat``: the unit (w, x, y, z)
        quaternion. With ``check_finite`` a non-finite configuration returns early (empty
        lists), before pinocchio sees it."""
        kin = self.kin
        m, d = kin.model, kin.data
        w, x, y, z = quat
        # R = quat_to_rot(quat), body -> world
        r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
        r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
        r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        vw0, vw1, vw2 = np.asarray(base.v_world, dtype=float).tolist()
        omega = np.asarray(base.omega_body, dtype=float).tolist()
        # q = [0, identity, joints], v = [R^T v_world, omega, dq] (pinocchio joint order)
        qv = [*_pin_order(np.asarray(base.q, dtype=float).tolist()),
              r00 * vw0 + r10 * vw1 + r20 * vw2, r01 * vw0 + r11 * vw1 + r21 * vw2,
              r02 * vw0 + r12 * vw1 + r22 * vw2, *omega,
              *_pin_order(np.asarray(base.dq, dtype=float).tolist())]
        # the base position does not enter the model; it is checked like the rest
        px, py, pz = np.asarray(base.p_world, dtype=float).tolist()
        check = sum(qv) + px + py + pz
        if check_finite and not math.isfinite(check):
            return [], [], [], [], (), check
        self._qv[7:] = qv
        # ccrba: composite inertia I about the CoM, CoM, joint placements and the centroidal
        # momentum h_g = A_g v (its linear part is m * v_com), all in body axes here
        pin.ccrba(m, d, self._q, self._v)
        (a00, a01, a02), (_, a11, a12), (_, _, a22) = d.Ig.inertia.tolist()  # symmetric
        cx, cy, cz = d.com[0].tolist()
        # (1c): I^-1 (sum_i r_i x f_i - omega x I omega), r_i = p_foot_i - com (body axes).
        # Only the 4 foot frames are placed.
        mx = my = mz = 0.0
        ufp = pin.updateFramePlacement
        for fid, fx, fy, fz in zip(kin.foot_ids, f[0::3], f[1::3], f[2::3]):
            px, py, pz = ufp(m, d, fid).translation.tolist()
            dx, dy, dz = px - cx, py - cy, pz - cz
            mx += dy * fz - dz * fy
            my += dz * fx - dx * fz
            mz += dx * fy - dy * fx
        wx, wy, wz = omega
        ix = a00 * wx + a01 * wy + a02 * wz            # I omega
        iy = a01 * wx + a11 * wy + a12 * wz
        iz = a02 * wx + a12 * wy + a22 * wz
        bx = mx - (wy * iz - wz * iy)                  # sum r_i x f_i - omega x I omega
        by = my - (wz * ix - wx * iz)
        bz = mz - (wx * iy - wy * ix)
        # I^-1 b by the adjugate (I: symmetric positive definite 3x3)
        c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
        c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
        det = a00 * c00 + a01 * c01 + a02 * c02
        f1 = [(c00 * bx + c01 * by + c02 * bz) / det,                                  # (1c)
              (c01 * bx + c11 * by + c12 * bz) / det,
              (c02 * bx + c12 * by + c22 * bz) / det]
        mass = kin.mass_kg
        g = -GRAVITY_M_S2                               # g(theta) = R^T [0, 0, -g]
        f0, f1_, f2_ = f[0::3], f[1::3], f[2::3]      # sum_i f_i, the same additions
        fsx = 0.0 + f0[0] + f0[1] + f0[2] + f0[3]
        fsy = 0.0 + f1_[0] + f1_[1] + f1_[2] + f1_[3]
        fsz = 0.0 + f2_[0] + f2_[1] + f2_[2] + f2_[3]
        f2 = [r20 * g + fsx / mass, r21 * g + fsy / mass, r22 * g + fsz / mass]      # (1d)
        hx, hy, hz = d.hg.linear.tolist()               # v_com = h_g,lin / m, body axes
        v_body = [hx / mass, hy / mass, hz / mass]
        return omega, v_body, f1, f2, ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)), check

    def nominal(self, base: BaseState, forces_body: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(omega, v_com_body, f_nominal_1c, f_nominal_1d, R) of the nominal model."""
        f = np.asarray(forces_body, dtype=float).reshape(12).tolist()
        quat = np.asarray(base.quat_wxyz, dtype=float)
        w, x, y, z = (quat / np.linalg.norm(quat)).tolist()
        omega, v_body, f1, f2, rows, _ = self._nominal(base, f, (w, x, y, z), False)
        return np.array(omega), np.array(v_body), np.array(f1), np.array(f2), np.array(rows)

    def step(self, base: BaseState, forces_body: np.ndarray,
             phi_hat_1: np.ndarray | None = None, phi_hat_2: np.ndarray | None = None
             ) -> QuadrupedObserverEstimate:
        """Advance both observers to ``base.t`` [s]. ``forces_body``: (4, 3) GRFs on the feet
        [N], body axes, Unitree order, applied since the previous sample. ``phi_hat_*``: the
        Remark 2 priors for d/dt tau (default 0)."""
        p = self.params
        fa = np.asarray(forces_body, dtype=float)
        f = fa.ravel().tolist()
        w, x, y, z = np.asarray(base.quat_wxyz, dtype=float).tolist()
        qn = w * w + x * x + y * y + z * z
        finite = math.isfinite(qn) and qn > 1e-12 and math.isfinite(sum(f))
        if finite:
            if len(f) != 12:
                fa.reshape(4, 3)   # raises like the (4, 3) reshape of the nominal model
            n = math.sqrt(qn)
            # the nominal model also checks the configuration it is given is finite
            omega, v_body, f1, f2, rot, check = self._nominal(base, f, (w / n, x / n, y / n, z / n))
            finite = math.isfinite(check)
        if finite:
            tau_1, omega_hat, ok1 = self.obs_1.advance(base.t, omega, f1, _as_list(phi_hat_1))  # (6b),(7b)
            tau_2, v_hat, ok2 = self.obs_2.advance(base.t, v_body, f2, _as_list(phi_hat_2))     # (6c),(7c)
            ok = ok1 and ok2
        else:
            rot = _EYE_ROWS
            tau_1, omega_hat = self.obs_1.estimate()
            tau_2, v_hat = self.obs_2.estimate()
            ok = False
        b1, b2 = p.max_tau_1_rad_s2, p.max_tau_2_m_s2
        s0, s1, s2 = tau_1
        t0, t1, t2 = tau_2
        ok = (ok and -b1 <= s0 <= b1 and -b1 <= s1 <= b1 and -b1 <= s2 <= b1   # NaN fails too
              and -b2 <= t0 <= b2 and -b2 <= t1 <= b2 and -b2 <= t2 <= b2)
        mass = self.kin.mass_kg
        (q00, q01, q02), (q10, q11, q12), (q20, q21, q22) = rot
        out = np.array([s0, s1, s2, t0, t1, t2,
                        mass * q00 * t0 + mass * q01 * t1 + mass * q02 * t2,      # m R tau_2
                        mass * q10 * t0 + mass * q11 * t1 + mass * q12 * t2,
                        mass * q20 * t0 + mass * q21 * t1 + mass * q22 * t2,
                        *omega_hat, *v_hat])
        est = _new_estimate(QuadrupedObserverEstimate)   # the frozen dataclass, filled directly
        est.__dict__.update(t=float(base.t), tau_1=out[0:3], tau_2=out[3:6],
                            force_world_n=out[6:9], omega_hat=out[9:12], v_hat=out[12:15],
                            ok=ok, enabled=p.enabled)
        return est


def _as_list(phi_hat) -> list[float] | None:
    """A Remark 2 prior (anything that broadcasts to (3,)) as the float list the observer takes."""
    return None if phi_hat is None else np.broadcast_to(np.asarray(phi_hat, dtype=float), (3,)).tolist()


_pin_order = operator.itemgetter(*a1.PIN_TO_UNITREE.tolist())   # a1.unitree_to_pin on a list
_EYE_ROWS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
# QuadrupedObserverEstimate(...) without its generated __init__ (which sets each field of the
# frozen dataclass through object.__setattr__, ~1 us): step() fills every field (a unit test
# checks the set of fields against the dataclass)
_new_estimate = object.__new__


def bench_quadruped_observer(n: int = 2000) -> dict:
    """Timing of :meth:`QuadrupedObserver.step` (pinocchio nominal model + both observers)."""
    import time

    from cabletow.models import a1

    dut = QuadrupedObserver()
    rng = np.random.default_rng(0)
    times = []
    for k in range(n):
        base = BaseState(t=k * 0.002, quat_wxyz=np.array([1.0, 0, 0, 0]),
                         p_world=np.array([0, 0, 0.3]), v_world=rng.normal(0, 0.1, 3),
                         omega_body=rng.normal(0, 0.1, 3),
                         q=a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.01, 12),
                         dq=rng.normal(0, 0.1, 12), contact=np.ones(4, bool))
        forces = np.tile([0.0, 0.0, 33.7], (4, 1))
        t0 = time.perf_counter()
        dut.step(base, forces)
        times.append(time.perf_counter() - t0)
    return {"quadruped_observer.step": summarise(times, warmup=100, rate_hz=500)}
