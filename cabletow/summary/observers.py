"""How well each robot's disturbance observer estimated the cable's pull over the tow.

Quadruped: the estimated force m·R·tau_2 against the true cable force on it [N]; quadrotor: its
velocity-level estimate tau_2^q against the cable's true pull / mass [m/s^2]. Both also against
the total true disturbance (plus the push, or the wind), and against what the ideal (6c)/(7c)
filter makes of the truth, with the run's gains (:mod:`cabletow.observers.figures`).
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

import numpy as np

from cabletow import nodes
from cabletow.observers import figures as observer_figures
from cabletow.summary.load import LogData
from cabletow.summary.scenario import PARAMS_METADATA, json_or_text
from cabletow.summary.tracking import Tow
from cabletow.summary.values import by_time, nearest, rms

_ROBOTS = (("quadruped", "qp_obs", "force", "quadruped_observer", "bias_n"),
           ("quadrotor", "qr_obs", "tau_2", "quadrotor_observer", "bias"))
"""(robot, LogData field of its observer's samples, estimate column, node, bias key suffix)."""


def observer_gains(d: LogData, node: str) -> tuple[float, float, float]:
    """(gamma_1, gamma_2, epsilon) of the velocity channel (6c)/(7c) of ``node`` as the run
    used them (the log's cabletow.params), else the node's defaults. The gains sit in the node's
    parameters, or in their nested ``observer`` (the algorithm's parameters)."""
    params = json_or_text((d.metadata.get(PARAMS_METADATA) or {}).get(node, ""))
    if not isinstance(params, dict):
        entry = nodes.REGISTRY[node]
        params = dataclasses.asdict(getattr(importlib.import_module(entry.module), entry.params_class)())
    if "gamma_1" not in params and isinstance(params.get("observer"), dict):
        params = params["observer"]
    return float(params["gamma_1"]), float(params["gamma_2"]), float(params["epsilon"])


def observer_summary(d: LogData, tow: Tow) -> dict[str, Any]:
    """The ``observer.*`` keys of the summary."""
    gt, m = d.gt, d.quadrotor_mass_kg
    cable = ({"quadruped": gt["cable.quadruped.force"], "quadrotor": gt["cable.quadrotor.force"] / m}
             if gt else {})
    total = ({"quadruped": cable["quadruped"] + gt["push_force"],
              "quadrotor": cable["quadrotor"] + gt["wind_force"] / m} if gt else {})
    e1, t1, n1 = _observer_errors(d, d.qp_obs, "force", cable.get("quadruped"), tow.mask)
    e2, t2, n2 = _observer_errors(d, d.qr_obs, "tau_2", cable.get("quadrotor"), tow.mask)
    s: dict[str, Any] = {
        "observer.quadruped_force_rms_error_n": e1,
        "observer.quadruped_force_rms_n": t1,
        "observer.quadruped_relative_error": _rel(e1, t1),
        "observer.quadruped_samples": n1,
        "observer.quadrotor_rms_error": e2,
        "observer.quadrotor_rms_truth": t2,
        "observer.quadrotor_relative_error": _rel(e2, t2),
        "observer.quadrotor_samples": n2,
        "observer.quadruped_total_force_rms_error_n":
            _observer_errors(d, d.qp_obs, "force", total.get("quadruped"), tow.mask)[0],
        "observer.quadrotor_total_rms_error":
            _observer_errors(d, d.qr_obs, "tau_2", total.get("quadrotor"), tow.mask)[0],
    }
    for robot, field, key, node, bias_key in _ROBOTS:
        imp, bias = _implementation_figures(d, getattr(d, field), key, total.get(robot), tow, node)
        s[f"observer.{robot}_implementation_error"] = imp
        s[f"observer.{robot}_{bias_key}"] = bias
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
                            tow: Tow, node: str) -> tuple[float | None, float | None]:
    """Implementation error and worst 2 s bias of an observer over the tow (see
    :mod:`cabletow.observers.figures`)."""
    mask, start, end = tow.mask, tow.start_s, tow.end_s
    if truth is None or not obs or not d.gt or not mask.any() or start is None or end is None:
        return None, None
    k1, k2, eps = observer_gains(d, node)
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
