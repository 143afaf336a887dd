import numpy as np
import pytest

from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.quadrotor.observer import QuadrotorObserver, QuadrotorObserverParams
from cabletow.types import QuadrotorState

Q_LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def run(dut, tau_2_fn, tau_1_fn=lambda t: np.zeros(3), T=6.0, rate_hz=200.0, substeps=20):
    """Hover thrust g, level attitude, true dynamics p' = v + tau_1, v' = tau_2 (exact-ish)."""
    dt = 1.0 / rate_hz
    p, v = np.array([0.0, 0.0, 1.0]), np.zeros(3)
    out = []
    for i in range(int(round(T * rate_hz)) + 1):
        t = i * dt
        est = dut.update(t, QuadrotorState(t, p.copy(), v.copy(), Q_LEVEL), GRAVITY_M_S2)
        out.append((t, est, tau_1_fn(t), tau_2_fn(t)))
        h = dt / substeps
        for j in range(substeps):
            s = t + j * h
            v_new = v + tau_2_fn(s + h / 2) * h
            p = p + (0.5 * (v + v_new) + tau_1_fn(s + h / 2)) * h
            v = v_new
    return out


def test_constant_disturbances_converge():
    tau2 = np.array([0.8, -0.5, -2.0])
    tau1 = np.array([0.05, 0.0, -0.02])
    out = run(QuadrotorObserver(), lambda t: tau2, lambda t: tau1)
    t, est, _, _ = out[-1]
    assert est.valid
    assert np.allclose(est.tau_2, tau2, atol=1e-3)
    assert np.allclose(est.tau_1, tau1, atol=1e-3)
    # not instantaneous: early estimate is still far
    assert np.linalg.norm(out[5][1].tau_2 - tau2) > 0.5


@pytest.mark.parametrize("rate_hz", [20.0, 100.0, 1000.0])
def test_rate_independent(rate_hz):
    tau2 = np.array([0.0, 1.0, -1.0])
    out = run(QuadrotorObserver(), lambda t: tau2, T=4.0, rate_hz=rate_hz, substeps=5)
    assert np.allclose(out[-1][1].tau_2, tau2, atol=2e-3)


def _steady_error(eps):
    f = lambda t: np.array([1.0, 0.0, 0.5]) * np.sin(0.8 * t)
    out = run(QuadrotorObserver(QuadrotorObserverParams(epsilon=eps)), f, T=10.0)
    return max(np.linalg.norm(e.tau_2 - tr) for t, e, _, tr in out if t > 5.0)


def test_slowly_varying_tracked_and_bound_shrinks_with_epsilon():
    e = [_steady_error(eps) for eps in (0.2, 0.1, 0.05)]
    assert e[0] < 0.4  # tracks (amplitude ~1.1)
    assert e[1] < 0.7 * e[0] and e[2] < 0.7 * e[1]  # (8a): bound ~ eps


def test_disabled_holds_zero():
    out = run(QuadrotorObserver(QuadrotorObserverParams(enabled=False)), lambda t: np.ones(3), T=1.0)
    for _, est, _, _ in out:
        assert np.all(est.tau_1 == 0) and np.all(est.tau_2 == 0)


def test_thrust_and_attitude_enter_nominal_model():
    # Tilted, thrusting, no disturbance: estimate must stay ~0 (nominal -g e3 + a R e3 is right).
    dut = QuadrotorObserver()
    ang = 0.3
    q = np.array([np.cos(ang / 2), np.sin(ang / 2), 0, 0])  # roll
    a = 11.0
    acc = -GRAVITY_M_S2 * np.array([0, 0, 1.0]) + a * np.array([0, -np.sin(ang), np.cos(ang)])
    for i in range(400):
        t = i * 0.01
        est = dut.update(t, QuadrotorState(t, 0.5 * acc * t * t, acc * t, q), a)
    assert np.allclose(est.tau_2, 0.0, atol=1e-6)
    assert np.allclose(est.tau_1, 0.0, atol=1e-6)


def test_rejects_nonfinite_and_bad_stamps():
    dut = QuadrotorObserver()
    tau2 = np.array([0.0, 0.0, -1.0])
    out = run(dut, lambda t: tau2, T=3.0)
    good = out[-1][1]
    t = out[-1][0]
    bad = dut.update(t + 0.005, QuadrotorState(t + 0.005, np.array([np.nan, 0, 0]), np.zeros(3), Q_LEVEL), 9.81)
    assert not bad.valid and np.array_equal(bad.tau_2, good.tau_2)
    bad = dut.update(t + 0.005, QuadrotorState(t, np.zeros(3), np.zeros(3), Q_LEVEL), float("inf"))
    assert not bad.valid
    dup = dut.update(t, QuadrotorState(t, np.zeros(3), np.zeros(3), Q_LEVEL), 9.81)  # same stamp
    assert not dup.valid and np.array_equal(dup.tau_2, good.tau_2)
    assert dut.rejected_count == 3
    assert np.all(np.isfinite(dup.tau_2))


def test_params_bounds():
    with pytest.raises(ValueError):
        QuadrotorObserverParams(epsilon=0.0)
    with pytest.raises(ValueError):
        QuadrotorObserverParams(alpha_1=-1.0)
