"""Floating-base state estimator of the A1: an MIT-Cheetah-style linear Kalman filter.

Orientation and angular rate come straight from the IMU (quaternion body->world, gyro). The
filter state, all in world axes, is

    x = [p_base (3), v_base (3), p_foot_FR, p_foot_FL, p_foot_RR, p_foot_RL (3 each)]  (18,)

Process model (dt from the LowState stamps, clamped): the accelerometer's specific force,
rotated to world, plus gravity drives v; feet are constant (random walk, small when in
stance, huge in swing so a swinging foot's state simply follows the kinematics).
Measurements every sample:
  * p_foot_i - p_base = R r_i(q)                     leg kinematics, pinocchio (12 rows)
  * v_base = -R (omega x r_i + J_i(q) dq_i)           stance foot at rest (3 rows per leg;
                                                      variance inflated off contact)
  * p_foot_i,z = ground height + foot radius          (1 row per leg; inflated off contact)
and, when it arrives (latency tolerated: applied on arrival), the lidar-odometry position
p_base (3 rows) from :meth:`QuadrupedEstimator.update_odometry`, which bounds the drift.

Contact detection from ``LowState.foot_force`` with hysteresis: a foot touches down only when
its force stays above ``contact_on_force_n`` for ``contact_on_samples`` samples *and* its
kinematic height is within ``contact_height_tol_m`` of the ground estimate (guards against
a false spike of the sensor on a swinging foot); it lifts off after ``contact_off_samples``
samples below ``contact_off_force_n``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

from cabletow.models import a1
from cabletow.quadruped.kinematics import GRAVITY_M_S2, A1Kinematics, quat_to_rot
from cabletow.types import BaseState, LowState


@dataclass(frozen=True)
class EstimatorParams:
    """Noise model and contact logic of :class:`QuadrupedEstimator`."""

    dt_min_s: float = 1e-4
    """Lower clamp of the sample interval [s]."""
    dt_max_s: float = 0.02
    """Upper clamp of the sample interval [s]."""
    pos_process_std_m_sqrt_s: float = 0.02
    """Base position random walk [m/sqrt(s)]."""
    accel_noise_std_m_s2: float = 0.5
    """Accelerometer noise driving v [m/s^2] (per sqrt(Hz)-ish; enters as std^2 * dt)."""
    foot_stance_std_m_sqrt_s: float = 0.01
    """Stance-foot position random walk [m/sqrt(s)] (slip)."""
    foot_swing_std_m_sqrt_s: float = 10.0
    """Swing-foot position random walk [m/sqrt(s)] (effectively free)."""
    kin_pos_std_m: float = 0.005
    """Leg-kinematics foot position measurement noise [m]."""
    kin_vel_std_m_s: float = 0.05
    """Stance-foot-at-rest velocity measurement noise [m/s]."""
    foot_height_std_m: float = 0.02
    """Stance-foot height = ground measurement noise [m]."""
    swing_inflation: float = 1e4
    """Variance multiplier of the velocity/height measurements of a foot off contact [-]."""
    odom_pos_std_m: float = 0.02
    """Lidar-odometry position noise [m]."""
    odom_gate_m: float = 2.0
    """Odometry residuals larger than this are rejected as outliers [m] (after the first)."""
    ground_height_m: float = 0.0
    """Initial ground height, world z [m]."""
    ground_track_rate_hz: float = 2.0
    """Bandwidth of the ground-height estimate from stance feet [1/s]."""
    initial_xy_m: tuple[float, float] = (0.0, 0.0)
    """Base x, y at start-up [m] (odometry corrects it)."""
    initial_xy_std_m: float = 1.0
    """Std of the start-up x, y [m]."""
    contact_on_force_n: float = 20.0
    """Foot force above which a touchdown is considered [N]."""
    contact_off_force_n: float = 10.0
    """Foot force below which a lift-off is considered [N] (< on: hysteresis)."""
    contact_on_samples: int = 2
    """Consecutive samples needed to declare contact [-]."""
    contact_off_samples: int = 2
    """Consecutive samples needed to declare lift-off [-]."""
    contact_height_tol_m: float = 0.08
    """A touching-down foot must be this close to the ground estimate [m]."""


_GRAVITY = np.array([0.0, 0.0, -GRAVITY_M_S2])


class QuadrupedEstimator:
    """Linear KF base estimator; see the module docstring.

    ``update_low_state(ls) -> BaseState`` once per low-level sample; ``update_odometry`` when a
    lidar-odometry pose arrives. A non-finite sample is rejected (counted in ``n_rejected``) and
    the previous estimate is returned (``last_ok`` False).
    """

    N_X = 18

    def __init__(self, params: EstimatorParams = EstimatorParams(),
                 kinematics: A1Kinematics | None = None) -> None:
        self.params = params
        self.kin = A1Kinematics() if kinematics is None else kinematics
        self.x = np.zeros(self.N_X)
        self.P = np.eye(self.N_X)
        self.t_prev: float | None = None
        self.contact = np.zeros(4, dtype=bool)
        self._on_count = np.zeros(4, dtype=int)
        self._off_count = np.zeros(4, dtype=int)
        self.ground_z_m = params.ground_height_m
        self.n_rejected = 0
        self.n_odom = 0
        self.last_ok = True
        self._last: BaseState | None = None
        # Constant measurement matrix: [p_rel (12); v (12); foot z (4)].
        h = np.zeros((28, self.N_X))
        for i in range(4):
            h[3 * i:3 * i + 3, 0:3] = -np.eye(3)
            h[3 * i:3 * i + 3, 6 + 3 * i:9 + 3 * i] = np.eye(3)
            h[12 + 3 * i:15 + 3 * i, 3:6] = np.eye(3)
            h[24 + i, 8 + 3 * i] = 1.0
        self.H = h
        self.HT = h.T.copy()
        self._diag = np.arange(self.N_X)
        # per contact set (4 bools): process-noise rates (18,) [x^2/s] and measurement
        # variances (28,) of the sample (see update_low_state)
        self._noise: dict[tuple[bool, ...], tuple[np.ndarray, np.ndarray]] = {}

    # ------------------------------------------------------------------ helpers
    def _initialise(self, rot: np.ndarray, r_body: np.ndarray) -> None:
        p = self.params
        r_world = r_body @ rot.T
        z = self.ground_z_m + a1.FOOT_RADIUS_M - float(np.mean(r_world[:, 2]))
        base = np.array([p.initial_xy_m[0], p.initial_xy_m[1], z])
        self.x[0:3] = base
        self.x[3:6] = 0.0
        self.x[6:] = (base + r_world).ravel()
        var = np.full(self.N_X, 0.05**2)
        var[0:2] = p.initial_xy_std_m**2
        var[3:6] = 0.1**2
        var[6:] = np.tile([p.initial_xy_std_m**2, p.initial_xy_std_m**2, 0.05**2], 4)
        self.P = np.diag(var)

    def _detect_contact(self, foot_force: list[float], foot_z: list[float]) -> None:
        """Contact hysteresis (module docstring), per foot on plain floats/bools."""
        p = self.params
        ground = self.ground_z_m + a1.FOOT_RADIUS_M
        tol, f_on, f_off = p.contact_height_tol_m, p.contact_on_force_n, p.contact_off_force_n
        n_on, n_off = p.contact_on_samples, p.contact_off_samples
        contact, on, off = self.contact.tolist(), self._on_count.tolist(), self._off_count.tolist()
        for i in range(4):
            c, f = contact[i], foot_force[i]
            near = abs(foot_z[i] - ground) <= tol
            on_i = on[i] + 1 if (f > f_on and near and not c) else 0
            off_i = off[i] + 1 if (f < f_off and c) else 0
            c = (c or on_i >= n_on) and not off_i >= n_off
            contact[i], on[i], off[i] = c, 0 if c else on_i, off_i if c else 0
        self.contact = np.array(contact, dtype=bool)
        self._on_count = np.array(on, dtype=int)
        self._off_count = np.array(off, dtype=int)

    def _noise_of(self, contact: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(process-noise rates q (18,), measurement variances r (28,)) for a contact set:
        Q = q dt; stance feet: slip random walk and the nominal velocity/height variances,
        swing feet: the large random walk and inflated variances."""
        key = tuple(contact.tolist())
        entry = self._noise.get(key)
        if entry is None:
            p = self.params
            q = np.empty(self.N_X)
            q[0:3] = p.pos_process_std_m_sqrt_s**2
            q[3:6] = p.accel_noise_std_m_s2**2
            q[6:] = np.repeat(np.where(contact, p.foot_stance_std_m_sqrt_s**2,
                                       p.foot_swing_std_m_sqrt_s**2), 3)
            infl = np.where(contact, 1.0, p.swing_inflation)
            r = np.empty(28)
            r[0:12] = p.kin_pos_std_m**2
            r[12:24] = np.repeat(infl * p.kin_vel_std_m_s**2, 3)
            r[24:28] = infl * p.foot_height_std_m**2
            entry = self._noise[key] = (q, r)
        return entry

    # ------------------------------------------------------------------ API
    def update_low_state(self, ls: LowState) -> BaseState:
        """Fuse one low-level sample; returns the base estimate at ``ls.t``."""
        p = self.params
        quat = np.asarray(ls.imu_quat_wxyz, dtype=float)
        qn = float(quat @ quat)
        omega = np.asarray(ls.imu_gyro, dtype=float)
        accel = np.asarray(ls.imu_accel, dtype=float)
        q = np.asarray(ls.q, dtype=float)
        dq = np.asarray(ls.dq, dtype=float)
        force = np.asarray(ls.foot_force, dtype=float)
        check = float(np.concatenate((omega, accel, q, dq, force)).sum())
        if not (math.isfinite(ls.t) and math.isfinite(qn) and qn > 1e-12 and math.isfinite(check)):
            return self._reject()
        quat = quat / math.sqrt(qn)
        rot = quat_to_rot(quat)
        r_body, jac = self.kin.feet_in_body(q)
        if self.t_prev is None:
            self._initialise(rot, r_body)
            dt = 0.0
        else:
            dt_raw = ls.t - self.t_prev
            if dt_raw <= 0.0:
                return self._reject()
            dt = min(max(dt_raw, p.dt_min_s), p.dt_max_s)
        x = self.x

        # ---- predict: a_world = R a_imu + g
        if dt > 0.0:
            a0, a1_, a2 = (rot @ accel + _GRAVITY).tolist()
            p0, p1, p2, v0, v1, v2 = x[0:6].tolist()
            # x[0:3] += x[3:6] dt + 0.5 acc dt dt; x[3:6] += acc dt (the same float operations)
            x[0:6] = (p0 + (v0 * dt + 0.5 * a0 * dt * dt), p1 + (v1 * dt + 0.5 * a1_ * dt * dt),
                      p2 + (v2 * dt + 0.5 * a2 * dt * dt), v0 + a0 * dt, v1 + a1_ * dt, v2 + a2 * dt)
            P = self.P
            # F P F^T with F = [[I, dt I, 0], [0, I, 0], [0, 0, I]]
            P[0:3, :] += dt * P[3:6, :]
            P[:, 0:3] += dt * P[:, 3:6]
            qd = self._noise_of(self.contact)[0] * dt
            if P.flags.c_contiguous:
                P.reshape(-1)[::self.N_X + 1] += qd   # the diagonal, as a strided view
            else:
                P[self._diag, self._diag] += qd

        # ---- contacts (kinematic foot height from the predicted base)
        r_world = r_body @ rot.T
        x2 = float(x[2])
        self._detect_contact(force.tolist(), [x2 + rz for rz in r_world[:, 2].tolist()])

        # ---- measurement update
        o0, o1, o2 = omega.tolist()             # omega x r_i (as kinematics.cross) + J_i dq_i
        v_rel_body = np.array([(o1 * rz - o2 * ry, o2 * rx - o0 * rz, o0 * ry - o1 * rx)
                               for rx, ry, rz in r_body.tolist()]) \
            + np.einsum("lij,lj->li", jac, dq.reshape(4, 3))
        z = np.empty(28)
        z[0:12] = r_world.ravel()
        z[12:24] = (-(v_rel_body @ rot.T)).ravel()
        z[24:28] = self.ground_z_m + a1.FOOT_RADIUS_M
        self._kf_update(self.H, self.HT, z, self._noise_of(self.contact)[1])

        # ---- ground height from the stance feet
        contact = self.contact
        n_stance = sum(contact.tolist())
        if dt > 0.0 and n_stance:
            stance_z = self.x[8::3][contact]           # foot z of the stance feet
            target = float(np.add.reduce(stance_z)) / n_stance - a1.FOOT_RADIUS_M  # np.mean
            alpha = min(1.0, p.ground_track_rate_hz * dt)
            self.ground_z_m += alpha * (target - self.ground_z_m)

        self.t_prev = float(ls.t)
        self.last_ok = True
        x = self.x
        self._last = BaseState(t=float(ls.t), quat_wxyz=quat, p_world=x[0:3].copy(),
                               v_world=x[3:6].copy(), omega_body=omega.copy(), q=q.copy(),
                               dq=dq.copy(), contact=contact.copy())
        return self._last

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
            self._last = BaseState(t=self._last.t, quat_wxyz=self._last.quat_wxyz,
                                   p_world=self.x[0:3].copy(), v_world=self.x[3:6].copy(),
                                   omega_body=self._last.omega_body, q=self._last.q,
                                   dq=self._last.dq, contact=self._last.contact)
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
    us = np.array(times[100:]) * 1e6
    return {"estimator.step": {"p50": float(np.percentile(us, 50)),
                               "p99": float(np.percentile(us, 99)), "unit": "us",
                               "samples": len(us), "states": QuadrupedEstimator.N_X,
                               "measurements": 28, "rate_hz": 500}}
