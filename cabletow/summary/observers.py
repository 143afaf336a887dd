"""How well each robot's disturbance observer estimated the cable's pull over the tow.

Quadruped: the estimated force m·R·tau_2 against the true cable force on it [N], and the
estimated moment I·tau_1 against the cable's true moment about its CoM [N·m] (:func:`quadruped_moments`);
quadrotor: its velocity-level estimate tau_2^q against the cable's true pull / mass [m/s^2].
Each also against the total true disturbance (plus the push, or the wind), and against what the
ideal (6b)/(7b) or (6c)/(7c) filter makes of the truth, with the run's gains
(:mod:`cabletow.observers.figures`).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from typing import Any

import numpy as np

from cabletow import nodes
from cabletow.math.so3 import quat_to_rot
from cabletow.models import a1
from cabletow.observers import figures as observer_figures
from cabletow.quadruped.centroidal import CentroidalModel
from cabletow.quadruped.kinematics import cross
from cabletow.summary.load import LogData
from cabletow.summary.scenario import run_node_params
from cabletow.summary.tracking import Tow
from cabletow.summary.values import by_time, nearest, rms

VELOCITY_GAINS = ("gamma_1", "gamma_2")
"""The gains of the velocity channel (6c)/(7c), tau_2 of either robot."""
ANGULAR_GAINS = ("beta_1", "beta_2")
"""The gains of the quadruped's angular channel (6b)/(7b), tau_1."""


def observer_gains(d: LogData, node: str, gains: tuple[str, str] = VELOCITY_GAINS
                   ) -> tuple[float, float, float]:
    """(k1, k2, epsilon) of one channel of ``node``'s observer as the run used them (the log's
    cabletow.params), else the node's defaults; ``gains`` names the channel's (k1, k2):
    :data:`VELOCITY_GAINS` or :data:`ANGULAR_GAINS`. The gains sit in the node's parameters, or
    in their nested ``observer`` (the algorithm's parameters)."""
    params = run_node_params(d.metadata, node)
    if params is None:
        entry = nodes.REGISTRY[node]
        params = dataclasses.asdict(getattr(importlib.import_module(entry.module), entry.params_class)())
    if gains[0] not in params and isinstance(params.get("observer"), dict):
        params = params["observer"]
    return float(params[gains[0]]), float(params[gains[1]]), float(params["epsilon"])


@functools.cache
def stand_inertia_and_trunk_com() -> tuple[np.ndarray, np.ndarray]:
    """(I, c): the A1's composite inertia about its CoM in body axes at the stand posture
    :data:`~cabletow.models.a1.STAND_JOINT_POSITIONS_RAD` [kg m^2] (3, 3), and the trunk's own
    CoM in the trunk frame [m] (3,) (pinocchio's root-joint body: the trunk and its 1 g IMU link).

    I converts tau_1 [rad/s^2] into the moment I tau_1 [N·m] it stands for in (1c). The observer
    itself divides by I at the current joint angles, which a trot moves: over the joint angles
    of the ``indoor`` and ``payload`` tows (BASE_STATE, 500 Hz) the diagonal of I(q) spans
    -9 %..+2.5 % (x), -2.5 %..+1.1 % (y), -0.2 %..+1.4 % (z) of the stand's, and
    |(I(q) - I) I^-1| (operator norm) has a median of 2.1 %, 7 % at the 95th percentile, 9 % at
    most. That is the moment figures' scale error (about 2.5 % on pitch, where the cable's
    moment lies). It is the I of the MPC's own (1c) (:class:`CentroidalModel`)."""
    model = CentroidalModel()
    return model.inertia_body.copy(), np.array(model.model.inertias[1].lever)


def moment_about_com_body(p_trunk: np.ndarray, quat_trunk: np.ndarray, com_world: np.ndarray,
                          force_world: np.ndarray, point_trunk: np.ndarray) -> np.ndarray:
    """Moment about the CoM of a force applied at a point of the trunk, in body axes [N·m] (N, 3):
    R^T ((p_trunk + R point_trunk - com) x F). Inputs per row: trunk origin, world [m] (N, 3);
    its orientation body -> world (w, x, y, z) (N, 4); the CoM, world [m] (N, 3); the force,
    world [N] (N, 3); ``point_trunk`` the point, trunk frame [m] (3,)."""
    rot = np.array([quat_to_rot(q) for q in np.asarray(quat_trunk, dtype=float)]).reshape(-1, 3, 3)
    point = np.asarray(p_trunk, dtype=float) + rot @ np.asarray(point_trunk, dtype=float)
    moment = cross(point - np.asarray(com_world, dtype=float), np.asarray(force_world, dtype=float))
    return np.einsum("nji,nj->ni", rot, moment)                         # R^T M per row


def quadruped_moments(gt: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(cable, total): the true moment about the A1's CoM, body axes [N·m] (N, 3), of the cable
    (its force on the robot at the tow site :data:`~cabletow.models.a1.TOW_SITE_TRUNK_M`, where
    the sim's tendon ends) and of the cable plus the push (which the sim applies at the trunk's
    own CoM, ``xfrc_applied``), from GROUND_TRUTH's columns: the ``quadruped`` body is the trunk
    (base link) pose, ``quadruped_com`` the whole robot's CoM."""
    _, trunk_com = stand_inertia_and_trunk_com()
    pose = gt["quadruped.p"], gt["quadruped.quat"], gt["quadruped_com.p"]
    cable = moment_about_com_body(*pose, gt["cable.quadruped.force"], np.array(a1.TOW_SITE_TRUNK_M))
    return cable, cable + moment_about_com_body(*pose, gt["push_force"], trunk_com)


def quadruped_moment_estimate(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """QUADRUPED_OBSERVER's samples as moments: t [s] and ``moment`` = I tau_1 [N·m] (N, 3), body
    axes, I the stand posture's (:func:`stand_inertia_and_trunk_com`); empty without samples.

    Besides the external moment, I tau_1 carries (with the opposite sign) what (1c)'s I omega
    leaves out of the centroidal angular momentum, the swinging legs' share h_legs and I's
    change: (dI/dt) omega + dh_legs/dt + omega x h_legs. At a trot that is most of the moment's
    implementation error: pitch, at twice the gait frequency."""
    if not obs:
        return {}
    inertia, _ = stand_inertia_and_trunk_com()
    return {"t": obs["t"], "moment": obs["tau_1"] @ inertia.T}


def observer_summary(d: LogData, tow: Tow) -> dict[str, Any]:
    """The ``observer.*`` keys of the summary."""
    gt, m = d.gt, d.quadrotor_mass_kg
    cable = ({"quadruped": gt["cable.quadruped.force"], "quadrotor": gt["cable.quadrotor.force"] / m}
             if gt else {})
    total = ({"quadruped": cable["quadruped"] + gt["push_force"],
              "quadrotor": cable["quadrotor"] + gt["wind_force"] / m} if gt else {})
    if gt:
        cable["quadruped_moment"], total["quadruped_moment"] = quadruped_moments(gt)
    moment_obs = quadruped_moment_estimate(d.qp_obs)
    e1, t1, n1 = _observer_errors(d, d.qp_obs, "force", cable.get("quadruped"), tow.mask)
    e2, t2, n2 = _observer_errors(d, d.qr_obs, "tau_2", cable.get("quadrotor"), tow.mask)
    e3, t3, _ = _observer_errors(d, moment_obs, "moment", cable.get("quadruped_moment"), tow.mask)
    s: dict[str, Any] = {
        "observer.quadruped_force_rms_error_n": e1,
        "observer.quadruped_force_rms_n": t1,
        "observer.quadruped_relative_error": _rel(e1, t1),
        "observer.quadruped_samples": n1,
        "observer.quadrotor_rms_error": e2,
        "observer.quadrotor_rms_truth": t2,
        "observer.quadrotor_relative_error": _rel(e2, t2),
        "observer.quadrotor_samples": n2,
        "observer.quadruped_moment_rms_error_nm": e3,
        "observer.quadruped_moment_rms_nm": t3,
        "observer.quadruped_moment_relative_error": _rel(e3, t3),
        "observer.quadruped_total_force_rms_error_n":
            _observer_errors(d, d.qp_obs, "force", total.get("quadruped"), tow.mask)[0],
        "observer.quadrotor_total_rms_error":
            _observer_errors(d, d.qr_obs, "tau_2", total.get("quadrotor"), tow.mask)[0],
    }
    # (key prefix, observer samples, estimate column, node, its channel's gains, bias key suffix)
    for name, obs, key, node, gains, bias_key in (
            ("quadruped", d.qp_obs, "force", "quadruped_observer", VELOCITY_GAINS, "bias_n"),
            ("quadrotor", d.qr_obs, "tau_2", "quadrotor_observer", VELOCITY_GAINS, "bias"),
            ("quadruped_moment", moment_obs, "moment", "quadruped_observer", ANGULAR_GAINS, "bias_nm")):
        imp, bias = _implementation_figures(d, obs, key, total.get(name), tow, node, gains)
        s[f"observer.{name}_implementation_error"] = imp
        s[f"observer.{name}_{bias_key}"] = bias
    return s


def _norm_rows(a: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a, axis=1) if a.size else np.zeros(0)


def _observer_errors(d: LogData, obs: dict[str, np.ndarray], key: str, truth: np.ndarray | None,
                     mask: np.ndarray) -> tuple[float | None, float | None, int]:
    """RMS |estimate - truth| and RMS |truth| over the GT samples in ``mask`` that have an
    observer sample within the tolerance."""
    if not obs or not d.gt or not mask.any():
        return None, None, 0
    o = by_time(obs)
    t = d.gt["t"][mask]
    idx, ok = nearest(o["t"], t)
    if not ok.any():
        return None, None, 0
    tr = truth[mask][ok]
    est = o[key][idx[ok]]
    good = np.all(np.isfinite(tr), axis=1) & np.all(np.isfinite(est), axis=1)
    if not good.any():
        return None, None, 0
    return rms(_norm_rows(est[good] - tr[good])), rms(_norm_rows(tr[good])), int(good.sum())


def _implementation_figures(d: LogData, obs: dict[str, np.ndarray], key: str, truth: np.ndarray | None,
                            tow: Tow, node: str, gains: tuple[str, str]) -> tuple[float | None, float | None]:
    """Implementation error and worst 2 s bias of one observer channel (``gains``) over the tow
    (see :mod:`cabletow.observers.figures`)."""
    mask, start, end = tow.mask, tow.start_s, tow.end_s
    if truth is None or not obs or not d.gt or not mask.any() or start is None or end is None:
        return None, None
    k1, k2, eps = observer_gains(d, node, gains)
    t = d.gt["t"]
    ideal = observer_figures.ideal_estimate(t, truth, k1, k2, eps)
    o = by_time(obs)
    idx, ok = nearest(o["t"], t)
    use = mask & ok
    if not use.any():
        return None, None
    est = o[key][idx[use]]
    return (observer_figures.implementation_error(est, ideal[use], truth[use]),
            observer_figures.worst_window_bias(t[use], est - truth[use], start, end))


def _rel(err: float | None, truth: float | None) -> float | None:
    if err is None or truth is None or truth <= 0.0:
        return None
    return err / truth
