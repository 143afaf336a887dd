"""Error-state MPC of the quadrotor, problem (10) on the linearised model (3), (4), with OSQP.

Decision variables (stacked): x_k = col{p^q_k, delta v^q_k, delta R^q_k} in R^9 (k = 1..N;
x_0 is the measured error state, a constant), delta u_k = col{delta a_k, delta omega_k} in R^4
(k = 0..N-1), and non-negative slacks of the linearised collision constraints. World ENU, body
FLU, R body->world.

Model (ENU form of (4); the paper's (4b) is written for dv/dt = g - a R e3 in a NED-like
reading, here dv/dt = -g e3 + a R e3 + tau_2, so the signs of the thrust terms flip; with
R^q = R^qd Exp(delta R) the first-order expansions are identical in meaning):

    (4a) p_{k+1}       = p_k + (delta v_k + v^qd_k + tau_1)dt
    (4b) delta v_{k+1} = delta v_k + (-a^qd_k R^qd_k [e3]x delta R_k + delta a_k R^qd_k e3
                                      + (tau_2 - tau_2^d)) dt
    (4c) delta R_{k+1} = Exp(-omega^qd_k dt) delta R_k + delta omega_k dt

``discretisation_order = 1`` is exactly this Euler form. The default 3 integrates the same
continuous linearisation with a third-order series of exp(A dt) (delta R -> delta v -> p
coupling within the step, the reference acceleration in (4a)), which is exact for constant
thrust direction and 20x more accurate at dt = 0.05 s; the delta R block is Exp(-omega dt) in
both cases. tau_1 = tau_1^q hat (6a) enters (4a) if ``use_tau_1``; if ``use_tau_2`` the
observer's tau_2^q enters (4b) as (tau_2 - tau_2^d), tau_2^d being the disturbance the desired
trajectory already compensates (``DesiredTrajectory.tau_2``); both are held constant over the
horizon (as the paper does for the quadruped's tau).

Cost (10a), weighted squares: sum_{k<N} |p_k - p^qd_k|^2_Wp + |dv_k|^2_Wv + |dR_k|^2_WR
+ |du_k|^2_Wu + w_f |p(t_k) - p^q_k - p^d|^2 + terminal |x_N - x^qd_N|^2_WN + slack penalty.
The formation target p(t_k) - p^d comes from the quadruped's predicted trajectory; without one
it equals p^qd_k, so the Hessian is the same constant diagonal in every solve.

Constraints: (10b) the model above, (10e)/(10f) u_min - u^qd_k <= du_k <= u_max - u^qd_k
(thrust acceleration and body-rate limits of QuadrotorModel), and for k = 1..N the separation
from the quadruped (10c) and the obstacles (10d), each linearised as a half-space
n . (p^q_k - p_other) >= r - s, n the unit direction from the other body to the linearisation
point (previous solution, else the current position); obstacles use horizontal normals (vertical
cylinders). The slacks s >= 0 are penalised linearly (exact penalty) and quadratically, so the
QP is always feasible; ``MpcResult.max_slack_m`` reports the violation the solver accepted.

The QP leaves out what is fixed or vacuous: x_0 is condensed into the bounds of the first (10b)
row and its stage cost into the constant of (10a); the rows and slacks of (10c) exist only with
a quadruped trajectory, those of (10d) only for the obstacles present (an empty slot would be a
row with l = -inf that OSQP still carries through every iteration). Each such layout
(:class:`_Qp`) has its sparsity pattern (the structurally nonzero entries of Ad, Bd only, see
``AD_PATTERN``/``BD_PATTERN``) and OSQP instance, built the first time it is needed. Every
solve writes q, l, u and the A values into the layout's preallocated arrays through index maps
precomputed at construction (no per-stage Python loops, no sparse matrix construction), checks
them (finite, l <= u), hands them to OSQP in one ``update`` (A only when it changed) and
warm-starts from the previous solution moved along the horizon by the time the reference
advanced (linear interpolation between knots; ~7 % fewer iterations than the unshifted warm
start), through the layout with every row, so that it carries over when obstacles come and go.
OSQP runs 4 Ruiz scaling passes instead of its default 10: it repeats them in every ``update``
of A, and 4 reach the same iteration counts and the same cost against the IPOPT reference
(``mpc_casadi``); it terminates on the primal/dual residuals only (``check_dualgap`` off: no
duality-gap test per check, same cost agreement); its adaptive rho, which it carries from one
solve to the next, is checked every 25 iterations and changed at a factor of 2 (see
``_OSQP_RHO_TOLERANCE``). The MPC runs between other processes, which evict the caches: then
each numpy call on a small array costs microseconds, so the per-solve code uses the ufunc
reductions directly (``_SUM``...) and float arithmetic for the 3-vector attitude error
(:func:`attitude_error`).

Failure: ``MpcResult.ok`` is False (with ``status`` saying why: invalid input, OSQP status,
non-finite solution) and ``u0`` is :meth:`QuadrotorMpc.hover_command`; the shell should then
use :meth:`QuadrotorMpc.shifted_previous` and, if that is None, the hover command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import osqp
import scipy.sparse as sp

from cabletow.math.so3 import NEAR_PI_RAD, SMALL_ANGLE_RAD, Log, quat_to_rot
from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.quadrotor.observer import ObserverEstimate
from cabletow.quadrotor.reference import DesiredTrajectory, input_bounds, sample_positions
from cabletow.types import Obstacle, PredictedTrajectory, QuadrotorCommand, QuadrotorState

NX = 9
NU = 4
_E3 = np.array([0.0, 0.0, 1.0])
_E1 = np.array([1.0, 0.0, 0.0])
_D3 = np.arange(3)
_ZERO3 = np.zeros(3)
# the ufunc reductions themselves: ndarray.sum/min/max, np.einsum, np.clip go through Python
# wrappers first, which on arrays of a few dozen entries cost more than the arithmetic
_SUM, _MIN, _MAX = np.add.reduce, np.minimum.reduce, np.maximum.reduce
_ZERO3.flags.writeable = False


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
_BIG = 1e20  # "infinite" bound handed to OSQP (it clips at OSQP_INFTY = 1e30)
_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_OSQP_SCALING = 4
"""Ruiz equilibration passes. OSQP re-runs them in every ``update`` that changes A (here every
solve, ~13 us each); 4 passes converge as fast as OSQP's default 10 on this problem (same
iteration counts, same cost against IPOPT in ``bench_quadrotor_mpc``)."""
_OSQP_CHECK_EVERY = 10
"""OSQP tests termination every this many iterations [-]."""
_OSQP_RHO_INTERVAL = 25
"""Iterations between OSQP's adaptive-rho checks [-] (default 50). Warm-started solves take
20-40 iterations: with 50 they never adapt rho, so each keeps whatever the last hard solve
left."""
_OSQP_RHO_TOLERANCE = 2.0
"""OSQP changes rho when its estimate differs by more than this factor [-] (default 5; each
change refactorises the KKT matrix, ~50 us). 2 lets a hard solve (a constraint becoming active,
the first warm-started solve) correct rho early instead of finishing on a poor one: on the
bench instances the first warm solve takes 70 instead of 110 iterations, in the obstacle
closed loop the mean iterations drop from 42 to 27 and the slowest solve from 2250 to 550, at
the same cost agreement with IPOPT."""


@dataclass(frozen=True)
class QuadrotorMpcParams:
    horizon: int = 20
    """N^q, number of steps [-] (>= 2)."""
    dt_s: float = 0.05
    """Step Delta t [s] (0.01 .. 0.2)."""
    w_pos: tuple[float, float, float] = (40.0, 40.0, 60.0)
    """Position tracking weight L_x^q (p block) [1/m^2]."""
    w_vel: tuple[float, float, float] = (2.0, 2.0, 2.0)
    """Velocity-error weight [s^2/m^2]."""
    w_att: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Attitude-error weight [1/rad^2]."""
    w_thrust: float = 0.05
    """Input weight on delta a [s^4/m^2]."""
    w_rate: tuple[float, float, float] = (0.2, 0.2, 0.5)
    """Input weight on delta omega [s^2/rad^2]."""
    w_formation: float = 20.0
    """Soft-formation weight L_p^q of (10a) [1/m^2]."""
    terminal_scale: float = 5.0
    """Terminal weight L_N^q = terminal_scale * stage tracking weight [-]."""
    use_tau_1: bool = True
    """Use tau_1^q hat in (4a)."""
    use_tau_2: bool = True
    """Use the velocity-level estimate tau_2^q in (4b)."""
    separation_m: float = 0.8
    """r_1 of (10c): minimum distance to the quadruped's CoM [m]."""
    obstacle_margin_m: float = 0.4
    """r_2 of (10d) beyond the obstacle's radius [m]."""
    max_obstacles: int = 4
    """Obstacle slots in the QP (nearest first) [-]."""
    slack_weight_lin: float = 1e3
    """Linear penalty on constraint slack [1/m]."""
    slack_weight_quad: float = 1e4
    """Quadratic penalty on constraint slack [1/m^2]."""
    discretisation_order: int = 3
    """1 = the paper's Euler form (4); 2..4 = series of exp(A dt) (see module doc)."""
    max_iter: int = 4000
    """OSQP iteration limit [-]."""
    eps_abs: float = 1e-4
    """OSQP absolute tolerance [-] (1e-4: cost within ~0.05 % of IPOPT's optimum)."""
    eps_rel: float = 1e-4
    """OSQP relative tolerance [-]."""
    accept_inaccurate: bool = True
    """Treat OSQP 'solved inaccurate' as success (solution is still checked for finiteness)."""
    max_shift_age_s: float = 0.5
    """shifted_previous() returns None when the last good solution is older than this [s]."""
    hover_level_gain_1_s: float = 2.0
    """Hover fallback: body-rate gain levelling the attitude [1/s]."""
    model: QuadrotorModel = field(default_factory=QuadrotorModel)

    def __post_init__(self) -> None:
        if self.horizon < 2:
            raise ValueError("horizon must be >= 2")
        if not 0.01 <= self.dt_s <= 0.2:
            raise ValueError("dt_s must be in [0.01, 0.2]")
        if not 1 <= self.discretisation_order <= 4:
            raise ValueError("discretisation_order must be in 1..4")
        if self.max_obstacles < 0:
            raise ValueError("max_obstacles must be >= 0")


@dataclass(frozen=True)
class MpcResult:
    ok: bool
    """True if the QP was solved and its solution is finite; otherwise use the fallback."""
    status: str
    """OSQP status text, or 'invalid_input:<what>' / 'nonfinite_solution'."""
    u0: QuadrotorCommand
    """First input a^q = a^qd + delta a, omega^q = omega^qd + delta omega (3), clipped to the
    input bounds; on failure the hover command."""
    predicted: PredictedTrajectory | None
    """Predicted p^q, v^q at the knots (None on failure)."""
    cost: float
    """Value of (10a) at the solution (slacks clipped at 0), constants included [-] (nan on
    failure)."""
    iterations: int
    inputs: np.ndarray | None = None
    """(N, 4) absolute inputs [a, wx, wy, wz] of the QP solution along the horizon (not clipped;
    within the bounds up to the solver tolerance)."""
    states: np.ndarray | None = None
    """(N+1, 9) error-state solution col{p, dv, dR}; knot 0 is the measured one."""
    max_slack_m: float = 0.0
    """Largest collision-constraint slack in the solution [m]."""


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


_DISC_CACHE: dict[tuple[int, float, int], tuple[np.ndarray, ...]] = {}


def _disc_constants(N: int, dt: float, order: int) -> tuple[np.ndarray, ...]:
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
    Ad0, T0, K, g, ns, np_ = _disc_constants(N, dt, order)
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


def _sample_knots(traj: PredictedTrajectory, t0: float, dt: float, n: int) -> np.ndarray:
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


def _finite(*xs: object) -> bool:
    """All entries finite: a nan or inf anywhere makes the sum nan or inf (finite entries here
    are far from overflowing it), and one reduction is cheaper than isfinite + all."""
    for x in xs:
        if not math.isfinite(_SUM(np.asarray(x, dtype=float), axis=None)):
            return False
    return True


class _KnotShift:
    """Resamples a vector of knot blocks (z or y, blocks laid out knot after knot) some knots
    later, for the warm start of a solve whose reference starts later: for every entry its knot
    index k, its block's knot count K and stride, and base (the entry's index at knot 0)."""

    def __init__(self, spec: list[tuple[int, int]]) -> None:
        kk, KK, st = [], [], []
        for K, width in spec:
            kk.append(np.repeat(np.arange(K), width)); KK.append(np.full(K * width, K))
            st.append(np.full(K * width, width))
        self.k, self.K, self.stride = np.concatenate(kk), np.concatenate(KK), np.concatenate(st)
        self.base = np.arange(self.k.size) - self.k * self.stride
        self._idx: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def restricted(self, entries: np.ndarray) -> _KnotShift:
        """The same maps for the sub-vector ``entries`` (indices into this vector)."""
        out = object.__new__(_KnotShift)
        out.k, out.K = self.k[entries], self.K[entries]
        out.stride, out.base = self.stride[entries], self.base[entries]
        out._idx = {}
        return out

    def __call__(self, v: np.ndarray, shift: float) -> np.ndarray:
        """``v`` resampled ``shift`` knots later: linear interpolation between knots, the last
        knot held. The gather indices depend only on the whole part of ``shift`` and are kept
        (the MPC runs at a fixed fraction of dt, so it is the same one every solve)."""
        i = int(shift)
        idx = self._idx.get(i)
        if idx is None:
            k0 = np.minimum(self.k + i, self.K - 1)
            k1 = np.minimum(k0 + 1, self.K - 1)
            idx = self._idx[i] = (self.base + k0 * self.stride, self.base + k1 * self.stride)
        a = shift - i
        out = v[idx[0]]
        out *= 1.0 - a
        out += a * v[idx[1]]
        return out


class _Qp:
    """One layout of the QP of (10), with its OSQP instance and preallocated data.

    x_0 = x_init is fixed, so it is no decision variable: z = col{x_1..x_N, du_0..du_{N-1},
    s_sep, s_obs} and the rows are, in this order,
        (10b)  Ad_k x_k + Bd_k du_k - x_{k+1} = -cd_k   (k = 0: Ad_0 x_init moved to the bound)
        (10e), (10f)  du_min <= du_k <= du_max
        (10c)  n . p_k + s >= r_1 + n . p^quadruped_k,        k = 1..N   (if ``sep``)
        (10d)  n . p_k + s >= r_2 + radius + n . c_obstacle,  k = 1..N   (``n_obs`` slots)
        s >= 0
    ((10b) carries -I on x_{k+1}, so that Ad, Bd enter A as they are). Rows of (10c) without a
    quadruped trajectory and of empty obstacle slots would be vacuous (l = -inf) but still cost
    OSQP work in every iteration, so there is one layout per (``sep``, ``n_obs``). ``z_full``,
    ``y_full`` place this layout's entries in the one with every row and slack (sep, n_obs =
    max_obstacles), through which warm starts pass from one layout to another.
    """

    def __init__(self, mpc: QuadrotorMpc, sep: bool, n_obs: int) -> None:
        N, M = mpc.N, mpc.M
        self.sep, self.n_obs = sep, n_obs
        n_sep = N if sep else 0
        self.nx, self.nu, self.ns = NX * N, NU * N, n_sep + N * n_obs
        self.nz = self.nx + self.nu + self.ns
        iu0, is0 = self.nx, self.nx + self.nu
        # entries of A in the order added; values: constants, or nan where written every solve
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []

        n_entries = [0]

        def add(r: np.ndarray, c: np.ndarray, value: float = np.nan) -> np.ndarray:
            e0 = n_entries[0]
            n_entries[0] += np.size(r)
            rows.append(np.asarray(r)); cols.append(np.asarray(c)); vals.append(np.full(np.size(r), value))
            return np.arange(e0, n_entries[0])

        ai, aj = np.nonzero(AD_PATTERN)
        bi, bj = np.nonzero(BD_PATTERN)
        e_Ad, e_Bd, e_sep, e_obs = [], [], [], []
        for k in range(N):                                          # (10b)
            r0 = NX * k
            add(r0 + np.arange(NX), NX * k + np.arange(NX), -1.0)   # -x_{k+1}
            if k > 0:
                e_Ad.append(add(r0 + ai, NX * (k - 1) + aj))        # Ad_k x_k
            e_Bd.append(add(r0 + bi, iu0 + NU * k + bj))            # Bd_k du_k
        self.inp_row0 = r = NX * N
        add(r + np.arange(NU * N), iu0 + np.arange(NU * N), 1.0)    # (10e), (10f)
        self.sep_row0 = r = r + NU * N
        for k in range(n_sep):                                      # (10c): n . p_{k+1} + s
            e_sep.append(add(np.full(3, r + k), NX * k + np.arange(3)))
            add([r + k], [is0 + k], 1.0)
        self.obs_row0 = r = r + n_sep
        for k in range(N):                                          # (10d), slot j
            for j in range(n_obs):
                e_obs.append(add(np.full(3, r + k * n_obs + j), NX * k + np.arange(3)))
                add([r + k * n_obs + j], [is0 + n_sep + k * n_obs + j], 1.0)
        self.slk_row0 = r = r + N * n_obs
        add(r + np.arange(self.ns), is0 + np.arange(self.ns), 1.0)  # s >= 0
        self.nc = r + self.ns
        rr, cc, vv = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
        marker = sp.csc_matrix((np.arange(1, rr.size + 1, dtype=float), (rr, cc)), shape=(self.nc, self.nz))
        marker.sort_indices()
        if marker.nnz != rr.size:
            raise RuntimeError("duplicate entries in the constraint pattern")
        perm = marker.data.astype(np.int64) - 1          # CSC slot j holds entry perm[j]
        pos = np.empty(rr.size, dtype=np.int64)
        pos[perm] = np.arange(rr.size)                   # entry e sits in CSC slot pos[e]
        self.A_pattern = marker
        self.Ax = np.nan_to_num(vv[perm])                # CSC values; the per-solve ones follow
        none = np.zeros(0, dtype=np.int64)
        cat = lambda xs: np.concatenate(xs) if xs else none  # noqa: E731
        self.ia_Ad, self.ia_Bd = pos[cat(e_Ad)], pos[cat(e_Bd)]
        self.ia_sep, self.ia_obs = pos[cat(e_sep)], pos[cat(e_obs)]
        # ... taken from Ad.ravel(), Bd.ravel() at these indices (knots 1..N-1 of Ad, all of Bd)
        self.src_Ad = (np.arange(1, N)[:, None] * (NX * NX) + ai * NX + aj).ravel()
        self.src_Bd = (np.arange(N)[:, None] * (NX * NU) + bi * NU + bj).ravel()
        # (10a) as weighted squares: P = 2 diag(w) (constant), q = -2 w target, const = w target^2
        self.w_pos = mpc._w_pos[1:]
        self.P_diag = np.r_[mpc._P_state[NX:], mpc._P_input, np.full(self.ns, mpc._P_slack)]
        self.P = sp.diags(self.P_diag, format="csc")
        self.q = np.zeros(self.nz)
        self.q[is0:] = mpc.params.slack_weight_lin                # linear slack penalty
        self.lo = np.zeros(self.nc)
        self.hi = np.zeros(self.nc)
        self.hi[self.sep_row0:] = _BIG                             # (10c), (10d), s >= 0: one-sided
        # views of the parts written every solve
        self.q_p = self.q[:self.nx].reshape(N, NX)[:, 0:3]
        self.dyn_lo, self.dyn_hi = self.lo[:NX * N].reshape(N, NX), self.hi[:NX * N].reshape(N, NX)
        self.inp_lo = self.lo[self.inp_row0:self.sep_row0].reshape(N, NU)
        self.inp_hi = self.hi[self.inp_row0:self.sep_row0].reshape(N, NU)
        self.sep_lo = self.lo[self.sep_row0:self.obs_row0]
        self.obs_lo = self.lo[self.obs_row0:self.slk_row0].reshape(N, n_obs)
        # place in the full layout: slacks / their rows (10c) k then (10d) (k, j), there of N * (1 + M)
        s_obs = N + np.arange(N)[:, None] * M + np.arange(n_obs)
        s_full = np.r_[np.arange(n_sep), s_obs.ravel()].astype(np.int64)
        n_xu = self.nx + self.nu
        self.z_full = np.r_[np.arange(n_xu), n_xu + s_full]
        self.y_full = np.r_[np.arange(n_xu), n_xu + s_full, n_xu + N * (1 + M) + s_full]
        self.shift_z = mpc._shift_z_full.restricted(self.z_full)
        self.shift_y = mpc._shift_y_full.restricted(self.y_full)
        self.solver: osqp.OSQP | None = None
        self.Ax_sent: np.ndarray | None = None  # constraint values OSQP holds

    def fill(self, lin: LinearisedProblem, mpc: QuadrotorMpc) -> float:
        """Write this instance's q, l, u and the A values; returns the constant of (10a)."""
        N = mpc.N
        # (10a), k = 1..N: w |p - target|^2 = w p^2 - 2 w target . p + w target^2 (the
        # formation term for k < N only)
        tgt_w = self.w_pos * lin.p_ref[1:]
        form = lin.form_target[1:]
        form_w = mpc.params.w_formation * form
        const = float(np.vdot(tgt_w, lin.p_ref[1:]) + np.vdot(form_w, form))
        tgt_w[:N - 1] += form_w
        np.multiply(tgt_w, -2.0, out=self.q_p)
        const += mpc._stage0_cost(lin.x_init, lin)                 # x_0 = x_init is fixed
        # (10b): -cd_k, and -(cd_0 + Ad_0 x_init) for k = 0
        np.negative(lin.cd, out=self.dyn_lo)
        self.dyn_lo[0] -= lin.Ad[0] @ lin.x_init
        self.dyn_hi[:] = self.dyn_lo
        self.inp_lo[:] = lin.du_lo
        self.inp_hi[:] = lin.du_hi
        Ax = self.Ax
        Ax[self.ia_Ad] = lin.Ad.reshape(-1)[self.src_Ad]
        Ax[self.ia_Bd] = lin.Bd.reshape(-1)[self.src_Bd]
        if self.sep:
            self.sep_lo[:] = lin.sep_rhs
            Ax[self.ia_sep] = lin.sep_n.reshape(-1)
        if self.n_obs:
            self.obs_lo[:] = lin.obs_rhs[:, :self.n_obs]
            Ax[self.ia_obs] = lin.obs_n[:, :self.n_obs].reshape(-1)
        return const


class QuadrotorMpc:
    """Problem (10) with OSQP. ``solve(t, state, ref, estimate, quadruped_traj, p_d, obstacles)``.

    Inputs: ``t`` [s] solve time (knot 0 = ``ref.t0``); ``state`` measured x^q; ``ref`` the
    desired trajectory (N+1 knots at ``params.dt_s``); ``estimate`` the observer output (None or
    invalid = zero disturbance); ``quadruped_traj`` the quadruped's predicted CoM trajectory
    (None = no formation term and no separation constraint); ``p_d`` (3,) [m] the paper's
    desired relative position (quadruped minus quadrotor); ``obstacles``; ``formation=False``
    keeps (10c) against ``quadruped_traj`` but drops its formation term (take-off, landing).
    """

    def __init__(self, params: QuadrotorMpcParams | None = None) -> None:
        self.params = params or QuadrotorMpcParams()
        prm = self.params
        self.N = prm.horizon
        self.M = prm.max_obstacles
        self.u_min, self.u_max = input_bounds(prm.model)
        N, M = self.N, self.M
        _disc_constants(N, prm.dt_s, prm.discretisation_order)  # built here, not in the first solve
        # (10a) as weighted squares: P = 2 diag(w) (constant), q = -2 w target, const = w target^2
        w_state = np.tile(np.r_[prm.w_pos, prm.w_vel, prm.w_att], (N + 1, 1)).astype(float)
        w_state[N] *= prm.terminal_scale
        self._w_state0 = w_state[0].copy()
        self._w_pos = w_state[:, 0:3].copy()
        w_state[:N, 0:3] += prm.w_formation                 # formation term, k < N
        self._P_state = 2.0 * w_state.ravel()
        self._P_input = 2.0 * np.tile(np.r_[prm.w_thrust, prm.w_rate], N)
        self._P_slack = 2.0 * prm.slack_weight_quad
        # warm-start maps on the layout with every row and slack (see _Qp)
        blocks_z = [(N, NX), (N, NU), (N, 1), (N, M)]
        blocks_y = [(N, NX), (N, NU), (N, 1), (N, M), (N, 1), (N, M)]
        self._shift_z_full = _KnotShift([b for b in blocks_z if b[1] > 0])
        self._shift_y_full = _KnotShift([b for b in blocks_y if b[1] > 0])
        self._qps: dict[tuple[bool, int], _Qp] = {}
        for n_obs in range(M + 1):                          # the layouts in flight, not in a solve
            self._qp_of(True, n_obs)
        self._solver: osqp.OSQP | None = None               # OSQP instance of the last solve's layout
        self._z_prev: np.ndarray | None = None              # last solution, full layout
        self._y_prev: np.ndarray | None = None
        self._z_prev_t0: float = -np.inf
        self._last_good: MpcResult | None = None
        self._last_good_t0: float = -np.inf
        self.last_problem: LinearisedProblem | None = None
        self.last_qp_size: tuple[int, int] = (0, 0)
        """(variables, constraints) of the QP of the last solve."""
        self.fail_count = 0

    def _qp_of(self, sep: bool, n_obs: int) -> _Qp:
        qp = self._qps.get((sep, n_obs))
        if qp is None:
            qp = self._qps[(sep, n_obs)] = _Qp(self, sep, n_obs)
        return qp

    def qp_matrices(self, lin: LinearisedProblem) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        """Constraint matrix A and bounds l, u of the QP of ``lin`` (its layout, see :class:`_Qp`)."""
        qp = self._qp_of(lin.separation, lin.n_obstacles)
        qp.fill(lin, self)
        A = qp.A_pattern.copy()
        A.data = qp.Ax.copy()
        return A, qp.lo.copy(), qp.hi.copy()

    # ------------------------------------------------------------------ per solve
    def linearise(self, state: QuadrotorState, ref: DesiredTrajectory, estimate: ObserverEstimate | None,
                  quadruped_traj: PredictedTrajectory | None, p_d: np.ndarray,
                  obstacles: Sequence[Obstacle], formation: bool = True) -> LinearisedProblem:
        """Build the numbers of (10) for this instance (no solver call). ``formation=False``
        keeps the separation constraint (10c) but makes the formation term of (10a) track the
        reference instead (take-off and landing: keep away from the quadruped, no formation)."""
        prm, N, M, dt = self.params, self.N, self.M, self.params.dt_s
        tau_1 = tau_2_term = _ZERO3
        if estimate is not None and estimate.valid and _finite(estimate.tau_1, estimate.tau_2):
            if prm.use_tau_1:
                tau_1 = np.asarray(estimate.tau_1, dtype=float)
            if prm.use_tau_2:
                tau_2_term = np.asarray(estimate.tau_2, dtype=float) - ref.tau_2
        Ad, Bd, cd = discretise(ref, tau_1, tau_2_term, prm.discretisation_order)
        x_init = error_state(state, ref, 0)
        ud = np.empty((N, NU))
        ud[:, 0] = ref.thrust_accel[:N]
        ud[:, 1:] = ref.omega[:N]
        du_lo = self.u_min - ud                                     # (10e)
        du_hi = self.u_max - ud                                     # (10f)
        # linearisation points for (10c), (10d): previous prediction, else the current position
        # (the reference may lie inside a keep-out zone, where its normal would be arbitrary)
        prev = self._last_good
        if prev is not None and prev.predicted is not None and ref.t0 - prev.predicted.t0 <= prm.max_shift_age_s:
            lin_p = _sample_knots(prev.predicted, ref.t0, dt, N + 1)
        else:
            lin_p = np.empty((N + 1, 3))
            lin_p[:] = x_init[0:3]
        lin_p[0] = x_init[0:3]
        qd_ok = quadruped_traj is not None and _finite(quadruped_traj.p_world)
        form_target = ref.p[:N].copy()
        sep_n = np.zeros((N, 3))
        sep_rhs = np.full(N, -_BIG)
        if qd_ok:
            pq = _sample_knots(quadruped_traj, ref.t0, dt, N + 1)
            if formation:
                form_target = pq[:N] - np.asarray(p_d, dtype=float).reshape(3)  # (10a) formation term
            d = lin_p[1:] - pq[1:]                                          # (10c), k = 1..N
            nd = np.sqrt(_SUM(d * d, axis=1))[:, None]
            sep_n = np.where(nd > 1e-6, d / np.maximum(nd, 1e-6), _E3)
            sep_rhs = prm.separation_m + _SUM(sep_n * pq[1:], axis=1)
        obs_n = np.zeros((N, M, 3))
        obs_rhs = np.full((N, M), -_BIG)
        px, py = float(x_init[0]), float(x_init[1])
        good = [(math.hypot(float(o.center_world[0]) - px, float(o.center_world[1]) - py) - float(o.radius_m),
                 i, o) for i, o in enumerate(obstacles) if _finite(o.center_world, o.radius_m)]
        good.sort(key=lambda g: g[:2])                                      # nearest surface first
        if M and good:                                                      # (10d), vertical cylinders
            sel = [g[2] for g in good[:M]]
            m = len(sel)
            c = np.array([o.center_world for o in sel], dtype=float)        # (m, 3)
            d = lin_p[1:, None, :] - c                                      # (N, m, 3)
            d[:, :, 2] = 0.0
            nd = np.sqrt(_SUM(d * d, axis=2))[:, :, None]
            n = np.where(nd > 1e-6, d / np.maximum(nd, 1e-6), _E1)
            obs_n[:, :m] = n
            r = np.array([o.radius_m for o in sel], dtype=float) + prm.obstacle_margin_m
            obs_rhs[:, :m] = r + _SUM(n * c, axis=2)
        return LinearisedProblem(Ad, Bd, cd, x_init, ref.p.copy(), form_target, du_lo, du_hi,
                                 sep_n, sep_rhs, obs_n, obs_rhs, qd_ok, min(len(good), M))

    def _stage0_cost(self, x0: np.ndarray, lin: LinearisedProblem) -> float:
        """The k = 0 terms of (10a) at x_0 = ``x0``."""
        e = x0.copy()
        e[0:3] -= lin.p_ref[0]
        f = x0[0:3] - lin.form_target[0]
        return float(np.vdot(self._w_state0 * e, e) + self.params.w_formation * np.vdot(f, f))

    def cost_of(self, z: np.ndarray, lin: LinearisedProblem) -> float:
        """(10a) at ``z`` for instance ``lin``, constants included, from the QP's own cost
        function. ``z`` is in the reference's stacking (:mod:`mpc_casadi`): col{x_0..x_N,
        du_0..du_{N-1}, then the slacks of the rows present: s_sep (N, when the quadruped's
        trajectory is known), s_obs (N x n_obstacles, knot-major)}, i.e. x_0 followed by this
        layout's QP variables; the terms of x_0 are added."""
        z = np.asarray(z, dtype=float)
        qp = self._qp_of(lin.separation, lin.n_obstacles)
        if z.size != NX + qp.nz:
            raise ValueError(f"cost_of: z has {z.size} entries, the layout {NX + qp.nz}")
        const = qp.fill(lin, self) - self._stage0_cost(lin.x_init, lin) + self._stage0_cost(z[:NX], lin)
        zq = z[NX:]
        return float(0.5 * np.vdot(qp.P_diag * zq, zq) + np.vdot(qp.q, zq) + const)

    def solve(self, t: float, state: QuadrotorState, ref: DesiredTrajectory,
              estimate: ObserverEstimate | None = None, quadruped_traj: PredictedTrajectory | None = None,
              p_d: np.ndarray | None = None, obstacles: Sequence[Obstacle] = (),
              formation: bool = True) -> MpcResult:
        prm, N = self.params, self.N
        p_d = _ZERO3 if p_d is None else np.asarray(p_d, dtype=float)
        quat = np.asarray(state.quat_wxyz, dtype=float)
        if not (math.isfinite(t) and _finite(state.p_world, state.v_world, quat) and np.vdot(quat, quat) > 0.25):
            return self._fail(t, state, "invalid_input:state")
        if ref.horizon != N or abs(ref.dt - prm.dt_s) > 1e-9 or not ref.is_finite():
            return self._fail(t, state, "invalid_input:reference")
        if not _finite(p_d):
            return self._fail(t, state, "invalid_input:p_d")
        lin = self.linearise(state, ref, estimate, quadruped_traj, p_d, obstacles, formation)
        self.last_problem = lin
        qp = self._qp_of(lin.separation, lin.n_obstacles)
        # values straight into the layout's preallocated q, l, u and CSC data
        const = qp.fill(lin, self)
        q, lo, hi, Ax = qp.q, qp.lo, qp.hi, qp.Ax
        if not (_finite(q, Ax, lo, hi) and (lo <= hi).all()):
            return self._fail(t, state, "invalid_input:qp_data")
        self.last_qp_size = (qp.nz, qp.nc)
        if qp.solver is None:
            qp.solver = osqp.OSQP()
            A = qp.A_pattern.copy()
            A.data = Ax.copy()
            qp.solver.setup(qp.P, q.copy(), A, lo.copy(), hi.copy(), verbose=False, warm_starting=True,
                            polishing=False, max_iter=prm.max_iter, eps_abs=prm.eps_abs, eps_rel=prm.eps_rel,
                            check_termination=_OSQP_CHECK_EVERY, check_dualgap=False, scaling=_OSQP_SCALING,
                            adaptive_rho=True, adaptive_rho_interval=_OSQP_RHO_INTERVAL,
                            adaptive_rho_tolerance=_OSQP_RHO_TOLERANCE)
            qp.Ax_sent = Ax.copy()
        elif np.array_equal(Ax, qp.Ax_sent):
            # same matrix (e.g. hovering): skip OSQP's re-scaling and refactorisation
            qp.solver.update(q=q, l=lo, u=hi)
        else:
            qp.solver.update(q=q, l=lo, u=hi, Ax=Ax)
            qp.Ax_sent[:] = Ax
        self._solver = qp.solver
        if self._z_prev is not None:
            # warm start from the previous solution, moved along the horizon by the time the
            # reference advanced (fewer iterations than the unshifted one)
            shift = (ref.t0 - self._z_prev_t0) / prm.dt_s
            if not 0.0 < shift < N:
                shift = 0.0
            qp.solver.warm_start(x=qp.shift_z(self._z_prev, shift), y=qp.shift_y(self._y_prev, shift))
        res = qp.solver.solve(raise_error=False)
        info = res.info
        sv = int(info.status_val)
        good = sv == _SOLVED or (prm.accept_inaccurate and sv == _SOLVED_INACCURATE)
        if not good:
            self._z_prev = self._y_prev = None
            return self._fail(t, state, str(info.status), int(info.iter))
        z = np.asarray(res.x, dtype=float)
        y = np.asarray(res.y, dtype=float)
        if z.shape != (qp.nz,) or not _finite(z, y):
            self._z_prev = self._y_prev = None
            return self._fail(t, state, "nonfinite_solution", int(info.iter))
        self._z_prev = np.zeros(self._shift_z_full.k.size)
        self._z_prev[qp.z_full] = z
        self._y_prev = np.zeros(self._shift_y_full.k.size)
        self._y_prev[qp.y_full] = y
        self._z_prev_t0 = ref.t0
        nx, nu = qp.nx, qp.nu
        X = np.empty((N + 1, NX))
        X[0] = lin.x_init
        X[1:] = z[:nx].reshape(N, NX)
        U = np.empty((N, NU))                                       # (3b), (3c): u^qd + du
        U[:, 0] = ref.thrust_accel[:N]
        U[:, 1:] = ref.omega[:N]
        U += z[nx:nx + nu].reshape(N, NU)
        u0 = np.minimum(np.maximum(U[0], self.u_min), self.u_max)
        predicted = PredictedTrajectory(ref.t0, ref.dt, X[:, 0:3].copy(), X[:, 3:6] + ref.v)
        # (10a) with the slacks clipped at 0: OSQP leaves them up to its tolerance below 0
        # (~1e-5), which the linear penalty (1e3 per m) would count as a cost below the optimum
        zc = z.copy()
        np.maximum(zc[nx + nu:], 0.0, out=zc[nx + nu:])
        cost = float(0.5 * np.vdot(qp.P_diag * zc, zc) + np.vdot(q, zc) + const)
        result = MpcResult(True, str(info.status), QuadrotorCommand(t, float(u0[0]), u0[1:].copy()),
                           predicted, cost, int(info.iter), U, X,
                           max(0.0, float(_MAX(z[nx + nu:]))) if qp.ns else 0.0)
        self._last_good = result
        self._last_good_t0 = ref.t0
        return result

    # ------------------------------------------------------------------ fallbacks
    def _fail(self, t: float, state: QuadrotorState, status: str, iters: int = 0) -> MpcResult:
        self.fail_count += 1
        return MpcResult(False, status, self.hover_command(t, state), None, float("nan"), iters)

    def shifted_previous(self, t: float) -> QuadrotorCommand | None:
        """Input of the last good solution at the knot containing ``t`` [s], or None if there is
        none, it is older than ``max_shift_age_s`` or ``t`` lies past its horizon."""
        prev = self._last_good
        if prev is None or prev.inputs is None or not np.isfinite(t):
            return None
        age = t - self._last_good_t0
        if age < 0.0 or age > self.params.max_shift_age_s:
            return None
        k = int(age // self.params.dt_s)
        if k >= self.N:
            return None
        u = np.clip(prev.inputs[k], self.u_min, self.u_max)
        return QuadrotorCommand(t, float(u[0]), u[1:].copy())

    def hover_command(self, t: float, state: QuadrotorState | None = None) -> QuadrotorCommand:
        """Thrust g / cos(tilt) (clipped to the limits) and body rates levelling the attitude;
        plain g and zero rates if ``state`` is missing or non-finite."""
        g = GRAVITY_M_S2
        if state is None or not _finite(state.quat_wxyz) or np.linalg.norm(state.quat_wxyz) < 0.5:
            return QuadrotorCommand(t, float(np.clip(g, self.u_min[0], self.u_max[0])), np.zeros(3))
        R = quat_to_rot(state.quat_wxyz)
        up_b = R.T @ _E3
        a = g / max(float(up_b[2]), 0.5)
        w = self.params.hover_level_gain_1_s * np.cross(_E3, up_b)
        w = np.clip(w, self.u_min[1:], self.u_max[1:])
        return QuadrotorCommand(t, float(np.clip(a, self.u_min[0], self.u_max[0])), w)

    def fallback(self, t: float, state: QuadrotorState | None) -> tuple[QuadrotorCommand, str]:
        """The shell's fallback chain: (shifted previous solution, 'shifted') else (hover, 'hover')."""
        u = self.shifted_previous(t)
        if u is not None:
            return u, "shifted"
        return self.hover_command(t, state), "hover"

    def reset(self) -> None:
        """Forget warm start and previous solution (e.g. after landing)."""
        self._z_prev = self._y_prev = None
        self._last_good = None
        self._last_good_t0 = -np.inf
