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

The sparsity pattern is built once; every solve only updates q, A values, l and u (checked to
be finite with l <= u before ``update``) and warm-starts from the previous solution.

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

from cabletow.math.so3 import Exp_batch, Log, hat, quat_to_rot
from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.quadrotor.observer import ObserverEstimate
from cabletow.quadrotor.reference import DesiredTrajectory, input_bounds, sample_positions
from cabletow.types import Obstacle, PredictedTrajectory, QuadrotorCommand, QuadrotorState

NX = 9
NU = 4
_E3 = np.array([0.0, 0.0, 1.0])
_E3X = hat(_E3)
_BIG = 1e20  # "infinite" bound handed to OSQP (it clips at OSQP_INFTY = 1e30)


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


def discretise(ref: DesiredTrajectory, tau_1: np.ndarray, tau_2_term: np.ndarray,
               order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(4a)-(4c) for every knot: Ad (N,9,9), Bd (N,9,4), cd (N,9) of x_{k+1} = Ad x + Bd du + cd.

    ``tau_1`` (3,) [m/s] enters (4a); ``tau_2_term`` (3,) [m/s^2] = tau_2 - tau_2^d enters (4b).
    """
    N, dt = ref.horizon, ref.dt
    R = ref.R[:N]
    a = ref.thrust_accel[:N]
    Ac = np.zeros((N, NX, NX))
    Ac[:, 0:3, 3:6] = np.eye(3)                                   # (4a) p <- dv
    Ac[:, 3:6, 6:9] = -a[:, None, None] * (R @ _E3X)               # (4b) dv <- dR
    Bc = np.zeros((N, NX, NU))
    Bc[:, 3:6, 0] = R[:, :, 2]                                     # (4b) dv <- da (R e3)
    Bc[:, 6:9, 1:4] = np.eye(3)                                    # (4c) dR <- dw
    cc = np.zeros((N, NX))
    cc[:, 0:3] = ref.v[:N] + tau_1                                 # (4a) v^qd + tau_1
    cc[:, 3:6] = tau_2_term                                        # (4b) tau_2 - tau_2^d
    w = ref.omega[:N]
    W = np.zeros((N, 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = w[:, 2], -w[:, 1], w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = -w[:, 2], w[:, 1], -w[:, 0]
    Ac[:, 6:9, 6:9] = W                                            # (4c) -[w^qd]x
    # Series: Ad = sum (A dt)^i / i!, Gamma = sum A^i dt^(i+1)/(i+1)!
    Ad = np.tile(np.eye(NX), (N, 1, 1))
    Gam = np.tile(np.eye(NX) * dt, (N, 1, 1))
    term = np.tile(np.eye(NX), (N, 1, 1))
    fact = 1.0
    for i in range(1, order + 1):
        term = term @ Ac
        fact *= i
        Ad = Ad + term * dt**i / fact
        if i < order:
            Gam = Gam + term * dt ** (i + 1) / (fact * (i + 1))
    Ad[:, 6:9, 6:9] = Exp_batch(-w * dt)  # (4c) exact
    Bd = Gam @ Bc
    cd = np.einsum("nij,nj->ni", Gam, cc)
    if order >= 2:
        cd[:, 0:3] += 0.5 * dt * dt * ref.a[:N]  # v^qd varies within the step
    return Ad, Bd, cd


def error_state(state: QuadrotorState, ref: DesiredTrajectory, k: int = 0) -> np.ndarray:
    """x = col{p^q, delta v^q (3a), delta R^q (3d)} relative to knot k of ``ref``."""
    R = quat_to_rot(state.quat_wxyz)
    return np.concatenate([
        np.asarray(state.p_world, dtype=float),
        np.asarray(state.v_world, dtype=float) - ref.v[k],
        Log(ref.R[k].T @ R),
    ])


def _finite(*xs: object) -> bool:
    return all(np.all(np.isfinite(np.asarray(x, dtype=float))) for x in xs)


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
        self._build_structure()
        self._solver: osqp.OSQP | None = None
        self._z_prev: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None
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
        # dynamics: x_{k+1} - Ad x_k - Bd u_k = cd. Order per k: I, Ad (row-major), Bd
        self._dyn_row0 = r
        for k in range(N):
            rk = r + NX * k + np.arange(NX)
            rows.append(rk); cols.append(NX * (k + 1) + np.arange(NX))
            rows.append(np.repeat(rk, NX)); cols.append(np.tile(NX * k + np.arange(NX), NX))
            rows.append(np.repeat(rk, NU)); cols.append(np.tile(iu0 + NU * k + np.arange(NU), NX))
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
        # perm[j] = position in our entry order of CSC data element j
        self._perm = marker.data.astype(np.int64) - 1
        self._A_pattern = marker
        self._nnz = nnz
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

    def _constraint_values(self, lin: LinearisedProblem) -> np.ndarray:
        N, M = self.N, self.M
        dyn = np.concatenate([np.ones((N, NX)), -lin.Ad.reshape(N, -1), -lin.Bd.reshape(N, -1)], axis=1)
        sep = np.concatenate([lin.sep_n, np.ones((N, 1))], axis=1)
        obs = np.concatenate([lin.obs_n, np.ones((N, M, 1))], axis=2)
        vals = np.concatenate([np.ones(NX), dyn.ravel(), np.ones(NU * N), sep.ravel(), obs.ravel(),
                               np.ones(self.ns)])
        return vals[self._perm]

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
        ud = np.column_stack([ref.thrust_accel[:N], ref.omega[:N]])
        du_lo = self.u_min - ud                                     # (10e)
        du_hi = self.u_max - ud                                     # (10f)
        ts = ref.t0 + dt * np.arange(N + 1)
        # linearisation points for (10c), (10d): previous prediction, else the current position
        # (the reference may lie inside a keep-out zone, where its normal would be arbitrary)
        lin_p = np.tile(x_init[0:3], (N + 1, 1))
        prev = self._last_good
        if prev is not None and prev.predicted is not None and ref.t0 - prev.predicted.t0 <= prm.max_shift_age_s:
            lin_p = sample_positions(prev.predicted, ts)
        lin_p[0] = x_init[0:3]
        qd_ok = quadruped_traj is not None and _finite(quadruped_traj.p_world)
        form_target = ref.p[:N].copy()
        sep_n = np.zeros((N, 3))
        sep_rhs = np.full(N, -_BIG)
        if qd_ok:
            pq = sample_positions(quadruped_traj, ts)
            if formation:
                form_target = pq[:N] - np.asarray(p_d, dtype=float).reshape(3)  # (10a) formation term
            d = lin_p[1:] - pq[1:]                                          # (10c), k = 1..N
            nd = np.linalg.norm(d, axis=1, keepdims=True)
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
            nd = np.linalg.norm(d, axis=1, keepdims=True)
            n = np.where(nd > 1e-6, d / np.maximum(nd, 1e-6), np.array([1.0, 0.0, 0.0]))
            obs_n[:, m] = n
            obs_rhs[:, m] = o.radius_m + prm.obstacle_margin_m + n @ c
        return LinearisedProblem(Ad, Bd, cd, x_init, ref.p.copy(), form_target, du_lo, du_hi,
                                 sep_n, sep_rhs, obs_n, obs_rhs)

    def _qp_vectors(self, lin: LinearisedProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        N, prm = self.N, self.params
        iu0, is0 = self.nx, self.nx + self.nu
        q = np.zeros(self.nz)
        tgt_w = self._w_state[:, 0:3] * lin.p_ref
        tgt_w[:N] += self._w_form[:N, None] * lin.form_target
        qx = np.zeros((N + 1, NX))
        qx[:, 0:3] = -2.0 * tgt_w
        q[: self.nx] = qx.ravel()
        q[is0:] = prm.slack_weight_lin
        const = float(np.sum(self._w_state[:, 0:3] * lin.p_ref**2)
                      + np.sum(self._w_form[:N, None] * lin.form_target**2))
        lo = np.empty(self.nc)
        hi = np.empty(self.nc)
        lo[:NX] = hi[:NX] = lin.x_init
        d0 = self._dyn_row0
        lo[d0:d0 + NX * N] = hi[d0:d0 + NX * N] = lin.cd.ravel()
        i0 = self._inp_row0
        lo[i0:i0 + NU * N] = lin.du_lo.ravel()
        hi[i0:i0 + NU * N] = lin.du_hi.ravel()
        s0 = self._sep_row0
        lo[s0:s0 + N] = lin.sep_rhs
        hi[s0:s0 + N] = _BIG
        o0 = self._obs_row0
        lo[o0:o0 + N * self.M] = lin.obs_rhs.ravel()
        hi[o0:o0 + N * self.M] = _BIG
        k0 = self._slk_row0
        lo[k0:] = 0.0
        hi[k0:] = _BIG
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
        q, lo, hi, const = self._qp_vectors(lin)
        Ax = self._constraint_values(lin)
        if not (_finite(q, Ax, lo, hi) and np.all(lo <= hi)):
            return self._fail(t, state, "invalid_input:qp_data")
        if self._solver is None:
            self._solver = osqp.OSQP()
            A = self._A_pattern.copy()
            A.data = Ax
            self._solver.setup(self._P, q, A, lo, hi, verbose=False, warm_starting=True, polishing=False,
                               max_iter=prm.max_iter, eps_abs=prm.eps_abs, eps_rel=prm.eps_rel,
                               check_termination=10, scaling=10, adaptive_rho=True)
        else:
            self._solver.update(q=q, l=lo, u=hi, Ax=Ax)
            if self._z_prev is not None:
                self._solver.warm_start(x=self._z_prev, y=self._y_prev)
        res = self._solver.solve(raise_error=False)
        sv = int(res.info.status_val)
        good = sv == osqp.SolverStatus.OSQP_SOLVED or (
            prm.accept_inaccurate and sv == osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        if not good:
            self._z_prev = self._y_prev = None
            return self._fail(t, state, str(res.info.status), int(res.info.iter))
        z = np.asarray(res.x, dtype=float)
        if z.shape != (self.nz,) or not _finite(z, res.y):
            self._z_prev = self._y_prev = None
            return self._fail(t, state, "nonfinite_solution", int(res.info.iter))
        self._z_prev, self._y_prev = z.copy(), np.asarray(res.y, dtype=float).copy()
        X = z[: self.nx].reshape(N + 1, NX)
        dU = z[self.nx:self.nx + self.nu].reshape(N, NU)
        ud = np.column_stack([ref.thrust_accel[:N], ref.omega[:N]])
        U = ud + dU                                                          # (3b), (3c)
        u0 = np.clip(U[0], self.u_min, self.u_max)
        predicted = PredictedTrajectory(ref.t0, ref.dt, X[:, 0:3].copy(), X[:, 3:6] + ref.v)
        cost = float(0.5 * np.sum(self._P_diag * z * z) + q @ z + const)
        result = MpcResult(True, str(res.info.status), QuadrotorCommand(t, float(u0[0]), u0[1:].copy()),
                           predicted, cost, int(res.info.iter), U, X,
                           float(max(0.0, z[self.nx + self.nu:].max())) if self.ns else 0.0)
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
