import numpy as np
import pytest

from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.quadrotor.mpc import QuadrotorMpc, QuadrotorMpcParams
from cabletow.quadrotor.observer import QuadrotorObserver
from cabletow.quadrotor.reference import formation_reference, hover_reference
from cabletow.types import Obstacle, PredictedTrajectory, QuadrotorState
from tests.quadrotor.quadrotor_sim_helpers import make_state, step_plant

N, DT = 20, 0.05


def _walker(t, v=np.array([0.4, 0.0, 0.0]), p0=np.array([0.0, 0.0, 0.3])):
    ts = t + DT * np.arange(N + 1)
    return PredictedTrajectory(t, DT, p0 + np.outer(ts, v), np.tile(v, (N + 1, 1)))


def closed_loop(T, ref_fn, p0, tau_2=np.zeros(3), observer=None, params=None, traj_fn=None, p_d=None,
                obstacles=()):
    dut = QuadrotorMpc(params)
    p, v, R = np.array(p0, float), np.zeros(3), np.eye(3)
    log, fails, u_prev = [], 0, GRAVITY_M_S2
    for i in range(int(round(T / 0.01))):
        t = i * 0.01
        s = make_state(t, p, v, R)
        est = observer.update(t, s, u_prev) if observer is not None else None
        traj = traj_fn(t) if traj_fn else None
        tau_ref = est.tau_2 if (est is not None and dut.params.use_tau_2) else None
        res = dut.solve(t, s, ref_fn(t, s, traj, tau_ref), est, traj, p_d, obstacles)
        if res.ok:
            u = res.u0
        else:
            fails += 1
            u, _ = dut.fallback(t, s)
        u_prev = u.thrust_accel
        log.append((t, p.copy(), v.copy(), traj, res))
        p, v, R = step_plant(p, v, R, u.thrust_accel, u.body_rates, 0.01, tau_2=tau_2)
    return p, log, fails, dut


def test_hover_from_offset():
    target = np.array([0.0, 0.0, 1.0])
    p, log, fails, _ = closed_loop(3.0, lambda t, s, tr, tau: hover_reference(t, DT, N, target),
                                   [0.6, -0.4, 0.6])
    assert fails == 0
    assert np.linalg.norm(p - target) < 0.05
    assert log[0][4].u0.thrust_accel > GRAVITY_M_S2  # climbs


def test_follows_moving_formation_with_cable_pull_and_observer():
    p_d = np.array([1.0, 0.0, -1.0])  # quadruped minus quadrotor: 1 m behind, 1.3 m high
    tau_2 = np.array([0.8, 0.0, -2.5])  # cable pulls forward and down [m/s^2]

    def ref_fn(t, s, traj, tau):
        return formation_reference(traj, p_d, t, DT, N, s, tau_2=tau)[0]

    errs = {}
    for name, obs in (("with_observer", QuadrotorObserver()), ("without", None)):
        p, log, fails, _ = closed_loop(5.0, ref_fn, [-1.0, 0.2, 1.0], tau_2=tau_2, observer=obs,
                                       traj_fn=_walker, p_d=p_d)
        assert fails == 0
        e = [np.linalg.norm(tr.at(t)[0] - pp - p_d) for t, pp, _, tr, _ in log if t > 3.0]
        errs[name] = max(e)
    assert errs["with_observer"] < 0.05
    assert errs["without"] > 2 * errs["with_observer"]


def test_respects_input_bounds_and_separation_on_random_instances():
    rng = np.random.default_rng(3)
    model = QuadrotorModel()
    dut = QuadrotorMpc(QuadrotorMpcParams(separation_r1_m=0.8))
    lo = np.r_[model.min_thrust_accel_m_s2, -np.array(model.max_body_rate_rad_s)]
    hi = np.r_[model.max_thrust_accel_m_s2, np.array(model.max_body_rate_rad_s)]
    for i in range(15):
        dut.reset()
        t = float(i)
        traj = _walker(t, v=rng.uniform(-0.5, 0.5, 3) * [1, 1, 0])
        q0 = traj.p_world[0]
        direction = rng.normal(size=3)
        direction[2] = abs(direction[2])
        p0 = q0 + 1.5 * direction / np.linalg.norm(direction)
        v0 = rng.uniform(-1, 1, 3)
        s = QuadrotorState(t, p0, v0, np.array([1.0, 0, 0, 0]))
        # reference and formation target right on top of the quadruped: separation must bind
        ref = hover_reference(t, DT, N, q0)
        res = dut.solve(t, s, ref, None, traj, np.zeros(3), [])
        assert res.ok, res.status
        assert np.all(res.inputs >= lo - 1e-3) and np.all(res.inputs <= hi + 1e-3)
        assert np.any(np.abs(res.inputs - lo) < 1e-3) or np.any(np.abs(res.inputs - hi) < 1e-3)
        pq = np.array([traj.at(t + DT * k)[0] for k in range(N + 1)])
        dist = np.linalg.norm(res.predicted.p_world - pq, axis=1)[1:]
        # the aggressive target cannot be reached without violating r_1 -> the half-space binds
        lin = dut.last_problem
        margin = np.einsum("ij,ij->i", lin.sep_n, res.predicted.p_world[1:] - pq[1:])
        assert margin.min() < 0.8 + 0.01
        assert dist.min() >= 0.8 - res.max_slack_m - 1e-3
        assert res.max_slack_m < 0.05


def test_obstacle_avoidance_closed_loop():
    obs = [Obstacle(np.array([1.0, 0.05, 0.0]), 0.3)]
    prm = QuadrotorMpcParams(obstacle_r2_m=0.3)
    target = np.array([2.0, 0.0, 1.0])

    def ref_fn(t, s, tr, tau):
        return hover_reference(t, DT, N, target)

    p, log, fails, _ = closed_loop(5.0, ref_fn, [0.0, 0.0, 1.0], obstacles=obs, params=prm)
    assert fails == 0
    d = [np.linalg.norm((pp - obs[0].center_world)[:2]) for _, pp, _, _, _ in log]
    assert min(d) > 0.6 - 0.05
    assert np.linalg.norm(p - target) < 0.1


def test_nan_state_fails_without_calling_osqp():
    dut = QuadrotorMpc()
    ref = hover_reference(0.0, DT, N, np.array([0, 0, 1.0]))
    good = QuadrotorState(0.0, np.array([0, 0, 0.9]), np.zeros(3), np.array([1.0, 0, 0, 0]))
    assert dut.solve(0.0, good, ref).ok

    class Spy:
        def __init__(self, inner):
            self.inner, self.calls = inner, 0

        def update(self, **kw):
            self.calls += 1
            return self.inner.update(**kw)

        def warm_start(self, **kw):
            return self.inner.warm_start(**kw)

        def solve(self):
            self.calls += 1
            return self.inner.solve()

    spy = Spy(dut._solver)
    dut._solver = spy
    bad = QuadrotorState(0.01, np.array([np.nan, 0, 0.9]), np.zeros(3), np.array([1.0, 0, 0, 0]))
    res = dut.solve(0.01, bad, ref)
    assert not res.ok and res.status.startswith("invalid_input")
    assert spy.calls == 0
    assert np.isfinite(res.u0.thrust_accel) and np.all(np.isfinite(res.u0.body_rates))
    nan_ref = hover_reference(0.0, DT, N, np.array([0, 0, np.nan]))
    assert dut.solve(0.01, good, nan_ref).status == "invalid_input:reference"
    assert spy.calls == 0
    # the fallback chain: shifted previous, then hover once it is too old
    u, kind = dut.fallback(0.12, bad)
    assert kind == "shifted" and np.isfinite(u.thrust_accel)
    u, kind = dut.fallback(5.0, bad)
    assert kind == "hover" and u.thrust_accel == pytest.approx(GRAVITY_M_S2)


def test_max_iter_and_inconsistent_bounds_fail():
    ref = hover_reference(0.0, DT, N, np.array([0, 0, 1.0]))
    s = QuadrotorState(0.0, np.array([0.5, 0, 0.5]), np.zeros(3), np.array([1.0, 0, 0, 0]))
    dut = QuadrotorMpc(QuadrotorMpcParams(osqp_max_iter=1, accept_inaccurate=False))
    res = dut.solve(0.0, s, ref)
    assert not res.ok and "max" in res.status.lower()
    assert dut.shifted_previous(0.0) is None
    # l > u (min thrust above max thrust: 4 x 0.5 N on 1.8 kg is 1.1 m/s^2) is caught before OSQP sees it
    bad_model = QuadrotorModel(rotor_max_thrust_n=0.5)
    dut = QuadrotorMpc(QuadrotorMpcParams(model=bad_model))
    res = dut.solve(0.0, s, ref)
    assert not res.ok and res.status == "invalid_input:qp_data" and dut._solver is None


def test_hover_command_levels():
    dut = QuadrotorMpc()
    ang = 0.3
    s = QuadrotorState(0.0, np.zeros(3), np.zeros(3), np.array([np.cos(ang / 2), np.sin(ang / 2), 0, 0]))
    u = dut.hover_command(0.0, s)
    assert u.body_rates[0] < 0 and u.thrust_accel > GRAVITY_M_S2


@pytest.mark.parametrize("traj_dt", [0.05, 0.03])
def test_formation_target_is_the_quadruped_trajectory_at_the_knot_times(traj_dt):
    """(10a)'s formation target and (10c)'s trajectory are the quadruped's predicted positions
    at t0 + k dt, also when its trajectory has another step than the MPC (the quadruped's
    MPC runs at 0.03 s; that path once sampled it at k dt from time zero, and the quadrotor
    trailed its formation point by 46 mm)."""
    from cabletow.quadrotor.reference import sample_positions

    prm = QuadrotorMpcParams()
    mpc = QuadrotorMpc(prm)
    N, dt = prm.horizon_n, prm.dt_s
    t = 7.31
    ts = t - 0.01 + traj_dt * np.arange(40)
    v = np.array([0.3, 0.05, 0.0])
    traj = PredictedTrajectory(t - 0.01, traj_dt, np.array([1.0, 0.0, 0.3]) + np.outer(ts - ts[0], v),
                               np.tile(v, (40, 1)))
    p_d = np.array([1.5, 0.0, -1.45])
    state = make_state(t, [-0.5, 0.0, 1.75], [0.3, 0.0, 0.0], np.eye(3))
    ref, _ = formation_reference(traj, p_d, t, dt, N, state)
    lin = mpc.linearise(state, ref, None, traj, p_d, [])
    expected = sample_positions(traj, ref.t0 + dt * np.arange(N + 1))
    np.testing.assert_allclose(lin.form_target, expected[:N] - p_d, atol=1e-9)
