"""The block-structured discretise() equals the dense 9x9 series of exp(A dt) it replaces."""

import numpy as np
import pytest

from cabletow.math.so3 import Exp_batch, hat
from cabletow.quadrotor.mpc import NU, NX, QuadrotorMpc, discretise
from cabletow.quadrotor.mpc_casadi import _instances
from cabletow.quadrotor.reference import flat_reference

DT, N = 0.05, 20


def _dense_series(ref, tau_1, tau_2_term, order):
    """The original dense form: Ad = sum (Ac dt)^i / i!, Gamma = sum Ac^i dt^(i+1) / (i+1)!."""
    n, dt = ref.horizon, ref.dt
    R, a, w = ref.R[:n], ref.thrust_accel[:n], ref.omega[:n]
    Ac = np.zeros((n, NX, NX))
    Ac[:, 0:3, 3:6] = np.eye(3)
    Ac[:, 3:6, 6:9] = -a[:, None, None] * (R @ hat(np.array([0.0, 0.0, 1.0])))
    Ac[:, 6:9, 6:9] = -np.stack([hat(x) for x in w])
    Bc = np.zeros((n, NX, NU))
    Bc[:, 3:6, 0] = R[:, :, 2]
    Bc[:, 6:9, 1:4] = np.eye(3)
    cc = np.zeros((n, NX))
    cc[:, 0:3] = ref.v[:n] + tau_1
    cc[:, 3:6] = tau_2_term
    Ad = np.tile(np.eye(NX), (n, 1, 1))
    Gam = np.tile(np.eye(NX) * dt, (n, 1, 1))
    term = np.tile(np.eye(NX), (n, 1, 1))
    fact = 1.0
    for i in range(1, order + 1):
        term = term @ Ac
        fact *= i
        Ad = Ad + term * dt**i / fact
        if i < order:
            Gam = Gam + term * dt ** (i + 1) / (fact * (i + 1))
    Ad[:, 6:9, 6:9] = Exp_batch(-w * dt)
    Bd = Gam @ Bc
    cd = np.einsum("nij,nj->ni", Gam, cc)
    if order >= 2:
        cd[:, 0:3] += 0.5 * dt * dt * ref.a[:n]
    return Ad, Bd, cd


def _refs():
    gen = QuadrotorMpc()
    out = [inst[2] for i, inst in enumerate(_instances(gen, 30)) if i % 7 == 0]
    ts = DT * np.arange(N + 1)
    w = 1.5
    p = np.column_stack([np.cos(w * ts), np.sin(w * ts), 1.0 + 0.2 * ts])
    v = np.column_stack([-w * np.sin(w * ts), w * np.cos(w * ts), 0.2 + 0 * ts])
    a = np.column_stack([-w * w * np.cos(w * ts), -w * w * np.sin(w * ts), 0 * ts])
    j = np.column_stack([w**3 * np.sin(w * ts), -w**3 * np.cos(w * ts), 0 * ts])
    out.append(flat_reference(0.0, DT, p, v, a, j, yaw_rad=0.3))
    return out


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_block_form_matches_dense_series(order):
    rng = np.random.default_rng(order)
    for ref in _refs():
        t1, t2 = rng.normal(size=3), rng.normal(size=3)
        got = discretise(ref, t1, t2, order)
        want = _dense_series(ref, t1, t2, order)
        for g, w_ in zip(got, want):
            assert g.shape == w_.shape
            np.testing.assert_allclose(g, w_, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_entries_outside_the_qp_pattern_are_zero(order):
    """The QP's sparsity pattern leaves out the entries of Ad, Bd that are structurally zero."""
    from cabletow.quadrotor.mpc import AD_PATTERN, BD_PATTERN

    rng = np.random.default_rng(10 + order)
    for ref in _refs():
        Ad, Bd, _ = discretise(ref, rng.normal(size=3), rng.normal(size=3), order)
        assert np.all(Ad[:, ~AD_PATTERN] == 0.0) and np.all(Bd[:, ~BD_PATTERN] == 0.0)


@pytest.mark.parametrize("with_others", [True, False])
def test_qp_matrix_equals_dense_assembly(with_others):
    """Constraint matrix and bounds from the index maps equal the stacked dense (10b)-(10d)
    rows, x_0 = x_init condensed out; without a quadruped trajectory or obstacles their rows
    are left out."""
    dut = QuadrotorMpc()
    for i, (t, s, ref, traj, p_d, obs) in enumerate(_instances(QuadrotorMpc(), 25)):
        if i in (0, 24):
            if not with_others:
                traj, obs = None, []
            assert dut.solve(t, s, ref, None, traj, p_d, obs).ok
            lin = dut.last_problem
            A, lo, hi = dut.qp_matrices(lin)
            A = A.toarray()
            n = dut.N
            n_sep = n if with_others else 0
            m = len(obs)
            assert lin.separation == with_others and lin.n_obstacles == m
            iu0 = NX * n
            is0 = iu0 + NU * n
            assert A.shape == (NX * n + NU * n + 2 * (n_sep + n * m), is0 + n_sep + n * m)
            want = np.zeros_like(A)
            want_b = np.zeros(A.shape[0])
            for k in range(n):                       # Ad_k x_k + Bd_k du_k - x_{k+1} = -cd_k
                r = NX * k
                want[r:r + NX, NX * k:NX * (k + 1)] = -np.eye(NX)
                if k > 0:
                    want[r:r + NX, NX * (k - 1):NX * k] = lin.Ad[k]
                want[r:r + NX, iu0 + NU * k:iu0 + NU * (k + 1)] = lin.Bd[k]
                want_b[r:r + NX] = -lin.cd[k] - (lin.Ad[0] @ lin.x_init if k == 0 else 0.0)
            r = NX * n
            want[r:r + NU * n, iu0:is0] = np.eye(NU * n)
            np.testing.assert_array_equal(lo[r:r + NU * n], lin.du_lo.ravel())
            np.testing.assert_array_equal(hi[r:r + NU * n], lin.du_hi.ravel())
            r += NU * n
            for k in range(n_sep):
                want[r + k, NX * k:NX * k + 3] = lin.sep_n[k]
                want[r + k, is0 + k] = 1.0
            np.testing.assert_array_equal(lo[r:r + n_sep], lin.sep_rhs[:n_sep])
            r += n_sep
            for k in range(n):
                for j in range(m):
                    rr = r + k * m + j
                    want[rr, NX * k:NX * k + 3] = lin.obs_n[k, j]
                    want[rr, is0 + n_sep + k * m + j] = 1.0
            np.testing.assert_array_equal(lo[r:r + n * m], lin.obs_rhs[:, :m].ravel())
            r += n * m
            want[r:, is0:] = np.eye(n_sep + n * m)
            np.testing.assert_array_equal(A, want)
            np.testing.assert_allclose(lo[:NX * n], want_b[:NX * n], rtol=0, atol=1e-15)
            np.testing.assert_array_equal(hi[:NX * n], lo[:NX * n])
