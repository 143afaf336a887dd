"""The rolling-radius calibration (``cabletow calibrate rolling-radius``): its interpolation and
bias on made-up numbers, and a short run of the real thing in the sim plant."""

from __future__ import annotations

import numpy as np
import pytest

from cabletow.quadruped.rolling_calibration import NoSignChange, forward_bias, zero_crossing


def test_zero_crossing_interpolates_between_the_bracketing_candidates():
    assert zero_crossing([0.0, 0.02], [-0.009, 0.014]) == pytest.approx(0.02 * 9 / 23)
    # Unsorted input; the bracket is (0.005, 0.01), not the whole range.
    assert zero_crossing([0.01, 0.0, 0.005, 0.02], [0.002, -0.008, -0.002, 0.01]) == pytest.approx(0.0075)
    assert zero_crossing([0.0, 0.01, 0.02], [-0.004, 0.0, 0.003]) == 0.01   # a candidate on zero


def test_zero_crossing_without_a_sign_change_says_so():
    with pytest.raises(NoSignChange, match="does not change sign.*widen"):
        zero_crossing([0.0, 0.01, 0.02], [-0.009, -0.004, -0.001])
    with pytest.raises(NoSignChange):
        zero_crossing([0.0, 0.02], [0.003, 0.014])
    with pytest.raises(ValueError, match="two"):
        zero_crossing([0.0], [-0.01])
    with pytest.raises(ValueError, match="repeated"):
        zero_crossing([0.0, 0.0], [-0.01, 0.01])


def test_forward_bias_is_along_the_walking_direction_over_the_window():
    t = np.arange(0.0, 10.0, 0.01)
    heading = np.array([0.6, 0.8, 0.0])
    v_true = np.outer(np.full_like(t, 0.3), heading)
    v_est = v_true + np.outer(np.where(t >= 4.0, -0.005, 0.1), heading) + [0.0, 0.0, 0.02]
    dut = forward_bias(t, v_est, v_true, (4.0, 10.0))
    assert dut.mean_m_s == pytest.approx(-0.005)
    assert dut.rms_m_s == pytest.approx(0.005)
    assert dut.true_speed_m_s == pytest.approx(0.3)
    assert dut.samples == np.count_nonzero(t >= 4.0 - 1e-9)
    with pytest.raises(ValueError, match="did not walk"):
        forward_bias(t, v_est, 0.0 * v_true, (4.0, 10.0))
    with pytest.raises(ValueError, match="no sample"):
        forward_bias(t, v_est, v_true, (20.0, 30.0))


@pytest.mark.slow
@pytest.mark.parallel   # in-process (memq://, ephemeral ports)
def test_short_calibration_brackets_the_radius():
    """Two runs of 5 s (window 2.5-5 s): the foot centre at rest underestimates the forward
    velocity, pure rolling overestimates it (measured -15.1 and +7.1 mm/s)."""
    from cabletow.sim.rolling_calibration_run import RunConfig, calibrate
    dut = calibrate((0.0, 0.02), RunConfig(seconds=5.0, settle_s=2.5), refine=0)
    bias = {r.radius_m: r.bias.mean_m_s for r in dut.runs}
    print(f"\nbias {bias[0.0] * 1000:+.1f} mm/s at 0, {bias[0.02] * 1000:+.1f} at 0.02; "
          f"radius {dut.radius_m:.4f} m")
    assert bias[0.0] < -0.003 and bias[0.02] > 0.003
    assert 0.0 < dut.radius_m < 0.02
    assert all(abs(r.bias.true_speed_m_s - 0.3) < 0.03 for r in dut.runs)
