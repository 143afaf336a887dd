"""The emulated PX4's state estimate: what EKF2 would report instead of the plant's truth.

:class:`TelemetryErrors` turns the true state the sim plant hands the emulator (1 kHz) into the
estimate the telemetry streams carry (ATTITUDE_QUATERNION, ATTITUDE, LOCAL_POSITION_NED): the
truth of ``latency_s`` ago, plus a coloured noise, plus a slowly drifting bias, per
:class:`EstimatorErrorParams`. Every draw comes from the generator it is built with (the
scenario's seed), one draw per :meth:`TelemetryErrors.observe`, so the same run gives the same
telemetry sample for sample.

Error model, per axis and channel (position world ENU, velocity world ENU, attitude a small
rotation in body FLU applied to the true attitude): the reported error is e = S(n + b), S a
first-order smoothing filter of time constant tau = ``noise_time_constant_s``, of

* noise n: first-order Gauss-Markov of correlation time tau, n_k+1 = a n_k + sqrt(1 - a^2)
  sqrt(2) sigma w, a = exp(-dt / tau) (exact discretisation); through S its std is sigma =
  ``*_noise`` and its autocorrelation (1 + s / tau) exp(-s / tau);
* bias b: a random walk, b_k+1 = b_k + ``*_drift`` sqrt(dt) w (units per sqrt(s)): GPS
  multipath/atmospheric wander, vision odometry drift, heading drift (over T >> tau, e
  wanders by ``*_drift`` sqrt(T)).

Why smoothed: EKF2's output is its fusion-horizon states brought to the present by a
complementary filter whose time constants EKF2_TAU_POS / EKF2_TAU_VEL default to 0.25 s, so
its error is smooth on that scale; a raw Gauss-Markov or random walk would put a jitter of
centimetres per sample on the position, a velocity the estimate never has;
* latency: the reported sample is the truth ``latency_s`` (position, velocity) or
  ``attitude_latency_s`` (attitude) ago. EKF2 compensates each sensor's own delay
  (EKF2_GPS_DELAY, default 110 ms; EKF2_EV_DELAY, 175 ms in ekf2_params.c) by fusing it at the
  delayed time horizon and predicting to now with the IMU; what is left is the output
  predictor's lag plus the MAVLink hop, the default here. Raise it to study an uncompensated
  delay.

Body rates are the gyro's and are reported as they are (PX4's filtered gyro is what the rate
controller and MAVLink both use).

Sources of the defaults (:data:`VISION`, :data:`GPS`): PX4 ekf2_params.c (EKF2_GPS_P_NOISE
0.5 m and EKF2_GPS_V_NOISE 0.5 m/s, the GPS *measurement* noise floors EKF2 assumes; the fused
estimate is better than one fix), the PX4 user guide's EKF page (delay compensation through
EKF2_*_DELAY; output-predictor time constants EKF2_TAU_VEL / EKF2_TAU_POS), and typical EKF2
performance: outdoors with a consumer GNSS receiver horizontal position ~0.3-1 m (mostly a slow
wander), velocity 0.05-0.1 m/s, attitude 0.5-1 deg; indoors with motion capture or VIO
(EKF2_EV_*) position ~1-2 cm, velocity 0.01-0.02 m/s, attitude ~0.2-0.5 deg.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from cabletow.math import so3
from cabletow.params import param, parameters
from cabletow.types import QuadrotorState

ESTIMATORS = ("vision", "gps", "ideal")
"""``px4.estimator`` choices: EKF2 fusing external odometry (motion capture, VIO or lidar odometry:
the default), fusing GNSS, or the plant's truth (no estimator error)."""


@parameters
class EstimatorErrorParams:
    """Errors of the emulated EKF2 output (see the module doc for the model and sources)."""

    position_noise_m: tuple[float, float, float] = param((0.01, 0.01, 0.01), "m", (0.0, 10.0))
    """Std of the position noise, world ENU x, y, z."""
    velocity_noise_m_s: tuple[float, float, float] = param((0.015, 0.015, 0.015), "m/s", (0.0, 5.0))
    """Std of the velocity noise, world ENU x, y, z."""
    attitude_noise_rad: tuple[float, float, float] = param((0.004, 0.004, 0.006), "rad", (0.0, 0.5))
    """Std of the attitude noise, a small rotation about body FLU x, y, z (roll, pitch, yaw)."""
    noise_time_constant_s: float = param(0.25, "s", (1e-3, 600.0))
    """Correlation time of the noise (EKF2_TAU_POS / EKF2_TAU_VEL, 0.25 s)."""
    position_drift_m_sqrt_s: tuple[float, float, float] = param((0.001, 0.001, 0.001), "m/s^0.5",
                                                                (0.0, 10.0))
    """Random-walk intensity of the position bias, world ENU x, y, z (std after T s: drift sqrt(T))."""
    attitude_drift_rad_sqrt_s: tuple[float, float, float] = param((0.0, 0.0, 0.0005), "rad/s^0.5",
                                                                  (0.0, 1.0))
    """Random-walk intensity of the attitude bias, body FLU x, y, z (heading drift on z)."""
    latency_s: float = param(0.01, "s", (0.0, 0.5))
    """Age of the position and velocity reported (the delay EKF2 leaves uncompensated)."""
    attitude_latency_s: float = param(0.005, "s", (0.0, 0.5))
    """Age of the attitude reported."""


VISION = EstimatorErrorParams()
"""EKF2 fusing external odometry (EKF2_EV_CTRL: motion capture, VIO, or lidar odometry such as the
paper's Fast-LIO2): centimetre position, a slow heading drift, a 10 ms residual lag."""
GPS = EstimatorErrorParams(
    position_noise_m=(0.03, 0.03, 0.05), velocity_noise_m_s=(0.05, 0.05, 0.05),
    attitude_noise_rad=(0.005, 0.005, 0.01), noise_time_constant_s=0.5,
    position_drift_m_sqrt_s=(0.05, 0.05, 0.03), attitude_drift_rad_sqrt_s=(0.001, 0.001, 0.003),
    latency_s=0.03, attitude_latency_s=0.005)
"""EKF2 fusing a consumer GNSS receiver and the barometer outdoors: the position error is mostly
a slow wander (0.05 m/sqrt(s): ~0.3 m after 40 s, on its way to the 0.3-1 m of a GNSS fix) over
3-5 cm of smooth noise, velocity 0.05 m/s, attitude ~0.3-0.6 deg with a heading drift, a 30 ms
residual lag of the 110 ms EKF2_GPS_DELAY it compensates."""


def estimator_errors(name: str) -> EstimatorErrorParams | None:
    """The default errors of ``px4.estimator`` ``name`` (None for "ideal")."""
    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator {name!r}; expected one of {ESTIMATORS}")
    return {"vision": VISION, "gps": GPS, "ideal": None}[name]


class TelemetryErrors:
    """The estimate the telemetry reports, from the truth observed at every physics step.

    ``observe(t, state)`` [s, true state] records the truth and advances the noise and bias
    processes by the time since the previous call (one draw of 15 normals); ``estimate(t)``
    returns the :class:`QuadrotorState` to report at ``t``. ``params`` None: the truth itself.
    """

    HISTORY_S = 0.6
    """Truth kept for the latency [s] (above the largest ``latency_s``)."""

    def __init__(self, params: EstimatorErrorParams | None, rng: np.random.Generator) -> None:
        self.params = params
        self._rng = rng
        self._history: deque[tuple[float, QuadrotorState]] = deque()
        self._t_prev: float | None = None
        self.noise = np.zeros(9)
        """Current noise n (before smoothing): position (3) [m], velocity (3) [m/s], attitude (3) [rad]."""
        self.bias = np.zeros(9)
        """Current bias b (before smoothing), same layout (velocity: 0, it does not drift)."""
        self.error = np.zeros(9)
        """The reported error e = S(n + b), same layout."""
        if params is not None:
            self._sigma = np.array([*params.position_noise_m, *params.velocity_noise_m_s,
                                    *params.attitude_noise_rad], dtype=float)
            self._drift = np.array([*params.position_drift_m_sqrt_s, 0.0, 0.0, 0.0,
                                    *params.attitude_drift_rad_sqrt_s], dtype=float)
            # start in the stationary distribution of (n, e): var n = 2 sigma^2, var e = sigma^2,
            # cov(n, e) = sigma^2 (equal time constants)
            z = rng.standard_normal((2, 9))
            self.error = self._sigma * z[0]
            self.noise = self.error + self._sigma * z[1]

    def observe(self, t: float, state: QuadrotorState) -> None:
        """Record the true ``state`` at ``t`` [s] and advance the error processes."""
        p = self.params
        if self._history and t < self._history[-1][0]:
            self._history.clear()  # time went back (a new run on the same emulator)
        if not self._history or t > self._history[-1][0]:
            self._history.append((t, state))
        else:
            self._history[-1] = (t, state)
        while len(self._history) > 2 and self._history[1][0] < t - self.HISTORY_S:
            self._history.popleft()
        if p is None:
            return
        dt = 0.0 if self._t_prev is None else min(max(t - self._t_prev, 0.0), 1.0)
        self._t_prev = t
        if dt <= 0.0:
            return
        w = self._rng.standard_normal(15)
        a = math.exp(-dt / p.noise_time_constant_s)
        self.noise = a * self.noise + math.sqrt(2.0 * (1.0 - a * a)) * self._sigma * w[:9]
        self.bias[[0, 1, 2, 6, 7, 8]] += self._drift[[0, 1, 2, 6, 7, 8]] * math.sqrt(dt) * w[9:]
        self.error = a * self.error + (1.0 - a) * (self.noise + self.bias)

    def _truth_at(self, t: float) -> QuadrotorState | None:
        """The newest recorded truth at or before ``t`` (the oldest kept if none)."""
        if not self._history:
            return None
        chosen = self._history[0][1]
        for ts, s in reversed(self._history):
            if ts <= t + 1e-9:
                chosen = s
                break
        return chosen

    def estimate(self, t: float) -> QuadrotorState | None:
        """The state the autopilot reports at ``t`` [s] (None before any observation)."""
        p = self.params
        now = self._truth_at(t)
        if p is None or now is None:
            return now
        pv = self._truth_at(t - p.latency_s)
        att = self._truth_at(t - p.attitude_latency_s)
        e = self.error
        q = so3.quat_multiply(so3.quat_normalize(att.quat_wxyz), _small_rotation(e[6:9]))
        return QuadrotorState(
            t=now.t, p_world=np.asarray(pv.p_world, dtype=float) + e[0:3],
            v_world=np.asarray(pv.v_world, dtype=float) + e[3:6],
            quat_wxyz=so3.quat_normalize(q), omega_body=np.asarray(now.omega_body, dtype=float).copy(),
            armed=now.armed, offboard=now.offboard, landed=now.landed)


def _small_rotation(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of the rotation vector ``rotvec`` [rad]."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.asarray(rotvec, dtype=float) / angle
    return np.array([math.cos(0.5 * angle), *(math.sin(0.5 * angle) * axis)])
