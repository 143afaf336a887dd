import numpy as np

from cabletow.quadrotor.mpc import QuadrotorMpc, QuadrotorMpcParams
from cabletow.quadrotor.mpc_casadi import CasadiQuadrotorMpc, _instances, bench_quadrotor_mpc, \
    bench_quadrotor_observer


def test_casadi_reference_reaches_same_cost():
    prm = QuadrotorMpcParams()
    gen = QuadrotorMpc(prm)
    dut = QuadrotorMpc(prm)
    ref_solver = CasadiQuadrotorMpc(prm)
    n = 0
    for i, (t, s, ref, traj, p_d, obs) in enumerate(_instances(gen, 120)):
        if i % 20:
            continue
        res = dut.solve(t, s, ref, None, traj, p_d, obs)
        assert res.ok
        ok, cost, z = ref_solver.solve(dut.last_problem)
        assert ok
        assert abs(res.cost - cost) <= 0.01 * abs(cost)
        # same objective definition: OSQP's own cost function at IPOPT's point equals IPOPT's cost
        assert np.isclose(dut.cost_of(z, dut.last_problem), cost, rtol=1e-6)
        n += 1
    assert n == 6


def test_bench_entries_shape():
    out = bench_quadrotor_mpc(n_instances=10)
    e = out["quadrotor_mpc.solve"]
    assert e["unit"] == "ms" and e["horizon"] == 20 and e["p99"] >= e["p50"] > 0
    r = out["ratio.quadrotor_mpc_vs_casadi_ipopt"]
    assert r["cost_rel_diff"] < 0.01 and r["p50"] > 0
    o = bench_quadrotor_observer(n_steps=50)["quadrotor_observer.step"]
    assert o["unit"] == "us" and o["p50"] > 0
