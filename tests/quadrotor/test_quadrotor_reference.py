import numpy as np

from cabletow.math.so3 import Log, yaw_rotation
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.quadrotor.reference import (
    flat_reference,
    formation_reference,
    goto_reference,
    hover_reference,
    sample_positions,
)
from cabletow.types import PredictedTrajectory, QuadrotorState
from tests.quadrotor.quadrotor_sim_helpers import step_plant

E3 = np.array([0.0, 0.0, 1.0])


def _state(p=(0.0, 0.0, 1.0), t=0.0):
    return QuadrotorState(t, np.array(p, float), np.zeros(3), np.array([1.0, 0, 0, 0]))


def test_hover_reference():
    ref = hover_reference(1.0, 0.05, 20, np.array([1.0, 2.0, 3.0]), yaw_rad=0.7)
    assert np.allclose(ref.thrust_accel, GRAVITY_M_S2)
    assert np.allclose(ref.R, yaw_rotation(0.7))
    assert np.allclose(ref.omega, 0.0)
    assert ref.horizon == 20 and ref.p.shape == (21, 3)


def test_tau_2_compensation():
    tau = np.array([1.0, -2.0, -3.0])
    ref = hover_reference(0.0, 0.05, 5, np.zeros(3), tau_2=tau)
    for k in range(6):
        # (2b) at rest: 0 = -g e3 + a R e3 + tau_2
        assert np.allclose(-GRAVITY_M_S2 * E3 + ref.thrust_accel[k] * ref.R[k][:, 2] + tau, 0.0)


def _circle(N=40, dt=0.05, w=1.2, r=1.0):
    ts = dt * np.arange(N + 1)
    p = np.column_stack([r * np.cos(w * ts), r * np.sin(w * ts), 1 + 0.2 * np.sin(w * ts)])
    v = np.column_stack([-r * w * np.sin(w * ts), r * w * np.cos(w * ts), 0.2 * w * np.cos(w * ts)])
    a = np.column_stack([-r * w**2 * np.cos(w * ts), -r * w**2 * np.sin(w * ts), -0.2 * w**2 * np.sin(w * ts)])
    j = np.column_stack([r * w**3 * np.sin(w * ts), -r * w**3 * np.cos(w * ts), -0.2 * w**3 * np.cos(w * ts)])
    return ts, p, v, a, j


def test_flat_reference_is_dynamically_consistent():
    """Open-loop playback of (a^qd, omega^qd) through (2) reproduces the position reference."""
    ts, p, v, a, j = _circle()
    ref = flat_reference(0.0, 0.05, p, v, a, j, yaw_rad=0.0)
    for k in range(ref.horizon + 1):
        assert np.allclose(ref.thrust_accel[k] * ref.R[k][:, 2], a[k] + GRAVITY_M_S2 * E3)
        assert np.allclose(ref.R[k].T @ ref.R[k], np.eye(3))
    # integrate at 1 kHz with inputs interpolated between knots
    pp, vv, RR = p[0].copy(), v[0].copy(), ref.R[0].copy()
    h = 0.001
    for i in range(int(ts[-1] / h)):
        s = i * h / 0.05
        k = min(int(s), ref.horizon - 1)
        f = s - k
        acmd = (1 - f) * ref.thrust_accel[k] + f * ref.thrust_accel[k + 1]
        wcmd = (1 - f) * ref.omega[k] + f * ref.omega[k + 1]
        pp, vv, RR = step_plant(pp, vv, RR, acmd, wcmd, h, substeps=1)
    assert np.linalg.norm(pp - p[-1]) < 0.03
    # analytic body rates agree with finite differences of R^qd
    ref_fd = flat_reference(0.0, 0.05, p, v, a, None)
    mid = [Log(ref.R[k].T @ ref.R[k + 1]) / 0.05 for k in range(ref.horizon)]
    assert np.allclose(ref_fd.omega[:-1], mid)
    assert np.allclose(0.5 * (ref.omega[:-1] + ref.omega[1:]), ref_fd.omega[:-1], atol=0.01)


def test_formation_reference_follows_quadruped():
    N, dt = 20, 0.05
    vq = np.array([0.4, 0.1, 0.0])
    ts = 10.0 + dt * np.arange(N + 1)
    traj = PredictedTrajectory(10.0, dt, np.array([0, 0, 0.3]) + np.outer(ts - 10.0, vq), np.tile(vq, (N + 1, 1)))
    p_d = np.array([1.0, 0.0, -1.0])  # quadruped minus quadrotor
    ref, used = formation_reference(traj, p_d, 10.02, dt, N, _state())
    assert used
    expect = sample_positions(traj, 10.02 + dt * np.arange(N + 1)) - p_d
    assert np.allclose(ref.p, expect, atol=1e-9)
    assert np.allclose(ref.v, vq, atol=1e-9)
    assert np.allclose(ref.a, 0.0, atol=1e-8)
    for t in (9.0, 10.3, 11.5, 14.0):  # vectorised sampling == PredictedTrajectory.at
        assert np.allclose(sample_positions(traj, np.array([t]))[0], traj.at(t)[0])


def test_formation_reference_missing_or_stale_hovers():
    N, dt = 10, 0.05
    st = _state((1.0, 2.0, 1.5), t=5.0)
    ref, used = formation_reference(None, np.zeros(3), 5.0, dt, N, st)
    assert not used and np.allclose(ref.p, [1.0, 2.0, 1.5]) and np.allclose(ref.v, 0)
    hold = np.array([0.0, 0.0, 1.0])
    stale = PredictedTrajectory(1.0, dt, np.zeros((N + 1, 3)), np.ones((N + 1, 3)))
    ref, used = formation_reference(stale, np.zeros(3), 5.0, dt, N, st, fallback_position=hold)
    assert not used and np.allclose(ref.p, hold)
    nan = PredictedTrajectory(5.0, dt, np.full((N + 1, 3), np.nan), np.zeros((N + 1, 3)))
    ref, used = formation_reference(nan, np.zeros(3), 5.0, dt, N, st)
    assert not used and ref.is_finite()


def test_goto_reference_ramps_and_holds():
    ref = goto_reference(0.0, 0.1, 30, np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.0, 0.5)
    assert np.isclose(ref.p[10, 2], 0.5) and np.isclose(ref.v[10, 2], 0.5)
    assert np.isclose(ref.p[-1, 2], 1.0) and np.allclose(ref.v[-1], 0.0)
