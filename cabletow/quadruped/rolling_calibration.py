"""The numbers of the rolling-radius calibration (``cabletow calibrate rolling-radius``), pure.

The estimator (:mod:`cabletow.quadruped.estimator`) takes a stance foot's point
``rolling_radius_m`` below the foot centre, moving with the calf, as the one at rest. Too small
a radius underestimates the forward velocity while walking, too large overestimates it. The
calibration walks the robot once per candidate radius against ground truth
(:mod:`cabletow.sim.rolling_calibration_run`), takes the forward-velocity bias of each run
(:func:`forward_bias`) and puts the radius where the bias crosses zero
(:func:`zero_crossing`). No simulation here: arrays in, numbers out.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np


class NoSignChange(ValueError):
    """The biases of the candidates do not change sign: the zero is outside their range."""


class Bias(NamedTuple):
    """The forward-velocity error of one run over its window."""

    mean_m_s: float
    """Mean of (v_est - v_true) . u, u the walking direction [m/s]: the bias."""
    rms_m_s: float
    """RMS of the same [m/s]."""
    samples: int
    """Samples in the window [-]."""
    true_speed_m_s: float
    """Mean true speed along u [m/s] (what the robot really walked at)."""


def forward_bias(t_s: np.ndarray, v_est: np.ndarray, v_true: np.ndarray,
                 window_s: tuple[float, float]) -> Bias:
    """Bias of the estimated velocity along the walking direction.

    t_s (N,) [s]: sample times; v_est, v_true (N, 3) [m/s]: the estimated and the true trunk
    velocity, world, at those times; window_s: the samples with ``t0 <= t <= t1`` count. The
    walking direction u is that of the mean true horizontal velocity over the window.
    ValueError if the window holds no sample or the robot did not walk in it (mean true
    horizontal speed under 1 cm/s)."""
    t_s = np.asarray(t_s, float)
    v_est, v_true = np.asarray(v_est, float), np.asarray(v_true, float)
    if v_est.shape != v_true.shape or v_est.shape != (len(t_s), 3):
        raise ValueError(f"shapes differ: t {t_s.shape}, v_est {v_est.shape}, v_true {v_true.shape}")
    sel = (t_s >= window_s[0]) & (t_s <= window_s[1])
    if not sel.any():
        raise ValueError(f"no sample in the window {window_s[0]:g}-{window_s[1]:g} s")
    mean_xy = v_true[sel, :2].mean(axis=0)
    speed = float(np.linalg.norm(mean_xy))
    if speed < 0.01:
        raise ValueError(f"the robot did not walk in the window (mean speed {speed * 1000:.1f} mm/s)")
    u = np.array([mean_xy[0] / speed, mean_xy[1] / speed, 0.0])
    err = (v_est[sel] - v_true[sel]) @ u
    return Bias(float(err.mean()), float(np.sqrt(np.mean(err ** 2))), int(sel.sum()), speed)


def zero_crossing(radii_m: Sequence[float], biases_m_s: Sequence[float]) -> float:
    """The radius where the bias crosses zero [m], by linear interpolation between the two
    neighbouring candidates (in increasing radius) whose biases bracket it: the first such pair
    from below. A candidate with a bias of exactly zero is its own answer.

    NoSignChange if no neighbouring pair brackets zero; ValueError on fewer than two candidates,
    repeated radii or mismatched lengths."""
    r = np.asarray(radii_m, float)
    b = np.asarray(biases_m_s, float)
    if r.shape != b.shape or r.ndim != 1:
        raise ValueError(f"{len(r)} radii but {len(b)} biases")
    if len(r) < 2:
        raise ValueError("at least two candidate radii are needed")
    order = np.argsort(r)
    r, b = r[order], b[order]
    if np.any(np.diff(r) <= 0.0):
        raise ValueError(f"repeated candidate radius in {r.tolist()}")
    for k in range(len(r)):
        if b[k] == 0.0:
            return float(r[k])
        if k + 1 < len(r) and b[k] * b[k + 1] < 0.0:
            return float(r[k] + (r[k + 1] - r[k]) * (-b[k]) / (b[k + 1] - b[k]))
    pairs = ", ".join(f"{ri:g} m: {bi * 1000:+.1f} mm/s" for ri, bi in zip(r, b))
    raise NoSignChange(f"the bias does not change sign over the candidates ({pairs}): "
                       "widen the candidate range")
