"""The high-gain disturbance observer of both robots: the common form of the paper's (6)/(7).

Each of the paper's observers pairs an output y (p^q, v^q, omega or v) whose nominal dynamics
are known with an unknown additive term tau:

    d/dt y   = f_nominal(x, u) + tau                            (the plant, e.g. (1c), (1d), (2))
    d/dt tau = phi(x, u)                                        (Assumption 1, (5))

and estimates both, per axis, with

    d/dt y_hat   = (k2/eps) (y - y_hat) + f_nominal + tau_hat    (7a) / (7b) / (7c)
    d/dt tau_hat = (k1/eps^2) (y - y_hat) + phi_hat              (6a) / (6b) / (6c)

i.e. d/dt [y_hat, tau_hat] = [[-k2/eps, 1], [-k1/eps^2, 0]] [y_hat, tau_hat]
                             + [k2/eps, k1/eps^2]^T y + [f_nominal, phi_hat]^T.

(k1, k2) = (alpha_1, alpha_2) for the quadrotor's tau_1^q, (beta_1, beta_2) for the quadruped's
tau_1, (gamma_1, gamma_2) for tau_2 of either robot. phi_hat is Remark 2's "predefined
estimation function" (the paper uses 0).

Discretisation is exact for the sampled inputs: y is taken piecewise linear between samples
(first-order hold); f_nominal and phi_hat either constant over the interval, at the value
given with the sample that ends it (``hold="zoh"``: forces a controller applied during the
interval), or linear between two samples (``hold="foh"``: measured signals such as a velocity).
The transition matrices come from one matrix exponential per distinct dt (cached), so the
observer is stable at any sample rate for any epsilon > 0: the error dynamics' eigenvalues map
to |z| < 1.

Time: ``update(t, ...)`` takes the sample stamp t [s]; dt = t - t_prev is clamped to
[dt_min_s, dt_max_s]. A stamp that does not advance (dt <= 0) or a non-finite input holds the
estimate and returns ok=False; the state is left untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import repeat

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class HighGainParams:
    """Parameters of :class:`HighGainObserver` (one per observer (6x)/(7x)), built from a
    robot's observer parameters (which declare the gains' defaults and bounds)."""

    k1: float
    """Gain on the disturbance channel (alpha_1 / beta_1 / gamma_1) [-], > 0."""
    k2: float
    """Gain on the output channel (alpha_2 / beta_2 / gamma_2) [-], > 0. With k1 = 1, k2 = 2
    the error dynamics have a double pole at s = -1/eps (critically damped)."""
    epsilon: float
    """High-gain time scale eps [s], > 0: error poles at ~ -1/eps; the steady error bound of
    Proposition 1 ((8)) scales with eps."""
    dim: int = 3
    """Number of axes [-], >= 1."""
    enabled: bool = True
    """False: tau_hat is held at zero (the 'observer off' ablation)."""
    dt_min_s: float = 1e-4
    """Lower clamp of the sample interval [s]."""
    dt_max_s: float = 0.05
    """Upper clamp of the sample interval [s] (a longer gap is integrated as this long)."""
    cache_size: int = 256
    """Number of distinct dt whose transition matrices are cached [-]."""
    hold: str = "zoh"
    """How f_nominal and phi_hat vary over a sample interval: "zoh" (constant, the value given
    with the sample ending it) or "foh" (linear from the previous sample's value)."""
    tau_max: float = math.inf
    """Saturation of |tau_hat| per axis [U/s], > 0 (inf: none)."""

    def __post_init__(self) -> None:
        if not (self.k1 > 0 and self.k2 > 0 and self.epsilon > 0):
            raise ValueError("HighGainParams: k1, k2, epsilon must be > 0")
        if self.dim < 1:
            raise ValueError("HighGainParams: dim must be >= 1")
        if not (0 < self.dt_min_s <= self.dt_max_s):
            raise ValueError("HighGainParams: need 0 < dt_min_s <= dt_max_s")
        if self.hold not in ("zoh", "foh"):
            raise ValueError(f"HighGainParams: hold must be 'zoh' or 'foh', got {self.hold!r}")
        if not self.tau_max > 0:
            raise ValueError("HighGainParams: tau_max must be > 0")


def discretise(params: HighGainParams, dt: float) -> np.ndarray:
    """Exact discrete-time coefficients of the per-axis observer over ``dt`` [s].

    Returns a (2, 8) array C = [Phi (2 cols), Gamma_y, Gamma_f, Gamma_phi, Lambda_y, Lambda_f,
    Lambda_phi] with, for the per-axis state z = [y_hat, tau_hat] and inputs linear over the
    interval from (y0, f0, phi0) to (y1, f1, phi1),
        z+ = Phi z + Gamma_y y0 + Gamma_f f0 + Gamma_phi phi0
             + Lambda_y (y1 - y0) + Lambda_f (f1 - f0) + Lambda_phi (phi1 - phi0).
    A held input (zero-order hold) is the case f0 = f1.
    """
    a = params.k2 / params.epsilon
    b = params.k1 / params.epsilon**2
    # Augmented system [z (2); w = (y, f, phi) (3); w' (3)]: w(s) = w0 + s w', w'' = 0.
    m = np.zeros((8, 8))
    m[0:2, 0:2] = [[-a, 1.0], [-b, 0.0]]
    m[0:2, 2:5] = [[a, 1.0, 0.0], [b, 0.0, 1.0]]
    m[2:5, 5:8] = np.eye(3)
    e = expm(m * dt)
    c = np.empty((2, 8))
    c[:, 0:5] = e[0:2, 0:5]
    c[:, 5:8] = e[0:2, 5:8] / dt  # the ramps w' = (w1 - w0)/dt
    return c


class HighGainObserver:
    """High-gain disturbance observer (6)/(7) on ``dim`` axes; see the module docstring.

    Inputs of :meth:`update` (per call): t [s] sample stamp; y (dim,) measured output (its
    unit U: m, rad/s, m/s ...); f_nominal (dim,) the nominal model's d/dt y [U/s];
    phi_hat (dim,) the prior for d/dt tau [U/s^3] (Remark 2; default 0); with ``hold="foh"``,
    f_start (dim,) the nominal rate at the interval's start (default: the previous sample's).
    Outputs: tau_hat (dim,) [U/s] the disturbance estimate, y_hat (dim,) [U], ok (bool).
    :meth:`advance` is the same on float lists, for the 100-500 Hz callers.
    """

    def __init__(self, params: HighGainParams) -> None:
        self.params = params
        self._cache: dict[int, tuple[float, ...]] = {}
        d = params.dim
        # the state as float lists (see the properties y_hat, tau_hat, y_prev); never mutated
        # in place, only rebound, so a list handed out stays valid
        self._yh: list[float] = [0.0] * d
        self._th: list[float] = [0.0] * d
        self._y0: list[float] = [0.0] * d
        self._f0: list[float] = [0.0] * d
        self._phi0: list[float] = [0.0] * d
        self.t_prev: float | None = None
        self._u = np.zeros((3, d))
        self.n_rejected = 0
        """Count of updates rejected (non-finite input, non-advancing stamp)."""

    def _as_state(self, v: np.ndarray) -> list[float]:
        return np.array(v, dtype=float).reshape(self.params.dim).tolist()

    @property
    def y_hat(self) -> np.ndarray:
        """Output estimate (dim,) [U] (a copy of the state)."""
        return np.array(self._yh)

    @y_hat.setter
    def y_hat(self, v: np.ndarray) -> None:
        self._yh = self._as_state(v)

    @property
    def tau_hat(self) -> np.ndarray:
        """Disturbance estimate (dim,) [U/s] (a copy of the state)."""
        return np.array(self._th)

    @tau_hat.setter
    def tau_hat(self, v: np.ndarray) -> None:
        self._th = self._as_state(v)

    @property
    def y_prev(self) -> np.ndarray:
        """Output sample of the previous update (dim,) [U] (a copy of the state)."""
        return np.array(self._y0)

    @y_prev.setter
    def y_prev(self, v: np.ndarray) -> None:
        self._y0 = self._as_state(v)

    def reset(self, y0: np.ndarray | None = None, t0: float | None = None,
              tau0: np.ndarray | None = None) -> None:
        """Restart: y_hat = y0 (or: initialised from the first sample), tau_hat = tau0 or 0."""
        d = self.params.dim
        self._th = [0.0] * d if tau0 is None or not self.params.enabled else self._as_state(tau0)
        if y0 is None:
            self.t_prev = None
            self._yh = [0.0] * d
            self._y0 = [0.0] * d
        else:
            self._yh = self._as_state(y0)
            self._y0 = self._yh
            self.t_prev = t0

    def estimate(self) -> tuple[list[float], list[float]]:
        """(tau_hat, y_hat) as :meth:`advance` returns them (the state itself: do not mutate)."""
        return self._th, self._yh

    def _coefficients(self, dt: float) -> tuple[float, ...]:
        """The 16 entries of :func:`discretise` as floats, row-major, for a clamped dt [s]
        (cached, keyed to the nanosecond)."""
        key = int(round(dt * 1e9))
        entry = self._cache.get(key)
        if entry is None:
            if len(self._cache) >= self.params.cache_size:
                self._cache.clear()
            entry = self._cache[key] = tuple(discretise(self.params, key * 1e-9).ravel().tolist())
        return entry

    def coefficients(self, dt: float) -> np.ndarray:
        """Cached :func:`discretise` for a clamped dt [s] (keyed to the nanosecond)."""
        return np.array(self._coefficients(dt)).reshape(2, 8)

    def update(self, t: float, y: np.ndarray, f_nominal: np.ndarray, phi_hat: np.ndarray | None = None,
               f_start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool]:
        """Advance the observer to the sample (t, y); see the class docstring."""
        u = self._u  # rows: f, phi, f_start (each (dim,)); broadcasts and converts like numpy
        u[0] = f_nominal
        u[1] = 0.0 if phi_hat is None else phi_hat
        u[2] = 0.0 if f_start is None else f_start
        f, phi, f0 = u.tolist()
        y1 = np.array(y, dtype=float).reshape(self.params.dim).tolist()
        tau_hat, y_hat, ok = self.advance(t, y1, f, None if phi_hat is None else phi,
                                          None if f_start is None else f0)
        return np.array(tau_hat), np.array(y_hat), ok

    def advance(self, t: float, y1: list[float], f: list[float], phi: list[float] | None = None,
                f_start: list[float] | None = None) -> tuple[list[float], list[float], bool]:
        """:meth:`update` on float lists of length ``dim`` (phi None: 0); returns (tau_hat,
        y_hat, ok) as lists, which the caller must not mutate (they may be the state itself).
        Plain float arithmetic: numpy's per-call overhead on (2, 8) x (8, dim) products
        dominated this update."""
        p = self.params
        inputs = sum(f) + sum(y1) + (0.0 if phi is None else sum(phi)) + (0.0 if f_start is None else sum(f_start))
        if not (math.isfinite(t) and math.isfinite(inputs)):
            self.n_rejected += 1
            return self._th, self._yh, False
        if self.t_prev is None:  # first sample: start at the measurement, tau_hat as it is
            self._commit(t, list(y1), self._th, y1, f, phi)
            return self._th, self._yh, True
        dt_raw = float(t) - self.t_prev
        if dt_raw <= 0.0:
            self.n_rejected += 1
            return self._th, self._yh, False
        c = self._coefficients(min(max(dt_raw, p.dt_min_s), p.dt_max_s))
        if p.hold == "zoh":
            z0, z1 = self._step_held(c, y1, f, phi)
        else:
            z0, z1 = self._step_linear(c, y1, self._f0 if f_start is None else f_start, f,
                                       self._phi0, [0.0] * p.dim if phi is None else phi)
        if not math.isfinite(sum(z0) + sum(z1)):
            self.n_rejected += 1
            return self._th, self._yh, False
        if not p.enabled:  # tau_hat held at zero; y_hat simply follows the measurement
            z0, z1 = list(y1), [0.0] * p.dim
        elif p.tau_max < math.inf:
            m = p.tau_max
            z1 = [m if v > m else (-m if v < -m else v) for v in z1]
        self._commit(t, z0, z1, y1, f, phi)
        return z1, z0, True

    def _commit(self, t: float, y_hat: list[float], tau_hat: list[float], y1: list[float],
                f: list[float], phi: list[float] | None) -> None:
        self._yh, self._th = y_hat, tau_hat
        self.t_prev = float(t)
        self._y0, self._f0 = list(y1), list(f)
        self._phi0 = [0.0] * self.params.dim if phi is None else list(phi)

    def _step_held(self, c: tuple[float, ...], y1: list[float], f: list[float],
                   phi: list[float] | None) -> tuple[list[float], list[float]]:
        """z = Phi z + Gamma_y y0 + Gamma_f f + Gamma_phi phi + Lambda_y (y1 - y0) per axis."""
        c00, c01, c02, c03, c04, c05, _, _, c10, c11, c12, c13, c14, c15, _, _ = c
        if phi is None and self.params.dim == 3:
            # phi = 0 on 3 axes written out (the quadruped's 500 Hz case): its terms are zeros
            (a0, a1, a2), (b0, b1, b2), (e0, e1, e2) = self._yh, self._th, self._y0
            d0, d1, d2 = f
            y0, y1_, y2 = y1
            r0, r1, r2 = y0 - e0, y1_ - e1, y2 - e2
            return ([c00 * a0 + c01 * b0 + c02 * e0 + c03 * d0 + c05 * r0,
                     c00 * a1 + c01 * b1 + c02 * e1 + c03 * d1 + c05 * r1,
                     c00 * a2 + c01 * b2 + c02 * e2 + c03 * d2 + c05 * r2],
                    [c10 * a0 + c11 * b0 + c12 * e0 + c13 * d0 + c15 * r0,
                     c10 * a1 + c11 * b1 + c12 * e1 + c13 * d1 + c15 * r1,
                     c10 * a2 + c11 * b2 + c12 * e2 + c13 * d2 + c15 * r2])
        z0, z1 = [], []
        for a, b, y0, d, y, e in zip(self._yh, self._th, self._y0, f, y1,
                                     repeat(0.0) if phi is None else phi):
            r = y - y0
            z0.append(c00 * a + c01 * b + c02 * y0 + c03 * d + c04 * e + c05 * r)
            z1.append(c10 * a + c11 * b + c12 * y0 + c13 * d + c14 * e + c15 * r)
        return z0, z1

    def _step_linear(self, c: tuple[float, ...], y1: list[float], f0: list[float], f1: list[float],
                     phi0: list[float], phi1: list[float]) -> tuple[list[float], list[float]]:
        """z = Phi z + Gamma (y0, f0, phi0) + Lambda (y1 - y0, f1 - f0, phi1 - phi0) per axis."""
        c00, c01, c02, c03, c04, c05, c06, c07, c10, c11, c12, c13, c14, c15, c16, c17 = c
        z0, z1 = [], []
        for a, b, y0, y, d0, d, e0, e in zip(self._yh, self._th, self._y0, y1, f0, f1, phi0, phi1):
            ry, rf, re = y - y0, d - d0, e - e0
            z0.append(c00 * a + c01 * b + c02 * y0 + c03 * d0 + c04 * e0 + c05 * ry + c06 * rf + c07 * re)
            z1.append(c10 * a + c11 * b + c12 * y0 + c13 * d0 + c14 * e0 + c15 * ry + c16 * rf + c17 * re)
        return z0, z1
