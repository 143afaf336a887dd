"""Observer figures that measure the implementation, not the physics it runs in.

A disturbance observer of the form (6)/(7) can at best return the true disturbance F passed
through its own filter: ``H_eps F``, the estimate the same observer, with the same epsilon and
gains, gives when its output and model are exact (y' = f + tau with f = -F and y = 0, so
tau = F). What separates an estimate from ``H_eps F`` is the implementation (its inputs: the
estimated velocities and feet forces, the model, the discretisation); what separates
``H_eps F`` from F is the bandwidth the paper's epsilon buys. So:

* implementation error = RMS |F_hat - H_eps F| / RMS |F| over the tow (0 for a perfect one,
  whatever the disturbance does);
* bias = the largest |mean(F_hat - F)| over 2 s windows of steady towing (what a force balance,
  the MPC's, sees).

F here is everything the observer is there to see: the cable force plus pushes on the quadruped,
plus wind on the quadrotor.
"""

from __future__ import annotations

import numpy as np

from cabletow.observers.disturbance import HighGainObserver, HighGainParams

BIAS_WINDOW_S = 2.0
"""Length of the windows the bias is the worst mean of [s]."""
SETTLE_S = 2.0
"""Start of a tow left out of the bias windows (the payload getting under way) [s]."""


def ideal_estimate(t: np.ndarray, force: np.ndarray, k1: float, k2: float, epsilon: float) -> np.ndarray:
    """``H_eps F`` at the samples ``t`` [s] of ``force`` (N, dim): the observer (6)/(7) with gains
    (k1, k2) and ``epsilon`` run on the force alone, exact output and model."""
    force = np.asarray(force, dtype=float)
    obs = HighGainObserver(HighGainParams(k1=k1, k2=k2, epsilon=epsilon, dim=force.shape[1],
                                          dt_max_s=max(0.05, float(np.max(np.diff(t), initial=0.0)))))
    zero = np.zeros(force.shape[1])
    out = np.zeros_like(force)
    for k, (tk, fk) in enumerate(zip(t, force)):
        tau, _, _ = obs.update(float(tk), zero, -np.nan_to_num(fk))
        out[k] = tau
    return out


def implementation_error(estimate: np.ndarray, ideal: np.ndarray, truth: np.ndarray) -> float | None:
    """RMS |estimate - ideal| / RMS |truth| over rows where all three are finite."""
    good = np.all(np.isfinite(estimate), axis=1) & np.all(np.isfinite(ideal), axis=1) & np.all(np.isfinite(truth), axis=1)
    if not good.any():
        return None
    scale = np.sqrt(np.mean(np.sum(truth[good] ** 2, axis=1)))
    if scale <= 0.0:
        return None
    return float(np.sqrt(np.mean(np.sum((estimate[good] - ideal[good]) ** 2, axis=1))) / scale)


def worst_window_bias(t: np.ndarray, error: np.ndarray, start: float, end: float) -> float | None:
    """max over the 2 s windows in [start + SETTLE_S, end] of |mean(error)| (rows with a
    non-finite entry left out); None when not one window fits."""
    t = np.asarray(t, dtype=float)
    good = np.all(np.isfinite(error), axis=1)
    worst = None
    w0 = start + SETTLE_S
    while w0 + BIAS_WINDOW_S <= end + 1e-9:
        inside = good & (t >= w0) & (t < w0 + BIAS_WINDOW_S)
        if inside.any():
            b = float(np.linalg.norm(error[inside].mean(axis=0)))
            worst = b if worst is None else max(worst, b)
        w0 += BIAS_WINDOW_S
    return worst
