"""``plant.*``: the sim plant's lag behind the wall clock (:func:`cabletow.summary.stack.plant_lag_figures`)
on SIM_CLOCK ticks with a known lag profile, and on the golden (lockstep) logs."""

from __future__ import annotations

import numpy as np
import pytest

from cabletow import summary as S
from cabletow.campaign.run import without_timings
from cabletow.summary.load import LogData, collect
from cabletow.summary.stack import KEPT_REAL_TIME_S, plant_lag_figures
from tests.replay.golden import DATA

TICK_US = 2000
WALL_0_NS = 1_700_000_000_000_000_000
BATCH_NS = 5_000_000
"""The recorder's batching: a tick is stamped up to 5 ms late, never early."""


def batching(n: int) -> np.ndarray:
    """Recorder stamp delays [ns]: random within the 5 ms batch, every 5th tick (the first of
    its batch) on time."""
    late = np.random.default_rng(7).integers(0, BATCH_NS, n)
    late[::5] = 0
    return late


def ticks(seconds: float, wall_of_sim_s=lambda t: t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """SIM_CLOCK ticks over ``seconds`` of sim time: utime [us], the recorder's stamps [ns] (the
    plant's true wall time of each tick, plus batching) and the true lag [s]."""
    utime = np.arange(0, int(round(seconds * 1e6)), TICK_US, dtype=np.int64)
    t = utime * 1e-6
    wall = np.asarray([wall_of_sim_s(x) for x in t])
    log_ns = WALL_0_NS + np.round(wall * 1e9).astype(np.int64) + batching(utime.size)
    return utime, log_ns, wall - t


def figures(utime: np.ndarray, log_ns: np.ndarray) -> dict:
    d = LogData(path="", metadata={}, run={}, scenario=None, scenario_name=None, duration_s=None,
                clock={"utime": utime, "log_ns": log_ns})
    return plant_lag_figures(d)


def test_a_plant_keeping_real_time_is_not_fooled_by_the_recorders_batching() -> None:
    utime, log_ns, _ = ticks(10.0)
    f = figures(utime, log_ns)
    assert f["plant.lag_windows"] == 9
    assert f["plant.max_lag_growth_s_per_s"] == 0.0
    assert f["plant.behind_fraction"] == 0.0
    assert f["plant.final_lag_s"] == pytest.approx(batching(utime.size)[-1] * 1e-9, abs=1e-12)
    # the stamps alone would say it fell behind: the window's last ticks differ by > 1 ms
    lag = (log_ns - log_ns[0]) * 1e-9 - (utime - utime[0]) * 1e-6
    last_of_window = lag[np.flatnonzero(np.diff(utime // 1_000_000) > 0)]
    assert np.max(np.diff(last_of_window)) > KEPT_REAL_TIME_S


def test_a_plant_that_stalls_once_falls_behind_in_that_window_only() -> None:
    stall_s = 0.05
    utime, log_ns, _ = ticks(10.0, lambda t: t + (stall_s if t >= 4.5 else 0.0))
    f = figures(utime, log_ns)
    assert f["plant.lag_windows"] == 9
    assert f["plant.max_lag_growth_s_per_s"] == pytest.approx(stall_s, abs=1e-12)
    assert f["plant.behind_fraction"] == pytest.approx(1 / 9)
    assert f["plant.final_lag_s"] == pytest.approx(stall_s + batching(utime.size)[-1] * 1e-9, abs=1e-12)


@pytest.mark.parametrize("rate, behind", [(0.0008, 0.0), (0.0012, 1.0)])
def test_one_physics_step_per_second_is_the_limit_of_real_time(rate: float, behind: float) -> None:
    """A plant slower than the wall clock by ``rate`` [s per s] (0.8 ms and 1.2 ms per second)."""
    utime, log_ns, true_lag = ticks(5.0, lambda t: (1.0 + rate) * t)
    f = figures(utime, log_ns)
    assert f["plant.max_lag_growth_s_per_s"] == pytest.approx(rate, abs=1e-9)
    assert f["plant.behind_fraction"] == behind
    assert f["plant.final_lag_s"] == pytest.approx(true_lag[-1] + batching(utime.size)[-1] * 1e-9, abs=1e-9)


def test_lockstep_at_half_real_time_falls_behind_a_second_per_second() -> None:
    utime, log_ns, true_lag = ticks(4.0, lambda t: 2.0 * t)
    f = figures(utime, log_ns)
    assert f["plant.lag_windows"] == 3
    assert f["plant.max_lag_growth_s_per_s"] == pytest.approx(1.0, abs=1e-9)
    assert f["plant.behind_fraction"] == 1.0
    assert f["plant.final_lag_s"] == pytest.approx(3.998 + batching(utime.size)[-1] * 1e-9, abs=1e-9)


def test_a_window_without_ticks_is_spanned() -> None:
    """Ticks lost between 2 s and 4 s: the growth from window 1 to window 4 is per second."""
    utime, log_ns, _ = ticks(6.0, lambda t: 1.5 * t)
    keep = (utime < 2_000_000) | (utime >= 4_000_000)
    f = figures(utime[keep], log_ns[keep])
    assert f["plant.lag_windows"] == 3
    assert f["plant.max_lag_growth_s_per_s"] == pytest.approx(0.5, abs=1e-9)


def test_without_ticks_there_is_no_lag() -> None:
    empty = {"plant.final_lag_s": None, "plant.max_lag_growth_s_per_s": None,
             "plant.behind_fraction": None, "plant.lag_windows": 0}
    assert figures(np.zeros(0, np.int64), np.zeros(0, np.int64)) == empty
    assert figures(np.zeros(1, np.int64), np.full(1, WALL_0_NS)) == empty


@pytest.mark.parametrize("name", ["full_stack_takeoff", "quadruped_tow"])
def test_the_golden_lockstep_logs_lag_by_their_wall_time(name: str) -> None:
    log = DATA / f"{name}.mcap"
    d = collect(log)
    assert d.clock["utime"].dtype == np.int64 and d.clock["utime"].size == d.count_by_channel["SIM_CLOCK"]
    assert np.all(np.diff(d.clock["utime"]) > 0)
    s = S.compute(d)
    # the ticks start at sim time 0 and span nearly all the recorded wall time
    assert s["plant.final_lag_s"] == pytest.approx(s["wall_time_s"] - s["sim_time_s"], abs=0.01)
    assert s["lockstep"] is True
    assert s["plant.behind_fraction"] == 1.0  # lockstep at a third of real time
    assert s["plant.lag_windows"] == int(s["sim_time_s"])
    # a lag that only grows: the windows' growths add up to it, the last (partial) window's too
    growth, lag = s["plant.max_lag_growth_s_per_s"], s["plant.final_lag_s"]
    assert lag / (s["plant.lag_windows"] + 1) <= growth <= lag


def test_a_campaign_compares_runs_without_the_lag() -> None:
    """The lag is a wall-clock figure: two runs of the same lockstep mission differ in it."""
    run = {"summary": {"plant.final_lag_s": 1.0, "sim_time_s": 2.0}, "launcher": {}}
    assert without_timings({"runs": [run]})["runs"][0]["summary"] == {"sim_time_s": 2.0}
