"""The quadruped stack alone in the MuJoCo sim plant (issue 4): stand, trot in place, tow 4 m,
recover from pushes, cross blocks. In-process lockstep (``ClosedLoop``): deterministic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cabletow import nodes
from cabletow.sim import scenarios as S
from cabletow.sim.closed_loop import ClosedLoop

pytestmark = pytest.mark.parallel  # in-process (memq://, ephemeral ports): runs beside the rest

KEEP = ("GROUND_TRUTH", "QUADRUPED_PLAN")
QUADRUPED_ONLY = {"mission": {"formation_timeout_s": 0.5}}
"""No quadrotor: tow without waiting for the formation."""


def run(scenario: S.Scenario, seconds: float, mpc_params: dict | None = None) -> ClosedLoop:
    stack = [nodes.build("quadruped_estimator"), nodes.build("quadruped_observer"),
             nodes.build("quadruped_mpc", mpc_params or QUADRUPED_ONLY), nodes.build("quadruped_wbc")]
    cl = ClosedLoop(scenario, stack, keep=KEEP)
    try:
        cl.run(seconds)
    finally:
        cl.close()
    return cl


def body(gt, name: str):
    return next(b for b in gt.bodies if b.name == name)


def tilt_deg(quat) -> float:
    w, x, y, z = quat
    zz = 1.0 - 2.0 * (x * x + y * y)  # world-z component of the body z axis
    return math.degrees(math.acos(max(-1.0, min(1.0, zz))))


def track_errors(cl: ClosedLoop) -> np.ndarray:
    """x-y distance of the true CoM from the plan's p_ref, while the reference moves."""
    truth = {g.utime: np.array(body(g, "quadruped_com").p) for g in cl.log["GROUND_TRUTH"]}
    plans = cl.log["QUADRUPED_PLAN"]
    errs = []
    for prev, plan in zip(plans, plans[1:]):
        moving = np.linalg.norm(np.subtract(plan.p_ref[:2], prev.p_ref[:2])) > 1e-3
        com = truth.get(plan.t0_utime // 10_000 * 10_000)
        if moving and com is not None:
            errs.append(np.linalg.norm(com[:2] - np.array(plan.p_ref[:2])))
    return np.array(errs)


def assert_upright(cl: ClosedLoop, max_tilt: float) -> float:
    tilts = [tilt_deg(body(g, "quadruped").quat) for g in cl.log["GROUND_TRUTH"]]
    assert not any(g.quadruped_fell for g in cl.log["GROUND_TRUTH"])
    assert max(tilts) <= max_tilt, f"max tilt {max(tilts):.1f} deg"
    return max(tilts)


def test_stands():
    cl = run(S.scenario("indoor"), 2.0, {"mission": {"formation_timeout_s": 100.0}})
    com = np.array([body(g, "quadruped_com").p for g in cl.log["GROUND_TRUTH"]])
    assert np.all(np.abs(com[-50:, 2] - 0.277) < 0.02)
    assert np.linalg.norm(com[-1, :2] - com[0, :2]) < 0.03
    assert_upright(cl, 3.0)
    assert {p.source for p in cl.log["QUADRUPED_PLAN"]} == {0}


def test_trots_in_place():
    cl = run(S.scenario("indoor"), 2.5, {"gait": "trot", "mission": {"formation_timeout_s": 100.0}})
    contacts = np.array([g.foot_contact for g in cl.log["GROUND_TRUTH"][100:]])
    # Diagonal pairs alternate: each foot spends a good share of the time in the air.
    assert np.all(contacts.mean(axis=0) < 0.85) and np.all(contacts.mean(axis=0) > 0.3)
    com = np.array([body(g, "quadruped_com").p for g in cl.log["GROUND_TRUTH"]])
    assert np.linalg.norm(com[-1, :2] - com[0, :2]) < 0.10
    assert_upright(cl, 8.0)


@pytest.mark.slow
def test_walks_4m_towing_the_payload():
    sc = S.scenario("indoor")
    cl = run(sc, 17.0)
    errs = track_errors(cl)
    rms = float(np.sqrt(np.mean(errs ** 2)))
    payload = np.array(body(cl.log["GROUND_TRUTH"][-1], "payload").p)
    moved = payload[0] - S.payload_start_xy(sc)[0]
    tension = max(c.tension for g in cl.log["GROUND_TRUTH"] for c in g.cables if c.robot == "quadruped")
    tilt = assert_upright(cl, 3.2)  # measured 1.6 deg (2026-12-18)
    print(f"\ntow 4 m: track RMS {rms:.3f} m over {len(errs)} plans, payload moved {moved:.2f} m, "
          f"max cable tension {tension:.1f} N, max tilt {tilt:.1f} deg")
    assert len(errs) > 300
    assert rms <= 0.04  # measured 0.018 m
    assert moved > 3.6 and abs(payload[0] - sc.goal.x) < 0.3
    assert tension > 5.0  # the payload really was towed


@pytest.mark.slow
def test_recovers_from_lateral_pushes_while_walking():
    sc = S.apply_overrides(S.scenario("push"), {"push.times": "5.0,8.0"})
    cl = run(sc, 11.0)
    pushes = [g for g in cl.log["GROUND_TRUTH"] if np.linalg.norm(g.push_force) > 1.0]
    assert pushes and max(np.linalg.norm(g.push_force) for g in pushes) == pytest.approx(40.0, rel=0.01)
    tilt = assert_upright(cl, 5.0)  # measured 2.3 deg
    errs = track_errors(cl)
    late = errs[-30:]  # 0.9 s after the second push ended, back on the path
    print(f"\npush: max tilt {tilt:.1f} deg, max track error {errs.max():.3f} m, final {late.max():.3f} m")
    assert errs.max() < 0.17 and late.max() < 0.05  # measured 0.084 m and 0.023 m


@pytest.mark.slow
def test_crosses_4cm_blocks():
    sc = S.apply_overrides(S.scenario("terrain"), {"cable.quadruped.length": "8.0"})  # payload left behind
    cl = run(sc, 12.0)
    tilt = assert_upright(cl, 3.0)  # measured 1.3 deg
    com = np.array(body(cl.log["GROUND_TRUTH"][-1], "quadruped_com").p)
    blocks_x = 0.5  # the block field starts ahead of the robot (see world.py)
    print(f"\nterrain: CoM x {com[0]:.2f} m, max tilt {tilt:.1f} deg")
    assert com[0] > blocks_x + 2.0
