"""Error-state MPC of the quadrotor, problem (10), solved with OSQP.

Each :meth:`QuadrotorMpc.solve` linearises (10) about the desired trajectory
(:mod:`cabletow.quadrotor.mpc_model`: the error-state model (3), (4) discretised, (10c), (10d)
as half-spaces about the previous prediction), writes the numbers into the QP layout of the
constraints present (:mod:`cabletow.quadrotor.mpc_qp`), solves it with OSQP warm-started from
the previous solution and checks the result.

Cost (10a), weighted squares: sum_{k<N} |p_k - p^qd_k|^2_Wp + |dv_k|^2_Wv + |dR_k|^2_WR
+ |du_k|^2_Wu + w_f |p(t_k) - p^q_k - p^d|^2 + terminal |x_N - x^qd_N|^2_WN + slack penalty.
The formation target p(t_k) - p^d comes from the quadruped's predicted trajectory; without one
it equals p^qd_k, so the Hessian is the same constant diagonal in every solve. Constraints:
(10b) the model, (10e)/(10f) u_min - u^qd_k <= du_k <= u_max - u^qd_k (thrust acceleration and
body-rate limits of QuadrotorModel), and for k = 1..N the separation from the quadruped (10c)
and the obstacles (10d), soft: ``MpcResult.max_slack_m`` reports the violation the solver
accepted.

The warm start is the previous solution moved along the horizon by the time the reference
advanced (linear interpolation between knots), so it carries over when obstacles come and go.

Failure: ``MpcResult.ok`` is False (with ``status`` saying why: invalid input, OSQP status,
non-finite solution) and ``u0`` is :meth:`QuadrotorMpc.hover_command`; the shell should then
use :meth:`QuadrotorMpc.shifted_previous` and, if that is None, the hover command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import osqp
import scipy.sparse as sp

from cabletow.math.so3 import quat_to_rot
from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadrotor.mpc_model import (
    AD_PATTERN,
    BD_PATTERN,
    BIG,
    NU,
    NX,
    LinearisedProblem,
    all_finite,
    attitude_error,
    disc_constants,
    discretise,
    error_state,
    obstacle_half_spaces,
    sample_knots,
    separation_half_spaces,
)
from cabletow.quadrotor.mpc_qp import CostWeights, QpLayout, full_layout_shifts
from cabletow.quadrotor.observer import ObserverEstimate
from cabletow.quadrotor.reference import DesiredTrajectory, input_bounds
from cabletow.types import Obstacle, PredictedTrajectory, QuadrotorCommand, QuadrotorState

__all__ = ["AD_PATTERN", "BD_PATTERN", "NU", "NX", "LinearisedProblem", "MpcResult", "QuadrotorMpc",
           "QuadrotorMpcParams", "attitude_error", "discretise", "error_state"]

_E3 = np.array([0.0, 0.0, 1.0])
_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False
_MAX = np.maximum.reduce  # the ufunc reduction itself: ndarray.max goes through Python wrappers first
_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
_SOLVED_INACCURATE = int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
_OSQP_SCALING = 4
"""Ruiz equilibration passes (OSQP's default 10). OSQP re-runs them in every ``update`` that
changes A, i.e. every solve (~13 us each); 4 converge as fast on this problem (same iteration
counts, same cost against IPOPT in ``bench_quadrotor_mpc``)."""
_OSQP_CHECK_EVERY = 10
"""OSQP tests termination every this many iterations [-]."""
_OSQP_RHO_INTERVAL = 25
"""Iterations between OSQP's adaptive-rho checks [-] (default 50). Warm-started solves take
20-40 iterations: with 50 they never adapt rho, so each keeps whatever the last hard solve
left."""
_OSQP_RHO_TOLERANCE = 2.0
"""OSQP changes rho when its estimate differs by more than this factor [-] (default 5; each
change refactorises the KKT matrix, ~50 us): 2 lets a hard solve (a constraint becoming active,
the first warm-started solve) correct rho early instead of finishing on a poor one."""


@parameters
class QuadrotorMpcParams:
    """Parameters of the quadrotor MPC (10). Weights are quadratic-cost diagonals; the names
    are those of the quadruped's MPC (9) for the same quantities."""

    horizon_n: int = param(20, UNITLESS, (2, 100))
    """Number of steps N^q."""
    dt_s: float = param(0.05, "s", (0.01, 0.2))
    """Step Delta t."""
    weight_p: tuple[float, float, float] = param((40.0, 40.0, 60.0), "1/m^2", (0.0, 1e6))
    """Position tracking weight L_x^q (p block) of (10a)."""
    weight_v: tuple[float, float, float] = param((2.0, 2.0, 2.0), "s^2/m^2", (0.0, 1e6))
    """Velocity-error weight (L_x^q, v block)."""
    weight_attitude: tuple[float, float, float] = param((1.0, 1.0, 1.0), "1/rad^2", (0.0, 1e6))
    """Attitude-error weight (L_x^q, on the SO(3) error dR)."""
    weight_thrust: float = param(0.05, "s^4/m^2", (0.0, 1e6))
    """Input weight on delta a (L_u^q)."""
    weight_omega: tuple[float, float, float] = param((0.2, 0.2, 0.5), "s^2/rad^2", (0.0, 1e6))
    """Input weight on delta omega, the body-rate input (L_u^q)."""
    weight_formation: float = param(20.0, "1/m^2", (0.0, 1e6))
    """Soft-formation weight L_p^q of (10a)."""
    terminal_weight_scale: float = param(5.0, UNITLESS, (0.0, 1000.0))
    """Terminal weight L_N^q = scale * stage tracking weight."""
    use_tau_1: bool = param(True, UNITLESS)
    """Use tau_1^q hat in (4a)."""
    use_tau_2: bool = param(True, UNITLESS)
    """Use the velocity-level estimate tau_2^q in (4b)."""
    separation_r1_m: float = param(0.8, "m", (0.0, 10.0))
    """Safe distance r_1 of (10c) to the quadruped's CoM."""
    obstacle_r2_m: float = param(0.4, "m", (0.0, 5.0))
    """Safe distance r_2 of (10d) beyond the obstacle's radius."""
    max_obstacles: int = param(4, UNITLESS, (0, 32))
    """Obstacle slots in the QP (nearest first)."""
    slack_linear_weight: float = param(1e3, "1/m", (0.0, 1e8))
    """Linear penalty on constraint slack."""
    slack_quadratic_weight: float = param(1e4, "1/m^2", (0.0, 1e8))
    """Quadratic penalty on constraint slack."""
    discretisation_order: int = param(3, UNITLESS, (1, 4))
    """1 = the paper's Euler form (4); 2..4 = series of exp(A dt) (:mod:`cabletow.quadrotor.mpc_model`)."""
    osqp_max_iter: int = param(4000, UNITLESS, (1, 100000))
    """OSQP iteration limit."""
    osqp_eps_abs: float = param(1e-4, UNITLESS, (1e-10, 1.0))
    """OSQP absolute tolerance (1e-4: cost within ~0.05 % of IPOPT's optimum)."""
    osqp_eps_rel: float = param(1e-4, UNITLESS, (1e-10, 1.0))
    """OSQP relative tolerance."""
    accept_inaccurate: bool = param(True, UNITLESS)
    """Treat OSQP 'solved inaccurate' as success (solution is still checked for finiteness)."""
    max_shift_age_s: float = param(0.5, "s", (0.0, 5.0))
    """shifted_previous() returns None when the last good solution is older than this."""
    hover_level_gain_1_s: float = param(2.0, "1/s", (0.0, 50.0))
    """Hover fallback: body-rate gain levelling the attitude."""
    model: QuadrotorModel = QuadrotorModel()
    """The quadrotor's mass and input limits (10e), (10f)."""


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



def _cost_weights(prm: QuadrotorMpcParams) -> CostWeights:
    """(10a)'s weights per knot: the terminal ones scaled, the formation weight on p for k < N."""
    N = prm.horizon_n
    w_state = np.tile(np.r_[prm.weight_p, prm.weight_v, prm.weight_attitude], (N + 1, 1)).astype(float)
    w_state[N] *= prm.terminal_weight_scale
    w_state0 = w_state[0].copy()
    w_pos = w_state[:, 0:3].copy()
    w_state[:N, 0:3] += prm.weight_formation            # formation term, k < N
    w_input = np.tile(np.r_[prm.weight_thrust, prm.weight_omega], N)
    return CostWeights(w_state0, w_pos, 2.0 * w_state.ravel(), 2.0 * w_input,
                       2.0 * prm.slack_quadratic_weight, prm.slack_linear_weight, prm.weight_formation)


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
        self.N = prm.horizon_n
        self.M = prm.max_obstacles
        self.u_min, self.u_max = input_bounds(prm.model)
        disc_constants(self.N, prm.dt_s, prm.discretisation_order)  # built here, not in the first solve
        self._weights = _cost_weights(prm)
        # warm-start maps on the layout with every row and slack (see QpLayout)
        self._shift_z_full, self._shift_y_full = full_layout_shifts(self.N, self.M)
        self._qps: dict[tuple[bool, int], QpLayout] = {}
        for n_obs in range(self.M + 1):                     # the layouts in flight, not in a solve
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

    def _qp_of(self, sep: bool, n_obs: int) -> QpLayout:
        qp = self._qps.get((sep, n_obs))
        if qp is None:
            qp = self._qps[(sep, n_obs)] = QpLayout(self.N, self.M, sep, n_obs, self._weights,
                                                    self._shift_z_full, self._shift_y_full)
        return qp

    def qp_matrices(self, lin: LinearisedProblem) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        """Constraint matrix A and bounds l, u of the QP of ``lin`` (its layout, see :class:`QpLayout`)."""
        qp = self._qp_of(lin.separation, lin.n_obstacles)
        qp.fill(lin)
        A = qp.A_pattern.copy()
        A.data = qp.Ax.copy()
        return A, qp.lo.copy(), qp.hi.copy()

    # ------------------------------------------------------------------ linearisation
    def linearise(self, state: QuadrotorState, ref: DesiredTrajectory, estimate: ObserverEstimate | None,
                  quadruped_traj: PredictedTrajectory | None, p_d: np.ndarray,
                  obstacles: Sequence[Obstacle], formation: bool = True) -> LinearisedProblem:
        """Build the numbers of (10) for this instance (no solver call). ``formation=False``
        keeps the separation constraint (10c) but makes the formation term of (10a) track the
        reference instead (take-off and landing: keep away from the quadruped, no formation)."""
        prm, N, dt = self.params, self.N, self.params.dt_s
        tau_1, tau_2_term = self._disturbance(estimate, ref)
        Ad, Bd, cd = discretise(ref, tau_1, tau_2_term, prm.discretisation_order)
        x_init = error_state(state, ref, 0)
        ud = np.empty((N, NU))
        ud[:, 0] = ref.thrust_accel[:N]
        ud[:, 1:] = ref.omega[:N]
        du_lo = self.u_min - ud                                     # (10e)
        du_hi = self.u_max - ud                                     # (10f)
        lin_p = self._linearisation_points(ref, x_init)
        qd_ok = quadruped_traj is not None and all_finite(quadruped_traj.p_world)
        form_target = ref.p[:N].copy()
        sep_n = np.zeros((N, 3))
        sep_rhs = np.full(N, -BIG)
        if qd_ok:
            pq = sample_knots(quadruped_traj, ref.t0, dt, N + 1)
            if formation:
                form_target = pq[:N] - np.asarray(p_d, dtype=float).reshape(3)  # (10a) formation term
            sep_n, sep_rhs = separation_half_spaces(lin_p, pq, prm.separation_r1_m)
        obs_n, obs_rhs, n_obs = obstacle_half_spaces(lin_p, x_init, obstacles, self.M, prm.obstacle_r2_m)
        return LinearisedProblem(Ad, Bd, cd, x_init, ref.p.copy(), form_target, du_lo, du_hi,
                                 sep_n, sep_rhs, obs_n, obs_rhs, qd_ok, n_obs)

    def _disturbance(self, estimate: ObserverEstimate | None,
                     ref: DesiredTrajectory) -> tuple[np.ndarray, np.ndarray]:
        """tau_1 of (4a) and tau_2 - tau_2^d of (4b) [m/s, m/s^2]; zero unless the estimate is
        valid, finite and the parameters use it."""
        prm = self.params
        tau_1 = tau_2_term = _ZERO3
        if estimate is not None and estimate.valid and all_finite(estimate.tau_1, estimate.tau_2):
            if prm.use_tau_1:
                tau_1 = np.asarray(estimate.tau_1, dtype=float)
            if prm.use_tau_2:
                tau_2_term = np.asarray(estimate.tau_2, dtype=float) - ref.tau_2
        return tau_1, tau_2_term

    def _linearisation_points(self, ref: DesiredTrajectory, x_init: np.ndarray) -> np.ndarray:
        """(N+1, 3) positions about which (10c), (10d) are linearised: the previous prediction,
        else the current position (the reference may lie inside a keep-out zone, where its
        normal would be arbitrary); knot 0 is the current position."""
        N, prm = self.N, self.params
        prev = self._last_good
        if prev is not None and prev.predicted is not None and ref.t0 - prev.predicted.t0 <= prm.max_shift_age_s:
            lin_p = sample_knots(prev.predicted, ref.t0, prm.dt_s, N + 1)
        else:
            lin_p = np.empty((N + 1, 3))
            lin_p[:] = x_init[0:3]
        lin_p[0] = x_init[0:3]
        return lin_p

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
        w = self._weights
        const = qp.fill(lin) - w.stage0(lin.x_init, lin) + w.stage0(z[:NX], lin)
        zq = z[NX:]
        return float(0.5 * np.vdot(qp.P_diag * zq, zq) + np.vdot(qp.q, zq) + const)

    # ------------------------------------------------------------------ solve
    def solve(self, t: float, state: QuadrotorState, ref: DesiredTrajectory,
              estimate: ObserverEstimate | None = None, quadruped_traj: PredictedTrajectory | None = None,
              p_d: np.ndarray | None = None, obstacles: Sequence[Obstacle] = (),
              formation: bool = True) -> MpcResult:
        """One solve of (10): check the inputs, linearise, fill the layout's QP, hand it to
        OSQP warm-started, accept or reject its solution."""
        p_d = _ZERO3 if p_d is None else np.asarray(p_d, dtype=float)
        invalid = self._invalid_input(t, state, ref, p_d)
        if invalid is not None:
            return self._fail(t, state, invalid)
        lin = self.linearise(state, ref, estimate, quadruped_traj, p_d, obstacles, formation)
        self.last_problem = lin
        qp = self._qp_of(lin.separation, lin.n_obstacles)
        const = qp.fill(lin)          # values straight into the layout's preallocated q, l, u and A
        if not (all_finite(qp.q, qp.Ax, qp.lo, qp.hi) and (qp.lo <= qp.hi).all()):
            return self._fail(t, state, "invalid_input:qp_data")
        self.last_qp_size = (qp.nz, qp.nc)
        self._load_osqp(qp)
        self._warm_start(qp, ref.t0)
        res = qp.solver.solve(raise_error=False)
        solution = self._accepted(res, qp.nz)
        if isinstance(solution, str):
            self._z_prev = self._y_prev = None
            return self._fail(t, state, solution, int(res.info.iter))
        z, y = solution
        self._keep_for_warm_start(qp, z, y, ref.t0)
        return self._result(t, ref, lin, qp, z, const, res.info)

    def _invalid_input(self, t: float, state: QuadrotorState, ref: DesiredTrajectory, p_d: np.ndarray) -> str | None:
        """The status of an input that cannot be solved for, else None."""
        quat = np.asarray(state.quat_wxyz, dtype=float)
        if not (math.isfinite(t) and all_finite(state.p_world, state.v_world, quat) and np.vdot(quat, quat) > 0.25):
            return "invalid_input:state"
        if ref.horizon != self.N or abs(ref.dt - self.params.dt_s) > 1e-9 or not ref.is_finite():
            return "invalid_input:reference"
        if not all_finite(p_d):
            return "invalid_input:p_d"
        return None

    def _load_osqp(self, qp: QpLayout) -> None:
        """Hands the layout's QP to its OSQP instance: set up the first time, then q, l, u and
        (when it changed) A."""
        prm = self.params
        if qp.solver is None:
            qp.solver = osqp.OSQP()
            A = qp.A_pattern.copy()
            A.data = qp.Ax.copy()
            # terminates on the primal/dual residuals only (no duality-gap test per check)
            qp.solver.setup(qp.P, qp.q.copy(), A, qp.lo.copy(), qp.hi.copy(), verbose=False, warm_starting=True,
                            polishing=False, max_iter=prm.osqp_max_iter, eps_abs=prm.osqp_eps_abs,
                            eps_rel=prm.osqp_eps_rel, check_termination=_OSQP_CHECK_EVERY, check_dualgap=False,
                            scaling=_OSQP_SCALING,
                            adaptive_rho=True, adaptive_rho_interval=_OSQP_RHO_INTERVAL,
                            adaptive_rho_tolerance=_OSQP_RHO_TOLERANCE)
            qp.Ax_sent = qp.Ax.copy()
        elif np.array_equal(qp.Ax, qp.Ax_sent):
            # same matrix (e.g. hovering): skip OSQP's re-scaling and refactorisation
            qp.solver.update(q=qp.q, l=qp.lo, u=qp.hi)
        else:
            qp.solver.update(q=qp.q, l=qp.lo, u=qp.hi, Ax=qp.Ax)
            qp.Ax_sent[:] = qp.Ax
        self._solver = qp.solver

    def _warm_start(self, qp: QpLayout, t0: float) -> None:
        """Warm start from the previous solution moved along the horizon by the time the
        reference (knot 0 at ``t0`` [s]) advanced (fewer iterations than the unshifted one)."""
        if self._z_prev is None:
            return
        shift = (t0 - self._z_prev_t0) / self.params.dt_s
        if not 0.0 < shift < self.N:
            shift = 0.0
        qp.solver.warm_start(x=qp.shift_z(self._z_prev, shift), y=qp.shift_y(self._y_prev, shift))

    def _accepted(self, res: object, nz: int) -> tuple[np.ndarray, np.ndarray] | str:
        """(z, y) of an OSQP result that is solved (or, if accepted, solved inaccurately) and
        finite; else the status saying why not."""
        info = res.info
        sv = int(info.status_val)
        if not (sv == _SOLVED or (self.params.accept_inaccurate and sv == _SOLVED_INACCURATE)):
            return str(info.status)
        z = np.asarray(res.x, dtype=float)
        y = np.asarray(res.y, dtype=float)
        if z.shape != (nz,) or not all_finite(z, y):
            return "nonfinite_solution"
        return z, y

    def _keep_for_warm_start(self, qp: QpLayout, z: np.ndarray, y: np.ndarray, t0: float) -> None:
        """The solution placed in the full layout (zero for the rows and slacks this one lacks)."""
        self._z_prev = np.zeros(self._shift_z_full.k.size)
        self._z_prev[qp.z_full] = z
        self._y_prev = np.zeros(self._shift_y_full.k.size)
        self._y_prev[qp.y_full] = y
        self._z_prev_t0 = t0

    def _result(self, t: float, ref: DesiredTrajectory, lin: LinearisedProblem, qp: QpLayout,
                z: np.ndarray, const: float, info: object) -> MpcResult:
        """The accepted solution as inputs (3b), (3c), states, prediction and cost; kept as the
        last good one."""
        N, nx, nu = self.N, qp.nx, qp.nu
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
        cost = float(0.5 * np.vdot(qp.P_diag * zc, zc) + np.vdot(qp.q, zc) + const)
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
        if state is None or not all_finite(state.quat_wxyz) or np.linalg.norm(state.quat_wxyz) < 0.5:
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
