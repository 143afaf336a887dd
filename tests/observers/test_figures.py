"""The implementation-error figures: the ideal filter H_eps is the observer's own (6)/(7), and
the figures score a perfect estimate 0 and an offset as its size."""

from __future__ import annotations

import numpy as np
import pytest

from cabletow.observers import figures as F


def test_the_ideal_filter_is_the_observers_second_order_low_pass() -> None:
    eps, dt = 0.05, 0.01
    t = np.arange(0.0, 20.0, dt)
    const = F.ideal_estimate(t, np.tile([3.0, -1.0, 0.5], (t.size, 1)), 1.0, 2.0, eps)
    assert np.allclose(const[t > 1.0], [3.0, -1.0, 0.5], atol=1e-6)      # H(0) = 1
    w = 1.0 / eps                                                        # |H(j/eps)| = 1/2 for k1 = 1, k2 = 2
    sine = np.stack([np.sin(w * t), np.zeros_like(t), np.zeros_like(t)], axis=1)
    out = F.ideal_estimate(t, sine, 1.0, 2.0, eps)
    late = t > 5.0
    assert np.sqrt(2 * np.mean(out[late, 0] ** 2)) == pytest.approx(0.5, abs=0.02)


def test_a_perfect_estimate_scores_zero_and_an_offset_its_size() -> None:
    t = np.arange(0.0, 12.0, 0.01)
    truth = np.stack([2.0 + np.sin(3 * t), np.cos(t), np.zeros_like(t)], axis=1)
    ideal = F.ideal_estimate(t, truth, 1.0, 2.0, 0.05)
    assert F.implementation_error(ideal, ideal, truth) == 0.0
    rms = np.sqrt(np.mean(np.sum(truth ** 2, axis=1)))
    assert F.implementation_error(ideal + [0.5, 0, 0], ideal, truth) == pytest.approx(0.5 / rms)
    error = np.zeros_like(truth)
    error[(t >= 6.0) & (t < 8.0), 1] = -1.0                              # one window 1 N off
    assert F.worst_window_bias(t, error, 0.0, 12.0) == pytest.approx(1.0)
    assert F.worst_window_bias(t, error, 0.0, 3.9) is None               # no 2 s window after the settling
