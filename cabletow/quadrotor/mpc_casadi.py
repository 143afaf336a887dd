"""Reference implementation of the quadrotor MPC (10) in CasADi + IPOPT, for benchmarks only.

The instance (linearisation (4), targets, bounds, half-space normals) is taken from
:class:`~cabletow.quadrotor.mpc_model.LinearisedProblem`, but the cost (10a) and the constraints
(10b)-(10f) are written out again symbolically here, so agreement of the optimal costs also
cross-checks the OSQP matrix assembly. ``bench_quadrotor_mpc`` runs both on the same closed-loop
instances; ``bench_quadrotor_observer`` times one observer step. Timing happens only here (the
bench functions), never inside the nodes.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from cabletow.bench_timing import percentiles
from cabletow.math.so3 import Exp, rot_to_quat
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.quadrotor.mpc import QuadrotorMpc, QuadrotorMpcParams
from cabletow.quadrotor.mpc_model import NU, NX, LinearisedProblem
from cabletow.quadrotor.observer import QuadrotorObserver
from cabletow.quadrotor.reference import formation_reference
from cabletow.types import Obstacle, PredictedTrajectory, QuadrotorState

_INF = 1e19  # IPOPT's nlp_upper_bound_inf default is 1e19


class CasadiQuadrotorMpc:
    """Problem (10) with the same weights as a :class:`QuadrotorMpc` (parametric IPOPT).

    Like the OSQP problem it carries the rows of (10c) only when the quadruped's trajectory is
    known and of (10d) only for the obstacles present: one solver per such layout, built on
    first use, so both sides solve the same-size problem."""

    def __init__(self, params: QuadrotorMpcParams | None = None, ipopt_tol: float = 1e-9) -> None:
        self.params = params or QuadrotorMpcParams()
        self.ipopt_tol = ipopt_tol
        self.N = self.params.horizon_n
        self._solvers: dict[tuple[bool, int], tuple[object, int, int]] = {}

    def _solver(self, separation: bool, n_obs: int) -> tuple[object, int, int]:
        """(IPOPT solver, number of variables, number of constraints) of one layout."""
        key = (separation, n_obs)
        if key in self._solvers:
            return self._solvers[key]
        prm, N, M = self.params, self.N, n_obs
        X = ca.SX.sym("X", NX, N + 1)
        U = ca.SX.sym("U", NU, N)
        Ssep = ca.SX.sym("Ssep", N if separation else 0)
        Sobs = ca.SX.sym("Sobs", N * M)
        Ad = ca.SX.sym("Ad", NX * NX, N)  # column-major reshape per knot
        Bd = ca.SX.sym("Bd", NX * NU, N)
        cd = ca.SX.sym("cd", NX, N)
        x0 = ca.SX.sym("x0", NX)
        pref = ca.SX.sym("pref", 3, N + 1)
        ftgt = ca.SX.sym("ftgt", 3, N)
        sepn = ca.SX.sym("sepn", 3, N if separation else 0)
        obsn = ca.SX.sym("obsn", 3, N * M)
        wp = ca.DM(prm.weight_p)
        wv = ca.DM(prm.weight_v)
        wa = ca.DM(prm.weight_attitude)
        wu = ca.DM(np.r_[prm.weight_thrust, prm.weight_omega])
        J = 0
        g = [X[:, 0] - x0]
        for k in range(N + 1):
            s = prm.terminal_weight_scale if k == N else 1.0
            ep = X[0:3, k] - pref[:, k]
            J += s * (ca.dot(wp * ep, ep) + ca.dot(wv * X[3:6, k], X[3:6, k]) + ca.dot(wa * X[6:9, k], X[6:9, k]))
            if k < N:
                ef = X[0:3, k] - ftgt[:, k]          # (10a) |p - p^q - p^d|, target p - p^d
                J += prm.weight_formation * ca.dot(ef, ef)
                J += ca.dot(wu * U[:, k], U[:, k])
                A_k = ca.reshape(Ad[:, k], NX, NX)
                B_k = ca.reshape(Bd[:, k], NX, NU)
                g.append(X[:, k + 1] - (ca.mtimes(A_k, X[:, k]) + ca.mtimes(B_k, U[:, k]) + cd[:, k]))  # (10b)
        S = ca.vertcat(Ssep, Sobs)
        J += prm.slack_linear_weight * ca.sum1(S) + prm.slack_quadratic_weight * ca.dot(S, S)
        if separation:
            for k in range(1, N + 1):
                g.append(ca.dot(sepn[:, k - 1], X[0:3, k]) + Ssep[k - 1])     # (10c)
        for k in range(1, N + 1):
            for m in range(M):
                j = (k - 1) * M + m
                g.append(ca.dot(obsn[:, j], X[0:3, k]) + Sobs[j])              # (10d)
        z = ca.vertcat(ca.vec(X), ca.vec(U), S)
        par = ca.vertcat(ca.vec(Ad), ca.vec(Bd), ca.vec(cd), x0, ca.vec(pref), ca.vec(ftgt), ca.vec(sepn),
                         ca.vec(obsn))
        nlp = {"x": z, "f": J, "g": ca.vertcat(*g), "p": par}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": self.ipopt_tol,
                "ipopt.hessian_constant": "yes", "ipopt.jac_c_constant": "yes", "ipopt.jac_d_constant": "yes"}
        entry = (ca.nlpsol(f"quadrotor_mpc_ref_{int(separation)}_{M}", "ipopt", nlp, opts),
                 int(z.shape[0]), int(ca.vertcat(*g).shape[0]))
        self._solvers[key] = entry
        return entry

    def solve(self, lin: LinearisedProblem) -> tuple[bool, float, np.ndarray]:
        """Solve one instance; returns (success, cost (10a) incl. constants, z: X, U, then the
        slacks of the rows present)."""
        N, M = self.N, lin.n_obstacles
        solver, nz, ng = self._solver(lin.separation, M)
        Adv = np.stack([lin.Ad[k].ravel(order="F") for k in range(N)], axis=1)
        Bdv = np.stack([lin.Bd[k].ravel(order="F") for k in range(N)], axis=1)
        sep_n = lin.sep_n if lin.separation else np.zeros((0, 3))
        par = np.concatenate([Adv.ravel(order="F"), Bdv.ravel(order="F"), lin.cd.T.ravel(order="F"), lin.x_init,
                              lin.p_ref.T.ravel(order="F"), lin.form_target.T.ravel(order="F"),
                              sep_n.T.ravel(order="F"), lin.obs_n[:, :M].reshape(N * M, 3).T.ravel(order="F")])
        nxv, nuv = NX * (N + 1), NU * N
        lbx = np.full(nz, -_INF)
        ubx = np.full(nz, _INF)
        lbx[nxv:nxv + nuv] = lin.du_lo.ravel()        # (10e)
        ubx[nxv:nxv + nuv] = lin.du_hi.ravel()        # (10f)
        lbx[nxv + nuv:] = 0.0
        lbg = np.zeros(ng)
        ubg = np.zeros(ng)
        r = NX * (N + 1)
        if lin.separation:
            lbg[r:r + N] = np.maximum(lin.sep_rhs, -_INF)
            ubg[r:r + N] = _INF
            r += N
        lbg[r:r + N * M] = np.maximum(lin.obs_rhs[:, :M].ravel(), -_INF)
        ubg[r:r + N * M] = _INF
        sol = solver(x0=np.zeros(nz), p=par, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        ok = bool(solver.stats()["success"])
        zc = np.asarray(sol["x"]).ravel()
        # CasADi stacks X column-major = knot after knot, like OSQP's z
        return ok, float(sol["f"]), zc


# ------------------------------------------------------------------ benchmark instances
def _instances(mpc: QuadrotorMpc, n_steps: int, seed: int = 0):
    """Closed-loop instances: quadrotor following a quadruped walking along +x past an obstacle."""
    from cabletow.math.so3 import project_to_so3  # local: bench only

    rng = np.random.default_rng(seed)
    prm = mpc.params
    N, dt = prm.horizon_n, prm.dt_s
    p_d = np.array([-1.0, 0.0, -1.0])  # quadruped minus quadrotor: quadrotor 1 m ahead, 1 m up
    p = np.array([-1.3, 0.2, 1.1]); v = np.zeros(3); R = np.eye(3)
    obstacles = [Obstacle(np.array([1.5, 1.0, 0.0]), 0.3)]
    for i in range(n_steps):
        t = 0.01 * i
        ts = t + dt * np.arange(N + 1)
        vq = np.array([0.4, 0.0, 0.0])
        pq = np.array([0.0, 0.0, 0.3]) + np.outer(ts, vq) + 0.01 * np.sin(12 * ts)[:, None] * np.array([0, 0, 1.0])
        traj = PredictedTrajectory(t, dt, pq, np.tile(vq, (N + 1, 1)))
        state = QuadrotorState(t, p, v, rot_to_quat(R), np.zeros(3), True, True, False)
        ref, _ = formation_reference(traj, p_d, t, dt, N, state)
        yield t, state, ref, traj, p_d, obstacles
        res = mpc.solve(t, state, ref, None, traj, p_d, obstacles)
        u = res.u0 if res.ok else mpc.fallback(t, state)[0]
        # crude plant step (2) at 100 Hz with a small random disturbance
        acc = -GRAVITY_M_S2 * np.array([0, 0, 1.0]) + u.thrust_accel * R[:, 2] + 0.1 * rng.standard_normal(3)
        p = p + v * 0.01 + 0.5 * acc * 1e-4
        v = v + acc * 0.01
        R = project_to_so3(R @ Exp(u.body_rates * 0.01))


def bench_quadrotor_mpc(n_instances: int = 100, params: QuadrotorMpcParams | None = None) -> dict[str, dict]:
    """Times OSQP (linearise + update + solve, warm-started, closed loop) vs IPOPT on the same
    instances, each solver in its own pass; returns {"quadrotor_mpc.solve": ..., "ratio.quadrotor_mpc_vs_casadi_ipopt": ...}."""
    prm = params or QuadrotorMpcParams()
    mpc = QuadrotorMpc(prm)
    ref_solver = CasadiQuadrotorMpc(prm)
    ref_solver._solver(True, 1)   # the instances' layout: CasADi's symbolic setup is not a solve
    instances = list(_instances(mpc, n_instances))  # the generator's own MPC closes the loop
    # Each solver is timed in a pass of its own over the same instances, as each runs in a
    # process of its own: solved alternately, IPOPT's working set evicted OSQP's from the caches
    # between solves (ours read 0.81 ms p50 that way against 0.50 ms alone on a quiet machine).
    bench_mpc = QuadrotorMpc(prm)  # a second instance, so the generator's solves are not timed
    t_ours, solved = [], []
    for t, state, ref, traj, p_d, obs in instances:
        t1 = time.perf_counter()
        res = bench_mpc.solve(t, state, ref, None, traj, p_d, obs)
        t_ours.append((time.perf_counter() - t1) * 1e3)
        solved.append((res, bench_mpc.last_problem))
    t_ref, rel = [], []
    for res, lin in solved:
        t1 = time.perf_counter()
        ok, cost_ref, _ = ref_solver.solve(lin)
        t_ref.append((time.perf_counter() - t1) * 1e3)
        if res.ok and ok:
            rel.append(abs(res.cost - cost_ref) / max(abs(cost_ref), 1e-9))
    p50, p99 = percentiles(t_ours)
    r50, r99 = percentiles(t_ref)
    n_vars, n_constraints = bench_mpc.last_qp_size  # the QP OSQP solved (rows of empty slots left out)
    cond = {"horizon": prm.horizon_n, "dt_s": prm.dt_s, "n_vars": n_vars, "n_constraints": n_constraints,
            "obstacle_slots": prm.max_obstacles, "instances": n_instances}
    return {
        "quadrotor_mpc.solve": {"p50": p50, "p99": p99, "unit": "ms", **cond,
                                "includes": "linearisation + OSQP update + warm-started solve"},
        "ratio.quadrotor_mpc_vs_casadi_ipopt": {
            "p50": r50 / p50, "p99": r99 / p99, "unit": "x (reference time / ours)",
            "reference_p50_ms": r50, "reference_p99_ms": r99, "ours_p50_ms": p50, "ours_p99_ms": p99,
            "cost_rel_diff": float(max(rel)) if rel else float("nan"), "compared": len(rel), **cond},
    }


def bench_quadrotor_observer(n_steps: int = 2000) -> dict[str, dict]:
    """Times QuadrotorObserver.update at 200 Hz samples; {"quadrotor_observer.step": ...} (µs)."""
    obs = QuadrotorObserver()
    times = []
    q = np.array([1.0, 0, 0, 0])
    for i in range(n_steps):
        t = 0.005 * i
        s = QuadrotorState(t, np.array([0.1 * t, 0, 1.0]), np.array([0.1, 0, 0]), q)
        t1 = time.perf_counter()
        obs.update(t, s, GRAVITY_M_S2)
        times.append((time.perf_counter() - t1) * 1e6)
    p50, p99 = percentiles(times[10:])
    return {"quadrotor_observer.step": {"p50": p50, "p99": p99, "unit": "us", "sample_rate_hz": 200.0,
                                        "axes": 3, "channels": 2}}
