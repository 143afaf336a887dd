"""Error-state MPC of the quadrotor, problem (10) on the linearised model (3), (4), with OSQP.

Decision variables (stacked): x_k = col{p^q_k, delta v^q_k, delta R^q_k} in R^9 (k = 0..N),
delta u_k = col{delta a_k, delta omega_k} in R^4 (k = 0..N-1), and non-negative slacks of the
linearised collision constraints. World ENU, body FLU, R body->world.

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

The sparsity pattern is built once (the structurally nonzero entries of Ad, Bd only, see
``AD_PATTERN``/``BD_PATTERN``); every solve writes q, l, u and the A values into preallocated
arrays through index maps precomputed at construction (no per-stage Python loops, no sparse
matrix construction), checks them (finite, l <= u), hands them to OSQP in one ``update`` (A
only when it changed) and warm-starts from the previous
solution moved along the horizon by the time the reference advanced (linear interpolation
between knots; ~7 % fewer iterations than the unshifted warm start). OSQP runs 4 Ruiz scaling
passes instead of its default 10: it repeats them in every ``update`` of A, and 4 reach the
same iteration counts and the same cost against the IPOPT reference (``mpc_casadi``), and
terminates on the primal/dual residuals only (``check_dualgap`` off: no duality-gap test per
check, same cost agreement).

Failure: ``MpcResult.ok`` is False (with ``status`` saying why: invalid input, OSQP status,
non-finite solution) and ``u0`` is :meth:`QuadrotorMpc.hover_command`; the shell should then
use :meth:`QuadrotorMpc.shifted_previous` and, if that is None, the hover command.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import osqp
import scipy.sparse as sp

from cabletow.math.so3 import Log, quat_to_rot
from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.quadrotor.observer import ObserverEstimate
from cabletow.quadrotor.reference import DesiredTrajectory, input_bounds, sample_positions
from cabletow.types import Obstacle, PredictedTrajectory, QuadrotorCommand, QuadrotorState

NX = 9
NU = 4
_E3 = np.array([0.0, 0.0, 1.0])
_E1 = np.array([1.0, 0.0, 0.0])
_D3 = np.arange(3)
_SMALL_ANGLE_RAD = 1e-6  # as cabletow.math.so3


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
    """Value of (10a) at the solution, constants included [-] (nan on failure)."""
    iterations: int
    inputs: np.ndarray | None = None
    """(N, 4) absolute inputs [a, wx, wy, wz] of the QP solution along the horizon (not clipped;
    within the bounds up to the solver tolerance)."""
    states: np.ndarray | None = None
    """(N+1, 9) error-state solution col{p, dv, dR}."""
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
    obs_rhs: np.ndarray     # (N, M)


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
    th2 = np.einsum("ij,ij->i", w, w) * (dt * dt)
    th = np.sqrt(th2)
    if th.min() >= _SMALL_ANGLE_RAD:
        sa = np.sin(th) / th
        sb = (1.0 - np.cos(th)) / th2
    elif th.max() < _SMALL_ANGLE_RAD:
        sa = 1.0 - th2 / 6.0
        sb = 0.5 - th2 / 24.0
    else:
        small = th < _SMALL_ANGLE_RAD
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
    R = quat_to_rot(state.quat_wxyz)
    return np.concatenate([
        np.asarray(state.p_world, dtype=float),
        np.asarray(state.v_world, dtype=float) - ref.v[k],
        Log(ref.R[k].T @ R),
    ])


def _shifted(v: np.ndarray, maps: tuple[np.ndarray, ...], shift: float) -> np.ndarray:
    """``v`` (stacked knot blocks) resampled ``shift`` knots later, linear interpolation between
    knots and the last knot held (warm start of a solve whose reference starts later)."""
    k, K, stride, base = maps
    i = int(shift)
    a = shift - i
    k0 = np.minimum(k + i, K - 1)
    k1 = np.minimum(k0 + 1, K - 1)
    return (1.0 - a) * v[base + k0 * stride] + a * v[base + k1 * stride]


def _sample_knots(traj: PredictedTrajectory, t0: float, dt: float, n: int, ts: np.ndarray) -> np.ndarray:
    """:func:`sample_positions` at ``ts`` = t0 + dt * arange(n); when ``traj`` has the same step
    and starts no later than t0 the fractional position is the same at every knot, so the
    interpolation is two slices (no fancy indexing), the knots past its end extrapolated with its
    last velocity as there."""
    P = traj.p_world
    s0 = (t0 - traj.t0) / traj.dt
    if not (isinstance(P, np.ndarray) and P.ndim == 2 and P.shape[0] >= 2 and abs(traj.dt - dt) <= 1e-12 * dt
            and s0 >= 0.0):
        return sample_positions(traj, ts)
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
    for x in xs:
        if not np.isfinite(np.asarray(x, dtype=float)).all():
            return False
    return True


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
        self.nx = NX * (N + 1)
        self.nu = NU * N
        self.ns = N * (1 + M)
        self.nz = self.nx + self.nu + self.ns
        self._knot_dt = prm.dt_s * np.arange(N + 1)
        _disc_constants(N, prm.dt_s, prm.discretisation_order)  # built here, not in the first solve
        self._build_structure()
        self._solver: osqp.OSQP | None = None
        self._Ax_sent: np.ndarray | None = None  # constraint values OSQP holds
        self._z_prev: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None
        self._z_prev_t0: float = -np.inf
        self._last_good: MpcResult | None = None
        self._last_good_t0: float = -np.inf
        self.last_problem: LinearisedProblem | None = None
        self.fail_count = 0

    # ------------------------------------------------------------------ structure (once)
    def _build_structure(self) -> None:
        prm, N, M = self.params, self.N, self.M
        iu0, is0 = self.nx, self.nx + self.nu
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        r = 0
        # initial state: x_0 = x_init
        rows.append(np.arange(NX)); cols.append(np.arange(NX)); r += NX
        # dynamics: x_{k+1} - Ad x_k - Bd u_k = cd. Order per k: I, Ad, Bd (structural nonzeros,
        # row-major; see AD_PATTERN, BD_PATTERN)
        self._dyn_row0 = r
        ai, aj = np.nonzero(AD_PATTERN)
        bi, bj = np.nonzero(BD_PATTERN)
        self._ad_sel = ai * NX + aj
        self._bd_sel = bi * NU + bj
        for k in range(N):
            r0 = r + NX * k
            rows.append(r0 + np.arange(NX)); cols.append(NX * (k + 1) + np.arange(NX))
            rows.append(r0 + ai); cols.append(NX * k + aj)
            rows.append(r0 + bi); cols.append(iu0 + NU * k + bj)
        r += NX * N
        self._inp_row0 = r
        rows.append(r + np.arange(NU * N)); cols.append(iu0 + np.arange(NU * N)); r += NU * N
        # separation (10c), k = 1..N: n . p_k + s >= rhs
        self._sep_row0 = r
        for k in range(1, N + 1):
            rows.append(np.full(4, r + k - 1)); cols.append(np.r_[NX * k + np.arange(3), is0 + k - 1])
        r += N
        # obstacles (10d)
        self._obs_row0 = r
        for k in range(1, N + 1):
            for m in range(M):
                rr = r + (k - 1) * M + m
                rows.append(np.full(4, rr)); cols.append(np.r_[NX * k + np.arange(3), is0 + N + (k - 1) * M + m])
        r += N * M
        # slack >= 0
        self._slk_row0 = r
        rows.append(r + np.arange(self.ns)); cols.append(is0 + np.arange(self.ns)); r += self.ns
        self.nc = r
        rr = np.concatenate(rows); cc = np.concatenate(cols)
        nnz = rr.size
        marker = sp.csc_matrix((np.arange(1, nnz + 1, dtype=float), (rr, cc)), shape=(self.nc, self.nz))
        marker.sort_indices()
        if marker.nnz != nnz:
            raise RuntimeError("duplicate entries in the constraint pattern")
        # perm[j] = position in our entry order of CSC data element j; pos[e] = CSC slot of entry e
        self._perm = marker.data.astype(np.int64) - 1
        self._A_pattern = marker
        self._nnz = nnz
        pos = np.empty(nnz, dtype=np.int64)
        pos[self._perm] = np.arange(nnz)
        # entry order: x_0 (9), per k [I (9), Ad, Bd], inputs, per k [n (3), 1], per (k, m) [n, 1], slacks
        na, nb = self._ad_sel.size, self._bd_sel.size
        e_dyn = NX + (NX + na + nb) * np.arange(N)[:, None]
        self._ia_Ad = pos[(e_dyn + NX + np.arange(na)).ravel()]
        self._ia_Bd = pos[(e_dyn + NX + na + np.arange(nb)).ravel()]
        e_sep = NX + (NX + na + nb) * N + NU * N
        self._ia_sep = pos[(e_sep + 4 * np.arange(N)[:, None] + np.arange(3)).ravel()]
        e_obs = e_sep + 4 * N
        self._ia_obs = pos[(e_obs + 4 * np.arange(N * M)[:, None] + np.arange(3)).ravel()]
        # CSC values: the constant ones once; Ad, Bd and the normals are written every solve
        ones = np.ones(nnz)
        ones[self._ia_Ad] = ones[self._ia_Bd] = ones[self._ia_sep] = ones[self._ia_obs] = 0.0
        self._Ax_const = ones
        self._Ax = ones.copy()
        # P: constant diagonal (cost = sum w (z - target)^2 -> P = 2w, q = -2 w target)
        wp = np.asarray(prm.w_pos, dtype=float)
        wv = np.asarray(prm.w_vel, dtype=float)
        wa = np.asarray(prm.w_att, dtype=float)
        self._w_state = np.tile(np.r_[wp, wv, wa], (N + 1, 1))
        self._w_state[N] *= prm.terminal_scale
        self._w_form = np.zeros(N + 1)
        self._w_form[:N] = prm.w_formation
        self._w_u = np.r_[prm.w_thrust, np.asarray(prm.w_rate, dtype=float)]
        diag = np.zeros(self.nz)
        ws = self._w_state.copy()
        ws[:, 0:3] += self._w_form[:, None]
        diag[: self.nx] = 2.0 * ws.ravel()
        diag[iu0:is0] = 2.0 * np.tile(self._w_u, N)
        diag[is0:] = 2.0 * prm.slack_weight_quad
        self._P_diag = diag
        self._P = sp.diags(diag, format="csc")
        self._w_pos = self._w_state[:, 0:3].copy()
        self._w_form_col = self._w_form[:N, None].copy()
        self._q, self._lo, self._hi = self._new_vectors()
        # time-shift maps of the warm start: knot index, knot count and knot stride of every
        # entry of z and of y (blocks laid out knot after knot)
        def blocks(spec: list[tuple[int, int]]) -> tuple[np.ndarray, ...]:
            kk, KK, st = [], [], []
            for K, width in spec:
                kk.append(np.repeat(np.arange(K), width)); KK.append(np.full(K * width, K))
                st.append(np.full(K * width, width))
            k, K, stride = np.concatenate(kk), np.concatenate(KK), np.concatenate(st)
            return k, K, stride, np.arange(k.size) - k * stride  # base: entry index at knot 0
        z_spec = [(N + 1, NX), (N, NU), (N, 1), (N, M)]
        y_spec = [(1, NX), (N, NX), (N, NU), (N, 1), (N, M), (N, 1), (N, M)]
        self._shift_z = blocks([b for b in z_spec if b[1] > 0])
        self._shift_y = blocks([b for b in y_spec if b[1] > 0])

    def _new_vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u with their constant parts set (slack penalty, one-sided rows, slack >= 0)."""
        N, M = self.N, self.M
        q = np.zeros(self.nz)
        q[self.nx + self.nu:] = self.params.slack_weight_lin
        lo = np.zeros(self.nc)
        hi = np.zeros(self.nc)
        hi[self._sep_row0:self._sep_row0 + N] = _BIG
        hi[self._obs_row0:self._obs_row0 + N * M] = _BIG
        lo[self._slk_row0:] = 0.0
        hi[self._slk_row0:] = _BIG
        return q, lo, hi

    def _constraint_values(self, lin: LinearisedProblem, out: np.ndarray | None = None) -> np.ndarray:
        """CSC values of the constraint matrix for ``lin``, written into ``out`` (default: a new
        array) through the index maps built in :meth:`_build_structure`."""
        if out is None:
            out = self._Ax_const.copy()
        N = self.N
        out[self._ia_Ad] = -lin.Ad.reshape(N, NX * NX)[:, self._ad_sel].reshape(-1)
        out[self._ia_Bd] = -lin.Bd.reshape(N, NX * NU)[:, self._bd_sel].reshape(-1)
        out[self._ia_sep] = lin.sep_n.reshape(-1)
        out[self._ia_obs] = lin.obs_n.reshape(-1)
        return out

    # ------------------------------------------------------------------ per solve
    def linearise(self, state: QuadrotorState, ref: DesiredTrajectory, estimate: ObserverEstimate | None,
                  quadruped_traj: PredictedTrajectory | None, p_d: np.ndarray,
                  obstacles: Sequence[Obstacle], formation: bool = True) -> LinearisedProblem:
        """Build the numbers of (10) for this instance (no solver call). ``formation=False``
        keeps the separation constraint (10c) but makes the formation term of (10a) track the
        reference instead (take-off and landing: keep away from the quadruped, no formation)."""
        prm, N, M, dt = self.params, self.N, self.M, self.params.dt_s
        tau_1 = np.zeros(3)
        tau_2_term = np.zeros(3)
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
        ts = ref.t0 + self._knot_dt
        # linearisation points for (10c), (10d): previous prediction, else the current position
        # (the reference may lie inside a keep-out zone, where its normal would be arbitrary)
        prev = self._last_good
        if prev is not None and prev.predicted is not None and ref.t0 - prev.predicted.t0 <= prm.max_shift_age_s:
            lin_p = _sample_knots(prev.predicted, ref.t0, dt, N + 1, ts)
        else:
            lin_p = np.empty((N + 1, 3))
            lin_p[:] = x_init[0:3]
        lin_p[0] = x_init[0:3]
        qd_ok = quadruped_traj is not None and _finite(quadruped_traj.p_world)
        form_target = ref.p[:N].copy()
        sep_n = np.zeros((N, 3))
        sep_rhs = np.full(N, -_BIG)
        if qd_ok:
            pq = _sample_knots(quadruped_traj, ref.t0, dt, N + 1, ts)
            if formation:
                form_target = pq[:N] - np.asarray(p_d, dtype=float).reshape(3)  # (10a) formation term
            d = lin_p[1:] - pq[1:]                                          # (10c), k = 1..N
            nd = np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
            sep_n = np.where(nd > 1e-6, d / np.maximum(nd, 1e-6), _E3)
            sep_rhs = prm.separation_m + np.einsum("ij,ij->i", sep_n, pq[1:])
        obs_n = np.zeros((N, M, 3))
        obs_rhs = np.full((N, M), -_BIG)
        good = [o for o in obstacles if _finite(o.center_world, o.radius_m)]
        p0 = x_init[0:3]
        good.sort(key=lambda o: float(np.linalg.norm((np.asarray(o.center_world) - p0)[:2])) - o.radius_m)
        for m, o in enumerate(good[:M]):                                    # (10d)
            c = np.asarray(o.center_world, dtype=float)
            d = lin_p[1:] - c
            d[:, 2] = 0.0                                                   # vertical cylinder
            nd = np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
            n = np.where(nd > 1e-6, d / np.maximum(nd, 1e-6), _E1)
            obs_n[:, m] = n
            obs_rhs[:, m] = o.radius_m + prm.obstacle_margin_m + n @ c
        return LinearisedProblem(Ad, Bd, cd, x_init, ref.p.copy(), form_target, du_lo, du_hi,
                                 sep_n, sep_rhs, obs_n, obs_rhs)

    def _fill_vectors(self, lin: LinearisedProblem, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        """Write the instance-dependent parts of q, l, u (arrays from :meth:`_new_vectors`);
        returns the constant of (10a)."""
        N, M = self.N, self.M
        tgt_w = self._w_pos * lin.p_ref
        ftw = self._w_form_col * lin.form_target
        tgt_w[:N] += ftw
        q[: self.nx].reshape(N + 1, NX)[:, 0:3] = -2.0 * tgt_w
        const = float(np.sum(self._w_pos * lin.p_ref**2) + np.sum(ftw * lin.form_target))
        lo[:NX] = hi[:NX] = lin.x_init
        d0 = self._dyn_row0
        lo[d0:d0 + NX * N] = hi[d0:d0 + NX * N] = lin.cd.reshape(-1)
        i0 = self._inp_row0
        lo[i0:i0 + NU * N] = lin.du_lo.reshape(-1)
        hi[i0:i0 + NU * N] = lin.du_hi.reshape(-1)
        s0 = self._sep_row0
        lo[s0:s0 + N] = lin.sep_rhs
        o0 = self._obs_row0
        lo[o0:o0 + N * M] = lin.obs_rhs.reshape(-1)
        return const

    def _qp_vectors(self, lin: LinearisedProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        q, lo, hi = self._new_vectors()
        const = self._fill_vectors(lin, q, lo, hi)
        return q, lo, hi, const

    def cost_of(self, z: np.ndarray, lin: LinearisedProblem) -> float:
        """(10a) at the stacked solution ``z`` for instance ``lin``, constants included."""
        q, _, _, const = self._qp_vectors(lin)
        return float(0.5 * np.sum(self._P_diag * z * z) + q @ z + const)

    def solve(self, t: float, state: QuadrotorState, ref: DesiredTrajectory,
              estimate: ObserverEstimate | None = None, quadruped_traj: PredictedTrajectory | None = None,
              p_d: np.ndarray | None = None, obstacles: Sequence[Obstacle] = (),
              formation: bool = True) -> MpcResult:
        prm, N = self.params, self.N
        p_d = np.zeros(3) if p_d is None else np.asarray(p_d, dtype=float)
        q_norm = np.linalg.norm(np.asarray(state.quat_wxyz, dtype=float))
        if not (np.isfinite(t) and _finite(state.p_world, state.v_world, state.quat_wxyz) and q_norm > 0.5):
            return self._fail(t, state, "invalid_input:state")
        if ref.horizon != N or abs(ref.dt - prm.dt_s) > 1e-9 or not ref.is_finite():
            return self._fail(t, state, "invalid_input:reference")
        if not _finite(p_d):
            return self._fail(t, state, "invalid_input:p_d")
        lin = self.linearise(state, ref, estimate, quadruped_traj, p_d, obstacles, formation)
        self.last_problem = lin
        # values straight into the preallocated q, l, u and CSC data (constant parts set once)
        q, lo, hi, Ax = self._q, self._lo, self._hi, self._Ax
        const = self._fill_vectors(lin, q, lo, hi)
        self._constraint_values(lin, Ax)
        if not (_finite(q, Ax, lo, hi) and (lo <= hi).all()):
            return self._fail(t, state, "invalid_input:qp_data")
        if self._solver is None:
            self._solver = osqp.OSQP()
            A = self._A_pattern.copy()
            A.data = Ax.copy()
            self._solver.setup(self._P, q.copy(), A, lo.copy(), hi.copy(), verbose=False, warm_starting=True,
                               polishing=False, max_iter=prm.max_iter, eps_abs=prm.eps_abs, eps_rel=prm.eps_rel,
                               check_termination=10, check_dualgap=False, scaling=_OSQP_SCALING,
                               adaptive_rho=True)
            self._Ax_sent = Ax.copy()
        else:
            if np.array_equal(Ax, self._Ax_sent):
                # same matrix (e.g. hovering): skip OSQP's re-scaling and refactorisation
                self._solver.update(q=q, l=lo, u=hi)
            else:
                self._solver.update(q=q, l=lo, u=hi, Ax=Ax)
                self._Ax_sent[:] = Ax
            if self._z_prev is not None:
                # warm start from the previous solution, moved along the horizon by the time
                # the reference advanced (fewer iterations than the unshifted one)
                shift = (ref.t0 - self._z_prev_t0) / prm.dt_s
                if 0.0 < shift < N:
                    self._solver.warm_start(x=_shifted(self._z_prev, self._shift_z, shift),
                                            y=_shifted(self._y_prev, self._shift_y, shift))
                else:
                    self._solver.warm_start(x=self._z_prev, y=self._y_prev)
        res = self._solver.solve(raise_error=False)
        info = res.info
        sv = int(info.status_val)
        good = sv == _SOLVED or (prm.accept_inaccurate and sv == _SOLVED_INACCURATE)
        if not good:
            self._z_prev = self._y_prev = None
            return self._fail(t, state, str(info.status), int(info.iter))
        z = np.asarray(res.x, dtype=float)
        y = np.asarray(res.y, dtype=float)
        if z.shape != (self.nz,) or not _finite(z, y):
            self._z_prev = self._y_prev = None
            return self._fail(t, state, "nonfinite_solution", int(info.iter))
        self._z_prev, self._y_prev = z.copy(), y.copy()
        self._z_prev_t0 = ref.t0
        nx, nu = self.nx, self.nu
        X = z[:nx].reshape(N + 1, NX)
        U = z[nx:nx + nu].reshape(N, NU) + np.column_stack([ref.thrust_accel[:N], ref.omega[:N]])  # (3b), (3c)
        u0 = np.clip(U[0], self.u_min, self.u_max)
        predicted = PredictedTrajectory(ref.t0, ref.dt, X[:, 0:3].copy(), X[:, 3:6] + ref.v)
        cost = float(0.5 * ((self._P_diag * z) @ z) + q @ z + const)
        result = MpcResult(True, str(info.status), QuadrotorCommand(t, float(u0[0]), u0[1:].copy()),
                           predicted, cost, int(info.iter), U, X,
                           float(max(0.0, z[nx + nu:].max())) if self.ns else 0.0)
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
