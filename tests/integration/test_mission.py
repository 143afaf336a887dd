"""Both robots together, in-process lockstep (``FullStack``): the indoor mission, shortened to
when the quadrotor lands. The full scenarios run through ``cabletow sim`` (see the README)."""

from __future__ import annotations

import pytest

from cabletow.sim.full_stack import FullStack
from cabletow.summary import summarize


@pytest.fixture(scope="module")
def indoor(tmp_path_factory):
    log = tmp_path_factory.mktemp("indoor") / "indoor.mcap"
    fs = FullStack("indoor", record=str(log))
    try:
        fs.run(26.0)  # take-off, form-up, 4 m tow, stop, start of the landing
    finally:
        fs.close()
    return summarize(str(log)), fs


@pytest.mark.slow
def test_indoor_mission_meets_the_acceptance_figures(indoor):
    s, _ = indoor
    print({k: s[k] for k in ("payload.final_error_m", "quadruped.track_rms_m", "quadrotor.formation_rms_m",
                             "quadruped.max_tilt_deg", "min_separation_m", "observer.quadrotor_relative_error")})
    assert not s["quadruped.fell"] and not s["quadrotor.crashed"]
    assert s["payload.final_error_m"] <= 0.3
    assert s["quadruped.track_rms_m"] <= 0.10
    assert s["quadrotor.formation_rms_m"] <= 0.25
    assert s["quadruped.max_tilt_deg"] <= 10.0
    assert s["min_separation_m"] >= 0.5
    assert s["messages.dropped"] == 0 and s["messages.decode_errors"] == 0
    assert s["observer.quadrotor_relative_error"] <= 0.35
    assert s["towing.end_s"] - s["towing.start_s"] > 10.0  # it really towed


@pytest.mark.slow
def test_mission_sequence_and_exchange(indoor):
    s, fs = indoor
    assert fs.nodes["quadruped_mpc"].mission_state == "arrived"
    assert fs.nodes["quadrotor_mpc"].phase.value in ("land", "landed")
    # The quadruped waited for the quadrotor to form up before towing.
    assert s["towing.start_s"] > 4.0
    for ch in ("QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY"):
        assert s[f"exchange.{ch}.count"] > 500 and s[f"exchange.{ch}.max_gap_s"] <= 0.031
