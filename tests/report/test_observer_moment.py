"""The quadruped observer's moment figures: the true moment about the CoM of a known geometry, the
sim's attachment points the truth assumes, the five keys on a log whose answer is known, and on
a real run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cabletow import msgs
from cabletow import summary as S
from cabletow.models import a1
from cabletow.observers import figures as F
from cabletow.quadruped.centroidal import CentroidalModel
from cabletow.runtime import wire
from cabletow.sim import world as W
from cabletow.summary import observers as O
from tests.replay.golden import DATA
from tests.report import synth

KEYS = ("observer.quadruped_moment_rms_error_nm", "observer.quadruped_moment_rms_nm",
        "observer.quadruped_moment_relative_error", "observer.quadruped_moment_implementation_error",
        "observer.quadruped_moment_bias_nm")


def test_the_moment_of_a_known_geometry_in_body_axes() -> None:
    # trunk at (1, 2, 0.3) yawed 90 deg (body x = world y), CoM at (1, 2.01, 0.27); the tow site
    # (-0.1335, 0, 0.057) is then at world offset (0, -0.1335, 0.057): r = (0, -0.1435, 0.087)
    yaw = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    force = [-20.0, 0.0, 5.0]
    m = O.moment_about_com_body(np.array([[1.0, 2.0, 0.3], [0.0, 0.0, 0.3]]), np.array([yaw, [1.0, 0, 0, 0]]),
                                np.array([[1.0, 2.01, 0.27], [0.0, 0.0, 0.27]]), np.array([force, force]),
                                np.array(a1.TOW_SITE_TRUNK_M))
    # r x F in world = (-0.1435*5, 0.087*-20, -(-0.1435)*(-20)) = (-0.7175, -1.74, -2.87); body = (y, -x, z)
    assert m[0] == pytest.approx([-1.74, 0.7175, -2.87], abs=1e-12)
    # upright, r = (-0.1335, 0, 0.087): (0, 0.087*-20 - (-0.1335)*5, 0) = (0, -1.0725, 0)
    assert m[1] == pytest.approx([0.0, -1.0725, 0.0], abs=1e-12)


def test_the_truth_applies_the_forces_where_the_sim_does() -> None:
    m = W.build_spec(W.WorldParams()).compile()
    trunk, site = m.body(W.TRUNK_BODY).id, m.site(W.SITE_QUADRUPED_TOW).id
    # GROUND_TRUTH's "quadruped" pose is the root freejoint's (base link), the trunk's frame
    assert m.body_parentid[trunk] == m.body(W.ROOT_BODY).id
    assert np.allclose(m.body_pos[trunk], 0.0) and np.allclose(m.body_quat[trunk], [1, 0, 0, 0])
    assert m.site_bodyid[site] == trunk and np.allclose(m.site_pos[site], a1.TOW_SITE_TRUNK_M)
    # a push (xfrc_applied) acts at the trunk body's own CoM
    inertia, trunk_com = O.stand_inertia_and_trunk_com()
    assert trunk_com == pytest.approx(m.body_ipos[trunk], abs=1e-5)
    assert inertia == pytest.approx(CentroidalModel().inertia_body, abs=1e-12)


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    """synth's log with tau_1 = I^-1 (M + (0.1, 0.2, 0.2)) on the ground-truth grid (junk between),
    M the cable's moment, and the quadruped observer's (6b)/(7b) gains unlike its (6c)/(7c) ones."""
    inertia_inv = np.linalg.inv(O.stand_inertia_and_trunk_com()[0])
    offset = np.array([0.1, 0.2, 0.2])
    evs = []
    for utime, ch, data in synth.events():
        if ch == "QUADRUPED_OBSERVER":
            o = wire.decode(data, msgs.quadruped_observer_t)
            t = utime * 1e-6
            if utime % 10000 == 0:
                gt = synth.ground_truth(t, 0)
                body = {b.name: b for b in gt.bodies}
                rot = np.array(_rot(body["quadruped"].quat))
                r = np.array(body["quadruped"].p) + rot @ a1.TOW_SITE_TRUNK_M - np.array(body["quadruped_com"].p)
                moment = rot.T @ np.cross(r, gt.cables[0].force_on_robot) + offset
            else:
                moment = np.array([0.0, 50.0, 0.0])
            o.tau_1 = [float(x) for x in inertia_inv @ moment]
            data = wire.encode(o)
        evs.append((utime, ch, data))
    meta = synth.metadata()
    meta["cabletow.params"]["quadruped_observer"] = json.dumps(
        {"observer": {"beta_1": 0.1, "beta_2": 0.6, "gamma_1": 1.0, "gamma_2": 2.0, "epsilon": 0.2}})
    path = synth.write_log(tmp_path_factory.mktemp("moment") / "moment.mcap", meta=meta, evs=evs)
    d = S.collect(path)
    return d, S.compute(d)


def _rot(q) -> list[list[float]]:
    """Rotation body -> world of a unit quaternion (w, x, y, z), written out."""
    w, x, y, z = q
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]


def test_the_five_moment_keys_on_a_log_whose_answer_is_known(known) -> None:
    d, s = known
    cable, total = O.quadruped_moments(d.gt)
    tow = (d.gt["t"] >= synth.TOW_START_S - 1e-9) & (d.gt["t"] <= synth.TOW_END_S + 1e-9)
    truth_rms = np.sqrt(np.mean(np.sum(cable[tow] ** 2, axis=1)))
    # pitched 5 deg, trunk 2 cm ahead of the CoM: r = (0.02 - 0.1335 cos 5 + 0.057 sin 5, 0,
    # 0.1335 sin 5 + 0.057 cos 5) = (-0.1080, 0, 0.0684), M_y = 0.0684 * -20 + 0.1080 * 5 = -0.828
    assert truth_rms == pytest.approx(0.828, abs=0.001)
    assert s["observer.quadruped_moment_rms_nm"] == pytest.approx(truth_rms, rel=1e-9)
    assert s["observer.quadruped_moment_rms_error_nm"] == pytest.approx(0.3, rel=1e-9)
    assert s["observer.quadruped_moment_relative_error"] == pytest.approx(0.3 / truth_rms, rel=1e-9)
    # the push (0, 40, 0) N at 5.0-5.3 s only moves the 4-6 s window: the worst is |offset|
    assert s["observer.quadruped_moment_bias_nm"] == pytest.approx(0.3, rel=1e-9)
    # H_eps with the run's beta gains, not its gamma ones
    assert O.observer_gains(d, "quadruped_observer", O.ANGULAR_GAINS) == (0.1, 0.6, 0.2)
    t = d.gt["t"]
    estimate = cable[tow] + [0.1, 0.2, 0.2]
    beta = F.implementation_error(estimate, F.ideal_estimate(t, total, 0.1, 0.6, 0.2)[tow], total[tow])
    gamma = F.implementation_error(estimate, F.ideal_estimate(t, total, 1.0, 2.0, 0.2)[tow], total[tow])
    assert s["observer.quadruped_moment_implementation_error"] == pytest.approx(beta, rel=1e-9)
    assert gamma != pytest.approx(beta, rel=0.03)                             # 0.357 against 0.374


def test_the_moment_keys_on_a_real_tow() -> None:
    s = S.summarize(str(DATA / "quadruped_tow.mcap"))
    assert all(k in s for k in KEYS)
    # its 1.1 s tow holds no 2 s bias window after the first 2 s
    values = [s[k] for k in KEYS[:4]]
    assert all(v is not None and math.isfinite(v) for v in values), values
    assert 0.3 <= s["observer.quadruped_moment_rms_nm"] <= 0.8                # measured 0.52 N m
    assert s["observer.quadruped_moment_relative_error"] <= 1.6               # measured 1.07
    assert 0.0 < s["observer.quadruped_moment_implementation_error"] <= 0.6   # measured 0.41
