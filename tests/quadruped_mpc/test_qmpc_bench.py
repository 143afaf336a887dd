"""The CasADi/IPOPT reference solves the same QP to the same optimum (no timing asserted)."""

import numpy as np

from cabletow.quadruped.mpc_casadi import bench_quadruped_mpc


def test_bench_reports_and_reference_agrees():
    out = bench_quadruped_mpc(n_solves=40, n_reference=3)
    solve = out["quadruped_mpc.solve"]
    ratio = out["ratio.quadruped_mpc_vs_casadi_ipopt"]
    for entry in (solve, ratio):
        assert {"p50", "p99", "unit", "N", "dt_s", "n_constraints"} <= set(entry)
        assert np.isfinite(entry["p50"]) and entry["p99"] >= entry["p50"] > 0
    assert ratio["samples"] == 3
    assert ratio["cost_rel_diff"] <= 0.01
