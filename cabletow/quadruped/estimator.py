"""Floating-base state estimator of the A1: an MIT-Cheetah-style linear Kalman filter.

Orientation and angular rate come straight from the IMU (quaternion body->world, gyro). The
filter state, all in world axes, is

    x = [p_base (3), v_base (3), p_foot_FR, p_foot_FL, p_foot_RR, p_foot_RL (3 each),
         c (3)]                                                                      (21,)

Process model (dt from the LowState stamps, clamped): the accelerometer's specific force,
rotated to world, plus gravity drives v; feet are constant (random walk, small when in
stance, huge in swing so a swinging foot's state simply follows the kinematics), except that a
stance foot's centre rolls along with its calf about the contact point (``rolling_radius_m``)
and creeps at c, the stance feet's common contact-point velocity (slow, Gauss-Markov). The
rolling model is first order and its error depends on load and gait (towing a payload it left
v 7 mm/s slow and p 8 mm behind while walking): c takes up what it misses, observable because
the lidar odometry pins the position the creeping feet carry.
Measurements every sample:
  * p_foot_i - p_base = R r_i(q)                     leg kinematics, pinocchio (12 rows)
  * v_base - c = -R (omega x r_i + J_i(q) dq_i + w_i x d)  stance foot's contact point moves
                                                      at c (d: rolling_radius_m below the foot
                                                      centre; 3 rows per leg; variance
                                                      inflated off contact)
  * p_foot_i,z = ground height + foot radius          (1 row per leg; inflated off contact)
and, when it arrives (latency tolerated: applied on arrival), the lidar-odometry position
p_base (3 rows) from :meth:`QuadrupedEstimator.update_odometry`, which bounds the drift.

A foot's velocity measurement is trusted only after it has been in contact for
``touchdown_settle_samples`` samples (variance x ``touchdown_inflation`` before): at touchdown
the foot is still moving (impact, sinking into the ground) while flagged in contact, and those
samples put spikes of 0.2-0.3 m/s into v (measured in the sim against ground truth; the
MIT Cheetah estimator's stance-phase trust window does the same).

(The feet's ground reaction forces in the published estimate come from the joint torques at
this estimated state: :mod:`cabletow.quadruped.contact_forces`, run by the estimator node.)

Contact detection from ``LowState.foot_force`` with hysteresis: a foot touches down only when
its force stays above ``contact_on_force_n`` for ``contact_on_samples`` samples *and* its
kinematic height is within ``contact_height_tol_m`` of the ground estimate (guards against
a false spike of the sensor on a swinging foot); it lifts off after ``contact_off_samples``
samples below ``contact_off_force_n``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from scipy.linalg.blas import dtrsm as _dtrsm
from scipy.linalg.lapack import dgesv as _dgesv
from scipy.linalg.lapack import dpotrf as _dpotrf

from cabletow.bench_timing import summarise
from cabletow.models import a1
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadruped.kinematics import GRAVITY_M_S2, A1Kinematics
from cabletow.types import BaseState, LowState


@parameters
class EstimatorParams:
    """Noise model and contact logic of :class:`QuadrupedEstimator`."""

    dt_min_s: float = param(1e-4, "s", (1e-6, 0.01))
    """Lower clamp of the sample interval."""
    dt_max_s: float = param(0.02, "s", (1e-3, 1.0))
    """Upper clamp of the sample interval."""
    pos_process_std_m_sqrt_s: float = param(0.02, "m/s^0.5", (0.0, 10.0))
    """Base position random walk (per sqrt(s))."""
    accel_noise_std_m_s2: float = param(0.5, "m/s^1.5", (0.0, 100.0))
    """Accelerometer noise density driving v (m/s^2 per sqrt(Hz)): it enters Q as std^2 dt."""
    foot_stance_std_m_sqrt_s: float = param(0.01, "m/s^0.5", (0.0, 10.0))
    """Stance-foot position random walk (slip), per sqrt(s)."""
    foot_swing_std_m_sqrt_s: float = param(10.0, "m/s^0.5", (0.0, 1000.0))
    """Swing-foot position random walk, per sqrt(s) (effectively free)."""
    kin_pos_std_m: float = param(0.005, "m", (1e-6, 1.0))
    """Leg-kinematics foot position measurement noise."""
    kin_vel_std_m_s: float = param(0.05, "m/s", (1e-6, 10.0))
    """Stance-foot-at-rest velocity measurement noise."""
    foot_height_std_m: float = param(0.02, "m", (1e-6, 1.0))
    """Stance-foot height = ground measurement noise."""
    swing_inflation: float = param(1e4, UNITLESS, (1.0, 1e9))
    """Variance multiplier of the velocity/height measurements of a foot off contact."""
    odom_pos_std_m: float = param(0.02, "m", (1e-6, 10.0))
    """Lidar-odometry position noise."""
    odom_gate_m: float = param(2.0, "m", (0.0, 1000.0))
    """Odometry residuals larger than this are rejected as outliers (after the first)."""
    ground_height_m: float = param(0.0, "m", (-100.0, 100.0))
    """Initial ground height, world z."""
    ground_track_gain_1_s: float = param(2.0, "1/s", (0.0, 1000.0))
    """Bandwidth of the ground-height estimate from the stance feet (first order: each sample
    moves it by min(1, gain dt) of the way)."""
    initial_xy_m: tuple[float, float] = param((0.0, 0.0), "m", (-1e4, 1e4))
    """Base x, y at start-up, world (odometry corrects it)."""
    initial_xy_std_m: float = param(1.0, "m", (1e-6, 1000.0))
    """Std of the start-up x, y."""
    contact_on_force_n: float = param(20.0, "N", (0.0, 1000.0))
    """Foot force above which a touchdown is considered."""
    contact_off_force_n: float = param(10.0, "N", (0.0, 1000.0))
    """Foot force below which a lift-off is considered (at most the touchdown force: hysteresis)."""
    contact_on_samples: int = param(2, UNITLESS, (1, 1000))
    """Consecutive samples needed to declare contact."""
    contact_off_samples: int = param(2, UNITLESS, (1, 1000))
    """Consecutive samples needed to declare lift-off."""
    contact_height_tol_m: float = param(0.08, "m", (0.0, 1.0))
    """A touching-down foot must be this close to the ground estimate."""
    rolling_radius_m: float = param(0.0061, "m", (0.0, 0.05))
    """Effective rolling radius of a stance foot: the point this far below the foot centre
    (world z), moving with the calf, is the one at rest (0: the foot centre; the foot sphere's
    radius, 0.02 m: pure rolling). Calibrated with `cabletow calibrate rolling-radius` (sim,
    indoor, towing alone at 0.3 m/s, 4-14 s, creep state frozen, against ground truth):
    0.0061 m (forward-velocity bias -7.1 mm/s at 0, +16.1 mm/s at 0.02)."""
    touchdown_settle_samples: int = param(10, UNITLESS, (0, 10000))
    """Samples after a touchdown during which the foot's velocity is barely trusted."""
    touchdown_inflation: float = param(100.0, UNITLESS, (1.0, 1e9))
    """Variance multiplier of a settling foot's velocity measurement."""
    creep_std_m_s: float = param(0.02, "m/s", (0.0, 1.0))
    """Steady-state std of the stance feet's creep velocity c (a first-order Gauss-Markov
    process, mean 0; also its std at start-up, where c = 0)."""
    creep_time_constant_s: float = param(10.0, "s", (0.01, 1e4))
    """Correlation time of c: long against a stride, so the odometry and not the gait's ripple
    sets c; finite, so a one-off correction (a slip) does not leave the feet creeping."""

    def __post_init__(self) -> None:
        if self.dt_max_s < self.dt_min_s:
            raise ValueError("dt_max_s must be >= dt_min_s")
        if self.contact_off_force_n > self.contact_on_force_n:
            raise ValueError("contact_off_force_n must be <= contact_on_force_n (hysteresis)")


N_Z = 19
"""Rows of the per-sample measurement update (module docstring): the 12 kinematic foot
positions, the 4 stance-foot velocity measurements fused into one of v_base (3), the 4 foot
heights."""
N_X = 21
"""States: p_base, v_base, the four feet, the creep velocity c (module docstring)."""
C = slice(18, 21)
"""Where c sits in the state."""
_ONES_X2 = np.ones(N_X * N_X)   # sum of an (N_X, N_X) array as one dot (its finiteness check)


_Rot = tuple[float, float, float, float, float, float, float, float, float]
"""R body -> world, row-major, as floats."""


class _Sample(NamedTuple):
    """One LowState as the filter reads it: the unit quaternion, arrays and float lists."""

    quat: tuple[float, float, float, float]
    omega: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    omega_list: list[float]
    accel: list[float]
    q_list: list[float]
    dq_list: list[float]
    force: list[float]


def _read_sample(ls: LowState) -> _Sample | None:
    """``ls`` with its quaternion normalised; None if anything is not finite or the quaternion
    is zero."""
    qw, qx, qy, qz = np.asarray(ls.imu_quat_wxyz, dtype=float).tolist()
    qn = qw * qw + qx * qx + qy * qy + qz * qz
    omega = np.asarray(ls.imu_gyro, dtype=float)
    q = np.asarray(ls.q, dtype=float)
    dq = np.asarray(ls.dq, dtype=float)
    om, ac = omega.tolist(), np.asarray(ls.imu_accel, dtype=float).tolist()
    ql, dql = q.tolist(), dq.tolist()
    force = np.asarray(ls.foot_force, dtype=float).tolist()
    check = sum(om) + sum(ac) + sum(ql) + sum(dql) + sum(force)
    if not (math.isfinite(ls.t) and math.isfinite(qn) and qn > 1e-12 and math.isfinite(check)):
        return None
    n = math.sqrt(qn)
    return _Sample((qw / n, qx / n, qy / n, qz / n), omega, q, dq, om, ac, ql, dql, force)


def _rotation(w: float, x: float, y: float, z: float) -> _Rot:
    """R = quat_to_rot(quat), body -> world, of a unit quaternion, on floats."""
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def _rotate(rot: _Rot, b: list[float]) -> tuple[float, float, float]:
    """R b on floats."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
    bx, by, bz = b
    return (r00 * bx + r01 * by + r02 * bz, r10 * bx + r11 * by + r12 * bz,
            r20 * bx + r21 * by + r22 * bz)


class QuadrupedEstimator:
    """Linear KF base estimator; see the module docstring.

    ``update_low_state(ls) -> BaseState`` once per low-level sample; ``update_odometry`` when a
    lidar-odometry pose arrives. A non-finite sample is rejected (counted in ``n_rejected``) and
    the previous estimate is returned (``last_ok`` False).

    The per-sample update uses the measurement model's structure (see :meth:`_legs_update`):
    the four velocity measurements, all of v_base with per-leg diagonal noise, enter as their
    information-weighted mean (3 rows instead of 12: the same posterior, exactly, in exact
    arithmetic), so the innovation covariance is 19x19; it is factored by Cholesky and the
    gain never formed. Small-vector arithmetic is done on Python floats (numpy's per-call
    overhead dominated it; bench ``estimator.step``).
    """

    N_X = N_X

    def __init__(self, params: EstimatorParams = EstimatorParams(),
                 kinematics: A1Kinematics | None = None) -> None:
        self.params = params
        self.kin = A1Kinematics() if kinematics is None else kinematics
        self.x = np.zeros(self.N_X)
        self.P = np.eye(self.N_X)
        self.t_prev: float | None = None
        self.contact = np.zeros(4, dtype=bool)
        self._contact_key: tuple[bool, ...] = (False,) * 4
        self._stance_samples = [0] * 4
        self._noise_key: tuple[bool, ...] = (False,) * 8   # contact flags + settled flags
        self._on_count = [0] * 4
        self._off_count = [0] * 4
        self.ground_z_m = params.ground_height_m
        self.n_rejected = 0
        self.n_odom = 0
        self.last_ok = True
        self._last: BaseState | None = None
        self._prior: tuple[np.ndarray, np.ndarray, float] | None = None   # see set_prior
        # Constant measurement matrix: [p_rel (12); v (3, fused); foot z (4)].
        h = np.zeros((N_Z, self.N_X))
        for i in range(4):
            h[3 * i:3 * i + 3, 0:3] = -np.eye(3)
            h[3 * i:3 * i + 3, 6 + 3 * i:9 + 3 * i] = np.eye(3)
            h[15 + i, 8 + 3 * i] = 1.0
        h[12:15, 3:6] = np.eye(3)
        h[12:15, C] = -np.eye(3)
        self.H = h
        self.HT = h.T.copy()
        # F of the prediction: p += v dt, a stance foot += c dt, the rest identity. Its dt
        # entries F[i, 3 + i] are set per sample, and F[foot_i, c] = dt for the stance feet
        self._f = np.eye(self.N_X)
        self._f_dt = self._f.reshape(-1)[3:3 * self.N_X:self.N_X + 1]
        self._f_creep = [self._f[6 + 3 * i:9 + 3 * i, C] for i in range(4)]   # (3, 3) views
        self._f_key: tuple[tuple[bool, ...], float] | None = None
        # (N_X + 1, 19) work buffer of _legs_update: rows 0..N_X-1 P H^T, the last the innovation
        self._work = np.empty((self.N_X + 1, N_Z))
        # per contact set (4 bools): process-noise rates (N_X,) [x^2/s], measurement variances
        # (19,) and the weights of the four velocity measurements in their fused mean
        self._noise: dict[tuple[bool, ...], tuple[np.ndarray, np.ndarray, tuple[float, ...]]] = {}

    # ------------------------------------------------------------------ helpers
    def set_prior(self, xy_world: np.ndarray, v_world: np.ndarray, xy_std_m: float) -> bool:
        """Start from this base x, y [m] (std ``xy_std_m``) and velocity [m/s], world, instead
        of ``initial_xy_m`` at rest: a restarted estimator on a walking robot, seeded from the
        robot's own predicted trajectory, would otherwise publish the start-up position and
        zero velocity until odometry arrives (the MPC sprinted back to it and the A1 fell).
        Only before the first sample; returns True if taken."""
        xy = np.asarray(xy_world, dtype=float).reshape(-1)[:2]
        v = np.asarray(v_world, dtype=float).reshape(3)
        if self.t_prev is not None or not (np.all(np.isfinite(xy)) and np.all(np.isfinite(v))
                                           and math.isfinite(xy_std_m) and xy_std_m > 0.0):
            return False
        self._prior = (xy.copy(), v.copy(), float(xy_std_m))
        return True

    def _initialise(self, rot: np.ndarray, r_body: np.ndarray) -> None:
        p = self.params
        r_world = r_body @ rot.T
        z = self.ground_z_m + a1.FOOT_RADIUS_M - float(np.mean(r_world[:, 2]))
        if self._prior is None:
            xy, v, xy_std = np.asarray(p.initial_xy_m, dtype=float), np.zeros(3), p.initial_xy_std_m
        else:
            xy, v, xy_std = self._prior
        base = np.array([xy[0], xy[1], z])
        x = np.empty(self.N_X)
        x[0:3] = base
        x[3:6] = v
        x[6:18] = (base + r_world).ravel()
        x[C] = 0.0
        self.x = x
        var = np.full(self.N_X, 0.05**2)
        var[0:2] = xy_std**2
        var[3:6] = 0.1**2
        var[6:18] = np.tile([xy_std**2, xy_std**2, 0.05**2], 4)
        var[C] = p.creep_std_m_s**2
        self.P = np.diag(var)

    def _detect_contact(self, foot_force: list[float], foot_z: list[float]) -> None:
        """Contact hysteresis (module docstring), per foot on plain floats/bools."""
        p = self.params
        ground = self.ground_z_m + a1.FOOT_RADIUS_M
        tol, f_on, f_off = p.contact_height_tol_m, p.contact_on_force_n, p.contact_off_force_n
        n_on, n_off = p.contact_on_samples, p.contact_off_samples
        contact, on, off = list(self._contact_key), self._on_count, self._off_count
        for i in range(4):
            c, f = contact[i], foot_force[i]
            near = abs(foot_z[i] - ground) <= tol
            on_i = on[i] + 1 if (f > f_on and near and not c) else 0
            off_i = off[i] + 1 if (f < f_off and c) else 0
            c = (c or on_i >= n_on) and not off_i >= n_off
            contact[i], on[i], off[i] = c, 0 if c else on_i, off_i if c else 0
        key = tuple(contact)
        if key != self._contact_key:
            self._contact_key = key
            self.contact = np.array(contact, dtype=bool)
        n_settle = p.touchdown_settle_samples
        ages = self._stance_samples = [a + 1 if c else 0 for a, c in zip(self._stance_samples, contact)]
        self._noise_key = (*key, *(a > n_settle for a in ages))

    def _noise_of(self, key: tuple[bool, ...]
                  ) -> tuple[np.ndarray, np.ndarray, tuple[float, ...]]:
        """(process-noise rates q (N_X,), measurement variances r (19,), velocity weights (4,))
        for a contact set and its settled feet (``key``: 4 contact flags, then 4 settled
        flags): Q = q dt; stance feet: slip random walk and the nominal velocity/height
        variances (a velocity not yet settled: x touchdown_inflation), swing feet: the large
        random walk and inflated variances.
        The four velocity measurements z_i of v (variances s_i I) are fused into
        sum_i w_i z_i, w_i = (1/s_i) / sum_j (1/s_j), of variance 1 / sum_j (1/s_j)."""
        entry = self._noise.get(key)
        if entry is None:
            p = self.params
            contact = np.array(key[:4], dtype=bool)
            settled = np.array(key[4:], dtype=bool)
            q = np.empty(self.N_X)
            q[0:3] = p.pos_process_std_m_sqrt_s**2
            q[3:6] = p.accel_noise_std_m_s2**2
            q[6:18] = np.repeat(np.where(contact, p.foot_stance_std_m_sqrt_s**2,
                                         p.foot_swing_std_m_sqrt_s**2), 3)
            q[C] = 2.0 * p.creep_std_m_s**2 / p.creep_time_constant_s
            infl = np.where(contact, 1.0, p.swing_inflation)
            vel_infl = np.where(contact & ~settled, p.touchdown_inflation, infl)
            info = (1.0 / (vel_infl * p.kin_vel_std_m_s**2)).tolist()
            total = sum(info)
            r = np.empty(N_Z)
            r[0:12] = p.kin_pos_std_m**2
            r[12:15] = 1.0 / total
            r[15:19] = infl * p.foot_height_std_m**2
            entry = self._noise[key] = (q, r, tuple(i / total for i in info))
        return entry

    # ------------------------------------------------------------------ API
    def update_low_state(self, ls: LowState) -> BaseState:
        """Fuse one low-level sample; returns the base estimate at ``ls.t``."""
        sample = _read_sample(ls)
        if sample is None:
            return self._reject()
        rot = _rotation(*sample.quat)
        r_body, v_body, rel = self._feet_in_body(sample, rot)
        r_world = [_rotate(rot, b) for b in r_body]
        dt = self._interval(ls.t, rot, r_body)
        if dt is None:
            return self._reject()
        xs = self.x.tolist()
        P = self.P
        if dt > 0.0:
            P = self._predict(xs, rot, sample.accel, rel, dt)
        # contacts (kinematic foot height from the predicted base)
        x2 = xs[2]
        self._detect_contact(sample.force, [x2 + rw[2] for rw in r_world])
        _, r_var, weights = self._noise_of(self._noise_key)
        innov = self._innovation(xs, rot, r_world, v_body, weights)
        xs = self._legs_update(P, xs, innov, r_var)
        if dt > 0.0:
            self._track_ground(xs, dt)
        self.t_prev = float(ls.t)
        self.last_ok = True
        self._last = BaseState(t=float(ls.t), quat_wxyz=np.array(sample.quat),
                               p_world=np.array(xs[0:3]), v_world=np.array(xs[3:6]),
                               omega_body=sample.omega.copy(), q=sample.q.copy(), dq=sample.dq.copy(),
                               contact=self.contact.copy())
        return self._last

    def _feet_in_body(self, sample: _Sample, rot: _Rot) -> tuple[list, list, list | None]:
        """Foot positions r_i and omega x r_i + J_i dq_i, body axes; with a rolling radius the
        velocities are the contact point's (at rest in stance) and ``rel`` its velocity relative
        to the foot centre, w_i x d (the centre rolls at -R rel_i, world); else ``rel`` is None."""
        rho = self.params.rolling_radius_m
        r20, r21, r22 = rot[6:9]
        contact_offset = None if rho == 0.0 else [-rho * r20, -rho * r21, -rho * r22]  # R^T (0, 0, -rho)
        r_body, v_body, *more = self.kin.feet_in_body_motion(sample.q_list, sample.dq_list, sample.omega_list,
                                                             contact_offset)
        return r_body, v_body, (more[0] if more else None)

    def _interval(self, t: float, rot: _Rot, r_body: list) -> float | None:
        """The sample interval dt [s], clamped; 0 on the first sample (which initialises the
        filter), None if ``t`` does not advance."""
        if self.t_prev is None:
            self._initialise(np.array((rot[0:3], rot[3:6], rot[6:9])), np.array(r_body))
            return 0.0
        dt_raw = t - self.t_prev
        if dt_raw <= 0.0:
            return None
        return min(max(dt_raw, self.params.dt_min_s), self.params.dt_max_s)

    def _predict(self, xs: list[float], rot: _Rot, accel: list[float], rel: list | None, dt: float) -> np.ndarray:
        """The process model over dt (module docstring), ``xs`` in place: a_world = R a_imu + g
        drives p, v; a stance foot's centre rolls along and creeps, x_foot += (c - R rel_i) dt;
        c decays to 0 (Gauss-Markov). Sets and returns P = F P F^T + Q dt."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        a0, a1_, a2 = accel
        a0, a1_, a2 = (r00 * a0 + r01 * a1_ + r02 * a2, r10 * a0 + r11 * a1_ + r12 * a2,
                       r20 * a0 + r21 * a1_ + r22 * a2 - GRAVITY_M_S2)
        p0, p1, p2, v0, v1, v2 = xs[0:6]
        xs[0:6] = (p0 + (v0 * dt + 0.5 * a0 * dt * dt), p1 + (v1 * dt + 0.5 * a1_ * dt * dt),
                   p2 + (v2 * dt + 0.5 * a2 * dt * dt), v0 + a0 * dt, v1 + a1_ * dt, v2 + a2 * dt)
        c0, c1, c2 = xs[18:21]
        decay = math.exp(-dt / self.params.creep_time_constant_s)
        xs[18:21] = (c0 * decay, c1 * decay, c2 * decay)
        for i, in_contact in enumerate(self._contact_key):
            if in_contact:
                j = 6 + 3 * i
                bx, by, bz = rel[i] if rel is not None else (0.0, 0.0, 0.0)
                xs[j:j + 3] = (xs[j] + (c0 - (r00 * bx + r01 * by + r02 * bz)) * dt,
                               xs[j + 1] + (c1 - (r10 * bx + r11 * by + r12 * bz)) * dt,
                               xs[j + 2] + (c2 - (r20 * bx + r21 * by + r22 * bz)) * dt)
        # F P F^T + Q dt with F: p += v dt, stance foot += c dt, c *= decay
        f = self._f
        self._f_dt[:] = dt
        if self._f_key != (self._contact_key, dt):
            self._f_key = (self._contact_key, dt)
            for block, in_contact in zip(self._f_creep, self._contact_key):
                np.fill_diagonal(block, dt if in_contact else 0.0)
            np.fill_diagonal(self._f[C, C], decay)
        P = (f @ self.P) @ f.T                    # a new C-contiguous array
        P.reshape(-1)[::self.N_X + 1] += self._noise_of(self._noise_key)[0] * dt
        self.P = P
        return P

    def _innovation(self, xs: list[float], rot: _Rot, r_world: list, v_body: list,
                    weights: tuple[float, ...]) -> list[float]:
        """z - H x of the 19 measurements (module docstring), on floats."""
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot
        w0, w1, w2, w3 = weights
        px, py, pz = xs[0:3]
        innov = []
        for i, (zx, zy, zz) in enumerate(r_world):   # p_foot_i - p_base = R r_i
            j = 6 + 3 * i
            innov += (zx - (xs[j] - px), zy - (xs[j + 1] - py), zz - (xs[j + 2] - pz))
        # v_base - c = -R (omega x r_i + J_i dq_i), fused over the legs: -R sum_i w_i (...)
        (ax, ay, az), (bx, by, bz), (cx, cy, cz), (dx, dy, dz) = v_body
        ux = w0 * ax + w1 * bx + w2 * cx + w3 * dx
        uy = w0 * ay + w1 * by + w2 * cy + w3 * dy
        uz = w0 * az + w1 * bz + w2 * cz + w3 * dz
        innov += (-(r00 * ux + r01 * uy + r02 * uz) - (xs[3] - xs[18]),
                  -(r10 * ux + r11 * uy + r12 * uz) - (xs[4] - xs[19]),
                  -(r20 * ux + r21 * uy + r22 * uz) - (xs[5] - xs[20]))
        ground = self.ground_z_m + a1.FOOT_RADIUS_M   # p_foot_i,z = ground + foot radius
        innov += (ground - xs[8], ground - xs[11], ground - xs[14], ground - xs[17])
        return innov

    def _track_ground(self, xs: list[float], dt: float) -> None:
        """The ground height follows the mean height of the stance feet (first order,
        ``ground_track_gain_1_s``)."""
        key = self._contact_key
        n_stance = sum(key)
        if n_stance:
            stance_z = sum(xs[8 + 3 * i] for i in range(4) if key[i])   # foot z of the stance feet
            target = stance_z / n_stance - a1.FOOT_RADIUS_M
            alpha = min(1.0, self.params.ground_track_gain_1_s * dt)
            self.ground_z_m += alpha * (target - self.ground_z_m)

    def _legs_update(self, P: np.ndarray, xs: list[float], innov: list[float],
                     r_var: np.ndarray) -> list[float]:
        """The KF update of :meth:`update_low_state` (H = ``self.H``, the fused model): with
        S = H P H^T + R = L L^T (Cholesky) and [W | w] = L^-1 [H P | innov],
            x+ = x + W^T w,   P+ = P - W^T W   (= P - K S K^T, K = P H^T S^-1).
        Sets ``self.x``, ``self.P``; returns x+ as floats. A non-positive-definite S falls back
        to the LU-based :meth:`_kf_update` (which leaves the estimate as it is if S is singular);
        a non-finite result leaves it as it is."""
        b = self._work
        pht = b[:self.N_X]
        np.matmul(P, self.HT, out=pht)              # (P H^T), rows: its transpose is H P
        b[self.N_X] = innov
        s = self.H @ pht
        s.reshape(-1)[::N_Z + 1] += r_var
        # LAPACK on the Fortran-ordered transposes: no copies (S is symmetric)
        chol, info = _dpotrf(s.T, lower=1, clean=0, overwrite_a=1)
        if info != 0:
            self.x = np.array(xs)
            z = np.array(innov) + self.H @ self.x
            self._kf_update(self.H, self.HT, z, r_var)
            return self.x.tolist()
        ww = _dtrsm(1.0, chol, b.T, lower=1, overwrite_b=1)   # [W | w], (19, N_X + 1) F-ordered
        g = ww.T[:self.N_X] @ ww                               # [W^T W | W^T w], (N_X, N_X + 1)
        p_new = P - g[:, :self.N_X]
        p_new = 0.5 * (p_new + p_new.T)
        x_arr = g[:, self.N_X] + xs
        x_new = x_arr.tolist()
        if math.isfinite(float(_ONES_X2.dot(p_new.reshape(-1))) + sum(x_new)):
            self.x, self.P = x_arr, p_new
            return x_new
        self.x = np.array(xs)
        return xs

    def update_odometry(self, t: float, p_world: np.ndarray,
                        quat_wxyz: np.ndarray | None = None) -> bool:
        """Fuse a lidar-odometry base position (world [m]) stamped t [s], on arrival.
        The orientation is not fused (the IMU quaternion is used). Returns True if applied."""
        p = self.params
        pw = np.asarray(p_world, dtype=float).reshape(3)
        if self.t_prev is None or not (math.isfinite(t) and np.all(np.isfinite(pw))):
            return False
        if self.n_odom > 0 and float(np.linalg.norm(pw - self.x[0:3])) > p.odom_gate_m:
            return False
        h = np.zeros((3, self.N_X))
        h[:, 0:3] = np.eye(3)
        self._kf_update(h, h.T, pw, np.full(3, p.odom_pos_std_m**2))
        self.n_odom += 1
        if self._last is not None:
            # (replace, not a new BaseState: every other field, the feet's forces too, stays)
            self._last = dataclasses.replace(self._last, p_world=self.x[0:3].copy(),
                                             v_world=self.x[3:6].copy())
        return True

    @property
    def estimate(self) -> BaseState | None:
        """Latest estimate (None before the first valid sample)."""
        return self._last

    # ------------------------------------------------------------------ internals
    def _kf_update(self, h: np.ndarray, ht: np.ndarray, z: np.ndarray, r_diag: np.ndarray) -> None:
        P = self.P
        pht = P @ ht
        s = h @ pht                       # a new C-contiguous array: its flat view strides the diagonal
        n = len(z)
        s.reshape(-1)[::n + 1] += r_diag
        innov = z - h @ self.x
        # K = P H^T S^-1: LU with partial pivoting (LAPACK dgesv, as np.linalg.solve, without
        # its per-call overhead; results may differ from it in the last bit); a singular S
        # leaves the estimate as it is
        _, _, kt, info = _dgesv(s, pht.T, overwrite_a=1, overwrite_b=0)
        if info != 0:
            return
        k = kt.T
        x_new = self.x + k @ innov
        p_new = P - k @ pht.T
        p_new = 0.5 * (p_new + p_new.T)
        if math.isfinite(float(x_new.sum() + p_new.sum())):
            self.x, self.P = x_new, p_new

    def _reject(self) -> BaseState:
        self.n_rejected += 1
        self.last_ok = False
        if self._last is None:
            return BaseState(t=0.0, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.zeros(3),
                             v_world=np.zeros(3), omega_body=np.zeros(3),
                             q=a1.STAND_JOINT_POSITIONS_RAD.copy(), dq=np.zeros(12),
                             contact=np.zeros(4, dtype=bool))
        return self._last


def bench_estimator(n: int = 2000) -> dict:
    """Timing of :meth:`QuadrupedEstimator.update_low_state` (standing robot, noisy data)."""
    import time

    dut = QuadrupedEstimator()
    rng = np.random.default_rng(0)
    times = []
    for k in range(n):
        ls = LowState(t=k * 0.002, imu_accel=np.array([0, 0, GRAVITY_M_S2]) + rng.normal(0, 0.1, 3),
                      imu_gyro=rng.normal(0, 0.01, 3),
                      q=a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.002, 12),
                      dq=rng.normal(0, 0.01, 12), foot_force=np.full(4, 35.0))
        t0 = time.perf_counter()
        dut.update_low_state(ls)
        times.append(time.perf_counter() - t0)
    return {"estimator.step": summarise(times, warmup=100, states=QuadrupedEstimator.N_X, measurements=28,
                                        rate_hz=500)}
