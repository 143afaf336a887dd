"""The emulated PX4 and px4_link: the estimator's errors as the stack saw them, how close the
hover-throttle calibration came to the throttle that really hovers, and the commands' latency.

``px4.hover_throttle_estimated`` is px4_link's hover throttle where its calibration ended (the
first STATUS_PX4_LINK with ``calibrating`` off after one with it on; the last report if it never
ended); ``px4.hover_throttle_true`` the emulator's at that time, from the scenario's
``px4.thrust_error`` and ``px4.battery_sag_per_min``
(:func:`cabletow.sim.px4_emulator_params.true_hover_throttle`, the default quadrotor's curve).
The estimator errors compare QUADROTOR_STATE (stamped with the autopilot's sample time) with
GROUND_TRUTH at the same time, over the samples with the quadrotor airborne (above 5 cm).

``quadrotor.command_latency_s`` (p50) and ``quadrotor.command_latency_p99_s``: the time from an
MPC command's stamp to px4_link forwarding it to the autopilot, from px4_link's own record. A
QUADROTOR_STATE names the command whose setpoint the autopilot held since the previous sample
(``command_utime``), which px4_link forwarded in the step that received that previous sample; so
L = previous state's ``utime`` - ``command_utime``, on the states' clock (the autopilot's in
simulation), over pairs of consecutive states (``seq`` + 1: none lost between them, no restart)
whose later one names a command.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cabletow.quadrotor.px4_link_params import DEFAULT_HOVER_THROTTLE, DEFAULT_THRUST_MODEL_FACTOR
from cabletow.sim.px4_emulator_params import true_hover_throttle
from cabletow.summary.load import LogData
from cabletow.summary.values import finite, nearest, rms

AIRBORNE_M = 0.05
"""Estimator errors count where the true quadrotor is this far above its lowest height [m]."""

IDEAL = {"estimator": "ideal", "thrust_error": 0.0, "battery_sag_per_min": 0.0}
"""What a log from before the ``px4.*`` scenario keys had: the plant's truth, exact thrust."""


def px4_spec(d: LogData) -> dict[str, Any]:
    """The scenario's ``px4`` keys (estimator, thrust_error, battery_sag_per_min)."""
    sc = d.scenario if isinstance(d.scenario, dict) else {}
    spec = sc.get("px4")
    if not isinstance(spec, dict):
        return dict(IDEAL)
    return {k: spec.get(k, v) for k, v in IDEAL.items()}


def calibration_end(rows: list[tuple[float, dict[str, float]]]) -> tuple[float, dict[str, float]] | None:
    """The px4_link report where the calibration ended (see the module doc), else the last."""
    was_on = False
    for t, v in rows:
        on = v.get("calibrating", 0.0) > 0.5
        if was_on and not on:
            return t, v
        was_on = was_on or on
    return rows[-1] if rows else None


def px4_figures(d: LogData) -> dict[str, Any]:
    """``px4.*`` and ``quadrotor.command_latency*``: the PX4 side of the quadrotor (see docs/summary.md)."""
    spec = px4_spec(d)
    s: dict[str, Any] = {
        "px4.estimator": spec["estimator"],
        "px4.thrust_error": finite(spec["thrust_error"]),
        "px4.battery_sag_per_min": finite(spec["battery_sag_per_min"]),
        "px4.hover_throttle_estimated": None, "px4.hover_throttle_true": None,
        "px4.hover_throttle_error": None, "px4.hover_throttle_at_s": None,
        "px4.calibration_s": None, "px4.calibration_paused": None,
    }
    end = calibration_end(d.px4_link)
    if end is not None:
        t, v = end
        est = finite(v.get("hover_throttle"))
        true = true_hover_throttle(t, float(spec["thrust_error"]), float(spec["battery_sag_per_min"]),
                                   DEFAULT_HOVER_THROTTLE, DEFAULT_THRUST_MODEL_FACTOR)
        s.update({
            "px4.hover_throttle_estimated": est, "px4.hover_throttle_true": true,
            "px4.hover_throttle_error": (est / true - 1.0) if est is not None else None,
            "px4.hover_throttle_at_s": t, "px4.calibration_s": finite(v.get("calibrated_s")),
            "px4.calibration_paused": finite(v.get("calibration_paused")),
        })
    s.update(estimate_errors(d))
    s.update(command_latency(d))
    return s


def command_latency(d: LogData) -> dict[str, Any]:
    """p50 and p99 of the command latency L [s] (see the module doc) and the pairs counted."""
    out: dict[str, Any] = {"quadrotor.command_latency_s": None, "quadrotor.command_latency_p99_s": None,
                           "quadrotor.command_latency_samples": 0}
    st = d.qr_state
    if not st or st["t"].size < 2:
        return out
    stamp_us = st["command_utime"][1:]
    ok = (stamp_us > 0) & (np.diff(st["seq"]) == 1)
    if not ok.any():
        return out
    latency_us = (np.rint(st["t"][:-1] * 1e6) - stamp_us)[ok]  # in µs: the stamps are exact there
    out.update({"quadrotor.command_latency_s": float(np.percentile(latency_us, 50)) / 1e6,
                "quadrotor.command_latency_p99_s": float(np.percentile(latency_us, 99)) / 1e6,
                "quadrotor.command_latency_samples": int(ok.sum())})
    return out


def estimate_errors(d: LogData) -> dict[str, Any]:
    """RMS position [m] and attitude [deg] error of QUADROTOR_STATE against the truth."""
    out: dict[str, Any] = {"px4.position_error_rms_m": None, "px4.attitude_error_rms_deg": None,
                           "px4.estimate_samples": 0}
    st, gt = d.qr_state, d.gt
    if not st or not gt:
        return out
    idx, ok = nearest(gt["t"], st["t"])
    z = gt["quadrotor.p"][:, 2]
    ok &= z[idx] > np.nanmin(z) + AIRBORNE_M
    if not ok.any():
        return out
    i = idx[ok]
    dp = np.linalg.norm(st["p"][ok] - gt["quadrotor.p"][i], axis=1)
    dot = np.abs(np.sum(st["quat"][ok] * gt["quadrotor.quat"][i], axis=1))
    dot /= np.linalg.norm(st["quat"][ok], axis=1) * np.linalg.norm(gt["quadrotor.quat"][i], axis=1)
    ang = np.degrees(2.0 * np.arccos(np.clip(dot, 0.0, 1.0)))
    out.update({"px4.position_error_rms_m": rms(dp), "px4.attitude_error_rms_deg": rms(ang),
                "px4.estimate_samples": int(ok.sum())})
    return out
