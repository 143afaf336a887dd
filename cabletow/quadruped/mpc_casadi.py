"""Reference solver for the bench: the same QP of problem (9) in CasADi/IPOPT.

:class:`cabletow.quadruped.mpc.QuadrupedMpc` records the QP of its last iteration
(:class:`~cabletow.quadruped.mpc.QpData`: same horizon, same linearised constraints and costs,
at the same linearisation point). :func:`solve_qp_ipopt` solves exactly that QP with IPOPT
through CasADi; :func:`bench_quadruped_mpc` times both and compares their optima.

Timing conditions: "ours" is one whole :meth:`QuadrupedMpc.solve` (linearisation + QP build +
OSQP + checks). The reference time is the same linearisation/build time plus IPOPT's solve of
the identical QP (CasADi graph construction excluded), so the ratio measures the solver.
Bench only: nothing in the control loop imports this module.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from cabletow.bench_timing import percentiles, summarise
from cabletow.models import a1
from cabletow.quadruped.centroidal import base_from_state
from cabletow.quadruped.mpc import MpcCommand, QpData, QuadrupedMpc, QuadrupedMpcParams
from cabletow.types import BaseState, Obstacle, PredictedTrajectory


_BIG = 1e29


def solve_qp_ipopt(qp: QpData, tol: float = 1e-9) -> tuple[np.ndarray, float, float]:
    """Solve min 0.5 z'Pz + q'z + c s.t. l <= Az <= u with IPOPT.

    Returns (z, cost, solve_time_s); the time covers the IPOPT call only.
    """
    nz = qp.q.size
    z = ca.MX.sym("z", nz)
    pdiag = qp.p.diagonal()
    a_dm = ca.DM(qp.a)
    obj = 0.5 * ca.dot(ca.DM(pdiag) * z, z) + ca.dot(ca.DM(qp.q), z)
    nlp = {"x": z, "f": obj, "g": ca.mtimes(a_dm, z)}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": tol,
            "ipopt.hessian_constant": "yes", "ipopt.jac_c_constant": "yes",
            "ipopt.jac_d_constant": "yes", "ipopt.max_iter": 500}
    solver = ca.nlpsol("qp9", "ipopt", nlp, opts)
    lbg = np.where(qp.l <= -_BIG, -np.inf, qp.l)
    ubg = np.where(qp.u >= _BIG, np.inf, qp.u)
    t0 = time.perf_counter()
    sol = solver(x0=np.zeros(nz), lbg=lbg, ubg=ubg)
    elapsed = time.perf_counter() - t0
    zs = np.array(sol["x"]).ravel()
    return zs, float(sol["f"]) + qp.const, elapsed


def _stand_base(t: float) -> BaseState:
    return BaseState(t=t, quat_wxyz=np.array([1.0, 0, 0, 0]), p_world=np.array([0.0, 0.0, 0.30]),
                     v_world=np.zeros(3), omega_body=np.zeros(3),
                     q=a1.STAND_JOINT_POSITIONS_RAD.copy(), dq=np.zeros(12),
                     contact=np.ones(4, dtype=bool))


def bench_quadruped_mpc(
    n_solves: int = 200, n_reference: int = 10, params: QuadrupedMpcParams = QuadrupedMpcParams(),
    warmup: int = 5,
) -> dict[str, dict]:
    """Closed loop on the model (1): trot while walking at 0.3 m/s with a quadrotor nearby and
    one obstacle; times every SQP iteration and, on ``n_reference`` of them, IPOPT on the same QP.
    """
    mpc = QuadrupedMpc(params)
    model = mpc.model
    n, dt = params.horizon_n, params.dt_s
    x = model.state_from_base(_stand_base(0.0))
    dq = np.zeros(12)
    t, ctrl_dt, sub = 0.0, 0.02, 5
    obstacles = [Obstacle(center_world=np.array([3.0, 1.0, 0.0]), radius_m=0.3)]
    ours, ref_ratio, cost_diff = [], [], []
    stride = max(1, n_solves // max(n_reference, 1))
    zero = np.zeros(3)
    for i in range(n_solves):
        quad = PredictedTrajectory(
            t0=t, dt=dt, p_world=np.tile(x[3:6] + [-0.9, 0.2, 1.0], (n + 1, 1)),
            v_world=np.zeros((n + 1, 3)))
        base = base_from_state(model, x, dq, t)
        cmd = MpcCommand((0.3, 0.0), gait="trot")
        t0 = time.perf_counter()
        res = mpc.solve(t, base, zero, zero, cmd, quad, obstacles)
        elapsed = time.perf_counter() - t0
        ours.append(elapsed)
        if res.ok and i % stride == stride - 1 and len(ref_ratio) < n_reference:
            qp = mpc.last_qp
            _, cost_ref, t_ipopt = solve_qp_ipopt(qp)
            t_build = elapsed - mpc.last_osqp_time_s
            ref_ratio.append((t_build + t_ipopt) / elapsed)
            cost_diff.append(abs(res.cost - cost_ref) / max(abs(cost_ref), 1e-9))
        u = res.plan.u[0] if res.ok else mpc.fallback_plan(t, base).u[0]
        for _ in range(sub):
            x = x + ctrl_dt / sub * model.f(x, u, zero, zero)
        dq = u[12:]
        t += ctrl_dt
    cond = {"N": n, "dt_s": dt, "nx": 24, "nu": 24, "n_variables": mpc.nz,
            "n_constraints": mpc.n_constraints}
    return {
        # steady state: the cold start's solves left out
        "quadruped_mpc.solve": summarise(ours, "ms", warmup=min(warmup, len(ours) - 1), **cond,
                                         what="one SQP iteration incl. linearisation (RTI)",
                                         warmup_excluded=warmup),
        "ratio.quadruped_mpc_vs_casadi_ipopt": {
            **dict(zip(("p50", "p99"), percentiles(ref_ratio))),
            "unit": "x (reference time / ours)",
            "cost_rel_diff": float(max(cost_diff)) if cost_diff else float("nan"),
            "samples": len(ref_ratio), **cond},
    }
