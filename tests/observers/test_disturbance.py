"""HighGainObserver (6)/(7): convergence, Proposition 1's epsilon scaling, stability, flags."""

import numpy as np
import pytest

from cabletow.observers.disturbance import HighGainObserver, discretise
from cabletow.observers.disturbance import HighGainParams as _Params


def HighGainParams(k1=1.0, k2=2.0, epsilon=0.05, **kw):
    """The observer's parameters with the robots' default gains (the class declares none)."""
    return _Params(k1=k1, k2=k2, epsilon=epsilon, **kw)


def _run(params, tau_fn, f_fn, t_end=3.0, dt=0.002, sub=20):
    """Plant y' = f(t) + tau(t), integrated finely (sub-steps); observer sampled every dt."""
    dut = HighGainObserver(params)
    y = np.zeros(params.dim)
    t = 0.0
    dut.update(t, y, f_fn(t))
    ts, errs = [], []
    h = dt / sub
    for _ in range(int(round(t_end / dt))):
        f_held = f_fn(t)  # forces held over the interval (ZOH), as the shell supplies them
        for _ in range(sub):
            y = y + h * (f_held + tau_fn(t + 0.5 * h))
            t += h
        tau_hat, _, ok = dut.update(t, y, f_held)
        assert ok
        ts.append(t)
        errs.append(np.linalg.norm(tau_hat - tau_fn(t)))
    return np.array(ts), np.array(errs), dut


def test_constant_disturbance_converges():
    tau = np.array([0.5, -1.0, 2.0])
    ts, errs, dut = _run(HighGainParams(epsilon=0.05), lambda t: tau,
                         lambda t: np.array([np.sin(t), 0.0, -9.81]))
    assert errs[0] > 1.0
    assert errs[ts > 1.0].max() < 0.01 * np.linalg.norm(tau)


def test_error_bound_shrinks_with_epsilon():
    """(8): the steady error under a varying tau (M > 0) scales with epsilon."""
    tau_fn = lambda t: np.array([np.sin(2.0 * t), 0.5 * np.cos(3.0 * t), 1.0])
    f_fn = lambda t: np.zeros(3)
    steady = {}
    for eps in (0.1, 0.03, 0.01):
        ts, errs, _ = _run(HighGainParams(epsilon=eps), tau_fn, f_fn)
        steady[eps] = errs[ts > 1.5].max()
    assert steady[0.03] < 0.5 * steady[0.1]
    assert steady[0.01] < 0.5 * steady[0.03]


@pytest.mark.parametrize("eps", [1e-4, 1e-3, 0.5])
def test_exact_discretisation_is_stable_for_any_epsilon(eps):
    c = discretise(HighGainParams(epsilon=eps), 0.02)
    assert np.max(np.abs(np.linalg.eigvals(c[:, 0:2]))) < 1.0
    rng = np.random.default_rng(0)
    dut = HighGainObserver(HighGainParams(epsilon=eps, dim=1))
    for k in range(500):
        tau_hat, y_hat, ok = dut.update(0.02 * k, rng.normal(size=1), rng.normal(size=1))
        assert ok and np.all(np.isfinite(tau_hat))
    assert abs(tau_hat[0]) < 1e3 / min(eps, 1.0)


def test_disabled_holds_zero():
    _, _, dut = _run(HighGainParams(enabled=False), lambda t: np.ones(3), lambda t: np.zeros(3),
                     t_end=0.5)
    assert np.all(dut.tau_hat == 0.0)


def test_non_finite_and_stale_inputs_are_flagged_and_held():
    dut = HighGainObserver(HighGainParams(dim=2))
    dut.update(0.0, np.zeros(2), np.zeros(2))
    tau1, _, ok = dut.update(0.01, np.array([0.01, 0.0]), np.zeros(2))
    assert ok
    tau2, _, ok = dut.update(0.02, np.array([np.nan, 0.0]), np.zeros(2))
    assert not ok and np.array_equal(tau1, tau2)
    _, _, ok = dut.update(0.02, np.zeros(2), np.array([np.inf, 0.0]))
    assert not ok
    _, _, ok = dut.update(0.005, np.zeros(2), np.zeros(2))  # stamp going backwards
    assert not ok and dut.n_rejected == 3
    tau3, _, ok = dut.update(0.03, np.array([0.02, 0.0]), np.zeros(2))
    assert ok and np.all(np.isfinite(tau3))


def test_phi_hat_prior_removes_lag_of_a_ramp():
    """Remark 2: with phi_hat = d tau/dt known, a ramp disturbance is tracked without lag."""
    rate = np.array([2.0])
    tau_fn = lambda t: rate * t
    params = HighGainParams(epsilon=0.05, dim=1)
    dut_no = HighGainObserver(params)
    dut_phi = HighGainObserver(params)
    y, t, dt = np.zeros(1), 0.0, 0.002
    for d in (dut_no, dut_phi):
        d.update(0.0, y, np.zeros(1))
    for _ in range(1000):
        for _ in range(10):
            y = y + dt / 10 * tau_fn(t + dt / 20)
            t += dt / 10
        e_no, _, _ = dut_no.update(t, y, np.zeros(1))
        e_phi, _, _ = dut_phi.update(t, y, np.zeros(1), phi_hat=rate)
    assert abs(e_phi[0] - tau_fn(t)[0]) < 0.1 * abs(e_no[0] - tau_fn(t)[0])


def test_written_out_three_axis_step_matches_the_general_one():
    """phi = None on 3 axes takes the written-out step; an explicit phi = 0 the general loop."""
    rng = np.random.default_rng(4)
    a, b = HighGainObserver(HighGainParams()), HighGainObserver(HighGainParams())
    for k in range(300):
        y, f = rng.normal(size=3), rng.normal(size=3)
        t = 0.002 * k + 1e-5 * rng.random()
        ta, ya, oka = a.update(t, y, f)
        tb, yb, okb = b.update(t, y, f, phi_hat=np.zeros(3))
        assert oka and okb
        np.testing.assert_array_equal(ta, tb)
        np.testing.assert_array_equal(ya, yb)


def test_state_properties_are_copies_and_settable():
    dut = HighGainObserver(HighGainParams(dim=2))
    dut.update(0.0, np.array([1.0, 2.0]), np.zeros(2))
    y = dut.y_hat
    y[0] = 99.0                       # a copy: the state is unchanged
    assert dut.y_hat[0] == 1.0 and dut.y_prev[1] == 2.0
    dut.tau_hat = np.array([0.5, -0.5])
    np.testing.assert_array_equal(dut.tau_hat, [0.5, -0.5])
    with pytest.raises(ValueError):
        dut.y_hat = np.zeros(3)       # wrong dimension


def test_first_order_hold_follows_a_nominal_rate_that_varies_between_samples():
    """hold="foh": f_nominal sampled from a signal linear in time (a measured velocity) is
    integrated exactly, so a constant tau is recovered; the held (zoh) reading of the same
    samples is off by the ramp's half-interval lag."""
    tau, slope, dt = 0.7, 3.0, 0.01
    f = lambda t: slope * t
    y = lambda t: 0.5 * slope * t * t + tau * t          # y' = f(t) + tau
    errors = {}
    for hold in ("foh", "zoh"):
        dut = HighGainObserver(HighGainParams(epsilon=0.05, dim=1, hold=hold))
        for k in range(400):
            t = k * dt
            tau_hat, _, ok = dut.update(t, np.array([y(t)]), np.array([f(t)]))
            assert ok
        errors[hold] = abs(tau_hat[0] - tau)
    assert errors["foh"] < 1e-6
    assert errors["zoh"] == pytest.approx(0.5 * slope * dt, rel=0.05)


def test_tau_max_saturates_the_estimate_per_axis():
    dut = HighGainObserver(HighGainParams(epsilon=0.05, dim=2, tau_max=0.5))
    for k in range(300):
        t = 0.01 * k
        tau_hat, _, ok = dut.update(t, np.array([2.0 * t, -0.1 * t]), np.zeros(2))
        assert ok
    np.testing.assert_allclose(tau_hat, [0.5, -0.1], atol=1e-6)


@pytest.mark.parametrize("bad", [dict(hold="linear"), dict(tau_max=0.0)])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        HighGainParams(**bad)
