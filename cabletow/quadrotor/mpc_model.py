"""The quadrotor MPC's prediction model: the error-state model (3), (4) discretised, and the
collision constraints (10c), (10d) linearised, as the numbers of one instance of problem (10).

State x = col{p^q, delta v^q (3a), delta R^q (3d)} in R^9, input delta u = col{delta a,
delta omega} in R^4 ((3b), (3c)); world ENU, body FLU, R body->world. The paper's (4b) reads
dv/dt = g - a R e3 (NED-like); here dv/dt = -g e3 + a R e3 + tau_2, so the thrust terms change
sign, and with R^q = R^qd Exp(delta R) the first-order expansions mean the same:

    (4a) p_{k+1}       = p_k + (delta v_k + v^qd_k + tau_1)dt
    (4b) delta v_{k+1} = delta v_k + (-a^qd_k R^qd_k [e3]x delta R_k + delta a_k R^qd_k e3
                                      + (tau_2 - tau_2^d)) dt
    (4c) delta R_{k+1} = Exp(-omega^qd_k dt) delta R_k + delta omega_k dt

Order 1 of :func:`discretise` is exactly this Euler form; higher orders integrate the same
continuous linearisation with a series of exp(A dt), which couples delta R -> delta v -> p within
the step (order 3 is exact for a constant thrust direction and 20x more accurate at dt = 0.05 s);
the delta R block is Exp(-omega dt) at every order. tau_1 = tau_1^q hat (6a) and tau_2 - tau_2^d
(tau_2^d: the disturbance the desired trajectory already compensates) are held constant over the
horizon, as the paper does for the quadruped's tau.

(10c), (10d) become half-spaces n . (p^q_k - p_other) >= r - s (k = 1..N), n the unit direction
from the other body to the linearisation point; obstacles are vertical cylinders (horizontal n).

The per-solve code runs between other processes that evict the caches, where each numpy call on
a small array costs microseconds: hence the ufunc reductions (``_SUM``...) and float arithmetic
(:func:`attitude_error`) where plain numpy would read shorter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from cabletow.math.so3 import NEAR_PI_RAD, SMALL_ANGLE_RAD, Log
from cabletow.quadrotor.reference import DesiredTrajectory, sample_positions
from cabletow.types import Obstacle, PredictedTrajectory, QuadrotorState

NX = 9
NU = 4
BIG = 1e20
"""Stands for an infinite bound (OSQP clips at OSQP_INFTY = 1e30): the right-hand side of an
inactive (10c), (10d) row is -BIG."""
_E3 = np.array([0.0, 0.0, 1.0])
_E1 = np.array([1.0, 0.0, 0.0])
# the ufunc reductions themselves: ndarray.sum/min/max, np.einsum, np.clip go through Python
# wrappers first, which on arrays of a few dozen entries cost more than the arithmetic
_SUM, _MIN, _MAX = np.add.reduce, np.minimum.reduce, np.maximum.reduce


@dataclass(frozen=True)
class LinearisedProblem:
    """Numbers of one instance of (10) after linearisation (for the CasADi reference/tests)."""

    Ad: np.ndarray          # (N, 9, 9)
    Bd: np.ndarray          # (N, 9, 4)
    cd: np.ndarray          # (N, 9)
    x_init: np.ndarray      # (9,)
    p_ref: np.ndarray       # (N+1, 3)
    form_target: np.ndarray  # (N, 3)
    du_lo: np.ndarray       # (N, 4)
    du_hi: np.ndarray       # (N, 4)
    sep_n: np.ndarray       # (N, 3) for k = 1..N
    sep_rhs: np.ndarray     # (N,) -inf when inactive
    obs_n: np.ndarray       # (N, M, 3)
    obs_rhs: np.ndarray     # (N, M) -inf in empty slots
    separation: bool = True  # (10c) applies (the quadruped's trajectory is known)
    n_obstacles: int = 0     # occupied obstacle slots, the first of the M


# ------------------------------------------------------------------ (4): discretisation
def _block_pattern(nonzero: dict[tuple[int, int], str], ncols: int) -> np.ndarray:
    """Boolean (9, ncols) pattern from {(block row, block col): kind}. Block rows/cols of Ad
    (ncols = 9) are p, dv, dR; for Bd (ncols = 4) block col 0 means the thrust column and block
    col 1 the body-rate columns 1:4."""
    pat = np.zeros((NX, ncols), dtype=bool)
    for (i, j), kind in nonzero.items():
        rr, cc = slice(3 * i, 3 * i + 3), (slice(3 * j, 3 * j + 3) if ncols == NX else slice(1, 4))
        if kind == "diag":
            pat[rr, cc] = np.eye(3, dtype=bool)
        elif kind == "full":
            pat[rr, cc] = True
        else:  # "col0": the thrust column of Bd
            pat[rr, 0] = True
    return pat


AD_PATTERN = _block_pattern({(0, 0): "diag", (0, 1): "diag", (0, 2): "full", (1, 1): "diag", (1, 2): "full",
                             (2, 2): "full"}, NX)
"""Entries of Ad that :func:`discretise` can make nonzero, for any order and reference (blocks
p, dv, dR: I, dt I (p <- dv), full p <- dR, dv <- dR, dR <- dR); the rest is structurally zero and
left out of the QP's sparsity pattern."""
BD_PATTERN = _block_pattern({(0, 0): "col0", (1, 0): "col0", (0, 1): "full", (1, 1): "full", (2, 1): "full"}, NU)
"""Entries of Bd that can be nonzero: the thrust column in the p and dv rows, the body-rate
columns in every row (dR <- da is structurally zero)."""
_SIGN_M = np.array([-1.0, 1.0])                  # M[:, :, 0:2] = [-a R e2, a R e1]
_W_IDX = np.array([1, 2, 5, 3, 6, 7])            # -[w]x: (0,1)=w2 (0,2)=-w1 (1,2)=w0 (1,0)=-w2 (2,0)=w1 (2,1)=-w0
_W_SRC = np.array([2, 1, 0, 2, 1, 0])
_W_SIGN = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])

_DISC_CACHE: dict[tuple[int, float, int], tuple[np.ndarray, ...]] = {}


def disc_constants(N: int, dt: float, order: int) -> tuple[np.ndarray, ...]:
    """Per (N, dt, order): the constant parts of Ad, Bd and of the matrices stacked by
    :func:`discretise`, and the series coefficients that map that stack to the blocks."""
    key = (N, dt, order)
    hit = _DISC_CACHE.get(key)
    if hit is not None:
        return hit
    c = [dt**i / float(np.prod(np.arange(1.0, i + 1.0))) for i in range(order + 2)]  # dt^i / i!
    d3 = np.arange(3)
    Ad0 = np.zeros((N, NX, NX))
    Ad0[:, np.arange(6), np.arange(6)] = 1.0
    Ad0[:, d3, d3 + 3] = dt                                        # (4a) p <- dv
    # the stack, 9 entries each: pairs [M W^j, W^(j+1)] for j = 0..np_-1 (W^2 always, for the
    # exact (4c)), then I
    np_ = max(order, 2)
    ns = 2 * np_ + 1
    T0 = np.zeros((N, ns, 3, 3))
    T0[:, ns - 1] = np.eye(3)
    # rows: Ad_pR, Ad_vR, Ad_RR (per knot, set in discretise), Gamma_pR, Gamma_vR, Gamma_RR
    K = np.zeros((N, 6, ns))
    for i in range(2, order + 1):
        K[:, 0, 2 * (i - 2)] = c[i]                                # M W^(i-2) dt^i / i!
    for i in range(1, order + 1):
        K[:, 1, 2 * (i - 1)] = c[i]                                # M W^(i-1) dt^i / i!
    K[:, 2, ns - 1] = 1.0                                          # I + alpha W + beta W^2
    for i in range(2, order):
        K[:, 3, 2 * (i - 2)] = c[i + 1]                            # M W^(i-2) dt^(i+1) / (i+1)!
    for i in range(1, order):
        K[:, 4, 2 * (i - 1)] = c[i + 1]                            # M W^(i-1) dt^(i+1) / (i+1)!
        K[:, 5, 2 * (i - 1) + 1] = c[i + 1]                        # W^i dt^(i+1) / (i+1)!
    K[:, 5, ns - 1] = dt                                           # dt I
    g = np.array([[c[2] if order >= 2 else 0.0], [dt]])            # Gamma_pv = dt^2/2 I, Gamma_vv = dt I
    out = (Ad0, T0, K, g, ns, np_)
    if len(_DISC_CACHE) < 16:
        _DISC_CACHE[key] = out
    return out


def _exp_coefficients(w: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Per knot sin(th)/th and (1 - cos th)/th^2, th = |omega| dt (series below
    ``SMALL_ANGLE_RAD``): Exp(W dt) = I + dt sa W + dt^2 sb W^2."""
    th2 = _SUM(w * w, axis=1) * (dt * dt)
    th = np.sqrt(th2)
    if _MIN(th) >= SMALL_ANGLE_RAD:
        sa = np.sin(th) / th
        sb = (1.0 - np.cos(th)) / th2
    elif _MAX(th) < SMALL_ANGLE_RAD:
        sa = 1.0 - th2 / 6.0
        sb = 0.5 - th2 / 24.0
    else:
        small = th < SMALL_ANGLE_RAD
        ths = np.where(small, 1.0, th)
        sa = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
        sb = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / (ths * ths))
    return sa, sb


def discretise(ref: DesiredTrajectory, tau_1: np.ndarray, tau_2_term: np.ndarray,
               order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(4a)-(4c) for every knot: Ad (N,9,9), Bd (N,9,4), cd (N,9) of x_{k+1} = Ad x + Bd du + cd.

    ``tau_1`` (3,) [m/s] enters (4a); ``tau_2_term`` (3,) [m/s^2] = tau_2 - tau_2^d enters (4b).

    The continuous linearisation is Ac = [[0, I, 0], [0, 0, M], [0, 0, W]] (3x3 blocks) with
    M = -a^qd R^qd [e3]x and W = -[omega^qd]x, Bc = [[0, 0], [R^qd e3, 0], [0, I]], cc = col{v^qd +
    tau_1, tau_2 - tau_2^d, 0}. Its powers stay block upper triangular,
    Ac^i = [[0, [i=1] I, M W^(i-2)], [0, 0, M W^(i-1)], [0, 0, W^i]], so the series
    Ad = sum_{i<=order} (Ac dt)^i / i! and Gamma = sum_{i<order} Ac^i dt^(i+1) / (i+1)!
    (Bd = Gamma Bc, cd = Gamma cc) are the same sums as the dense 9x9 series; the dR <- dR
    block is exact, Exp(-omega dt) = I + alpha W + beta W^2 (Rodrigues, as
    :func:`cabletow.math.so3.Exp`). All knots at once: the products M W^j, W^j are stacked and
    one batched matmul with the coefficients gives every block.
    """
    N, dt = ref.horizon, ref.dt
    Ad0, T0, K, g, ns, np_ = disc_constants(N, dt, order)
    R = ref.R[:N]
    w = ref.omega[:N]
    T = T0.copy()
    # M = -a R [e3]x = [-a R e2, a R e1, 0] (columns); W = -[w^qd]x
    T[:, 0, :, 0:2] = R[:, :, 1::-1] * (ref.thrust_accel[:N, None, None] * _SIGN_M)
    Tf = T.reshape(N, ns, 9)
    Tf[:, 1, _W_IDX] = w[:, _W_SRC] * _W_SIGN
    W = T[:, 1:2]
    for j in range(1, np_):
        T[:, 2 * j:2 * j + 2] = np.matmul(T[:, 2 * j - 2:2 * j], W)   # [M W^j, W^(j+1)]
    # Exp(W dt): alpha = dt sin(th)/th, beta = dt^2 (1 - cos th)/th^2, th = |omega| dt
    sa, sb = _exp_coefficients(w, dt)
    Kk = K.copy()
    Kk[:, 2, 1] = dt * sa
    Kk[:, 2, 3] = (dt * dt) * sb
    blocks = np.matmul(Kk, Tf)                                      # (N, 6, 9)
    Ad = Ad0.copy()
    Ad[:, :, 6:9] = blocks[:, 0:3].reshape(N, 9, 3)                 # p, dv, dR <- dR
    Bd = np.zeros((N, NX, NU))
    Bd[:, 0:6, 0] = (g * R[:, None, :, 2]).reshape(N, 6)            # Gamma_pv R e3, Gamma_vv R e3
    Bd[:, :, 1:4] = blocks[:, 3:6].reshape(N, 9, 3)                 # Gamma_pR, Gamma_vR, Gamma_RR
    t2 = np.asarray(tau_2_term, dtype=float)
    cd = np.zeros((N, NX))
    cp = ref.v[:N] + tau_1                                          # (4a) v^qd + tau_1
    cp *= dt
    cp += g[0, 0] * t2
    if order >= 2:
        cp += (0.5 * dt * dt) * ref.a[:N]  # v^qd varies within the step
    cd[:, 0:3] = cp
    cd[:, 3:6] = dt * t2                                            # (4b) tau_2 - tau_2^d
    return Ad, Bd, cd


# ------------------------------------------------------------------ (3): error state
def error_state(state: QuadrotorState, ref: DesiredTrajectory, k: int = 0) -> np.ndarray:
    """x = col{p^q, delta v^q (3a), delta R^q (3d)} relative to knot k of ``ref``."""
    x = np.empty(NX)
    x[0:3] = state.p_world
    np.subtract(state.v_world, ref.v[k], out=x[3:6])
    x[6:9] = attitude_error(np.asarray(state.quat_wxyz, dtype=float).tolist(), ref.R[k].tolist())
    return x


def attitude_error(q_wxyz: Sequence[float], R_ref: Sequence[Sequence[float]]) -> tuple[float, float, float]:
    """delta R = Log(R_ref^T R(q)) [rad] of (3d), ``q_wxyz`` not necessarily unit, ``R_ref``
    body->world. The formulas of :func:`cabletow.math.so3.quat_to_rot` and
    :func:`~cabletow.math.so3.Log` (which it calls within 1e-3 rad of pi), in float arithmetic:
    on 3x3 arrays each of their dozen numpy calls costs more than the arithmetic, every solve."""
    w, x, y, z = q_wxyz
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w * n, x * n, y * n, z * n
    R = ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
         (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
         (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)))
    E = [[R_ref[0][i] * R[0][j] + R_ref[1][i] * R[1][j] + R_ref[2][i] * R[2][j] for j in range(3)]
         for i in range(3)]                                         # R_ref^T R
    vx, vy, vz = 0.5 * (E[2][1] - E[1][2]), 0.5 * (E[0][2] - E[2][0]), 0.5 * (E[1][0] - E[0][1])
    c = min(1.0, max(-1.0, 0.5 * (E[0][0] + E[1][1] + E[2][2] - 1.0)))
    th = math.atan2(math.sqrt(vx * vx + vy * vy + vz * vz), c)
    if math.pi - th < NEAR_PI_RAD:
        wx, wy, wz = Log(np.array(E))
        return float(wx), float(wy), float(wz)
    f = 1.0 + th * th / 6.0 if th < SMALL_ANGLE_RAD else th / math.sin(th)
    return vx * f, vy * f, vz * f


# ------------------------------------------------------------------ (10c), (10d): half-spaces
def sample_knots(traj: PredictedTrajectory, t0: float, dt: float, n: int) -> np.ndarray:
    """:func:`sample_positions` at the knot times t0 + dt * arange(n) [s]; when ``traj`` has
    the same step and starts no later than t0 the fractional position is the same at every
    knot, so the interpolation is two slices (no fancy indexing), the knots past its end
    extrapolated with its last velocity as there."""
    P = traj.p_world
    s0 = (t0 - traj.t0) / traj.dt
    if not (isinstance(P, np.ndarray) and P.ndim == 2 and P.shape[0] >= 2 and abs(traj.dt - dt) <= 1e-12 * dt
            and s0 >= 0.0):
        return sample_positions(traj, t0 + dt * np.arange(n))
    nP = P.shape[0]
    i0 = int(s0)
    a = s0 - i0
    out = np.empty((n, 3))
    m_in = max(0, min(n, nP - 1 - i0))                 # knots k with i0 + k + 1 <= nP - 1
    if m_in:
        out[:m_in] = (1.0 - a) * P[i0:i0 + m_in] + a * P[i0 + 1:i0 + m_in + 1]
    if m_in < n:
        extra = (s0 + np.arange(m_in, n) - (nP - 1)) * traj.dt
        out[m_in:] = P[nP - 1] + extra[:, None] * np.asarray(traj.v_world, dtype=float)[-1]
    return out


def separation_half_spaces(lin_p: np.ndarray, pq: np.ndarray, r_1: float) -> tuple[np.ndarray, np.ndarray]:
    """(10c) at knots 1..N: normals n (N, 3) and right-hand sides r_1 + n . p_k (N,) of
    n . p^q_k >= ..., from the linearisation points ``lin_p`` and the quadruped's CoM ``pq``
    (both (N+1, 3) [m]); n = e3 where the two coincide."""
    d = lin_p[1:] - pq[1:]
    nd = np.sqrt(_SUM(d * d, axis=1))[:, None]
    sep_n = np.where(nd > 1e-6, d / np.maximum(nd, 1e-6), _E3)
    return sep_n, r_1 + _SUM(sep_n * pq[1:], axis=1)


def obstacle_half_spaces(lin_p: np.ndarray, p_now: np.ndarray, obstacles: Sequence[Obstacle], M: int,
                         margin_m: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(10d) at knots 1..N for the ``M`` obstacles whose surface is nearest ``p_now`` (x-y),
    as vertical cylinders: normals (N, M, 3), right-hand sides radius + ``margin_m`` + n . c
    (N, M; -BIG in empty slots), and the number of occupied slots. Non-finite obstacles are
    left out."""
    N = lin_p.shape[0] - 1
    obs_n = np.zeros((N, M, 3))
    obs_rhs = np.full((N, M), -BIG)
    px, py = float(p_now[0]), float(p_now[1])
    good = [(math.hypot(float(o.center_world[0]) - px, float(o.center_world[1]) - py) - float(o.radius_m),
             i, o) for i, o in enumerate(obstacles) if all_finite(o.center_world, o.radius_m)]
    good.sort(key=lambda g: g[:2])                                      # nearest surface first
    if M and good:
        sel = [g[2] for g in good[:M]]
        m = len(sel)
        c = np.array([o.center_world for o in sel], dtype=float)        # (m, 3)
        d = lin_p[1:, None, :] - c                                      # (N, m, 3)
        d[:, :, 2] = 0.0
        nd = np.sqrt(_SUM(d * d, axis=2))[:, :, None]
        n = np.where(nd > 1e-6, d / np.maximum(nd, 1e-6), _E1)
        obs_n[:, :m] = n
        r = np.array([o.radius_m for o in sel], dtype=float) + margin_m
        obs_rhs[:, :m] = r + _SUM(n * c, axis=2)
    return obs_n, obs_rhs, min(len(good), M)


def all_finite(*xs: object) -> bool:
    """All entries finite: a nan or inf anywhere makes the sum nan or inf (finite entries here
    are far from overflowing it), and one reduction is cheaper than isfinite + all."""
    for x in xs:
        if not math.isfinite(_SUM(np.asarray(x, dtype=float), axis=None)):
            return False
    return True
