"""summarize() on hand-built logs whose figures are known (tests/report/synth.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cabletow import msgs
from cabletow import summary as S
from cabletow.runtime import wire
from tests.report import synth

approx = pytest.approx


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return synth.write_log(tmp_path_factory.mktemp("summary") / "run.mcap")


@pytest.fixture(scope="module")
def s(log):
    return S.summarize(log)


@pytest.fixture(scope="module")
def ex():
    return synth.expected()


def test_run_level_figures(s):
    assert s["scenario"] == "obstacle"
    assert s["sim_time_s"] == approx(10.0)
    # last message is the quadrotor observer at 10.004 s, recorded at half speed
    assert s["wall_time_s"] == approx(2 * 10.004, abs=1e-6)
    assert s["realtime_factor"] == approx(10.0 / 20.008, rel=1e-6)
    assert s["completed"] is True
    assert s["seed"] == 3 and s["lockstep"] is True and s["interrupted"] is False
    assert s["log_truncated"] is False


def test_towing_phase_and_tracking(s, ex):
    assert s["towing.source"] == "plan_motion"
    assert s["towing.start_s"] == approx(synth.TOW_START_S)
    assert s["towing.end_s"] == approx(synth.TOW_END_S)
    # plans before the walk are 0.5 m off: counting them would raise the RMS far above 0.05
    assert s["quadruped.track_rms_m"] == approx(ex["track_rms_m"], abs=1e-9)
    assert s["quadruped.track_samples"] == 201  # plans at 2.01, 2.04, ..., 8.01


def test_formation_separation_payload_tilt(s, ex):
    assert s["quadrotor.formation_rms_m"] == approx(ex["formation_rms_m"], abs=1e-9)
    assert s["quadrotor.hover_rms_m"] == approx(ex["hover_rms_m"], abs=1e-9)
    assert s["min_separation_m"] == approx(ex["min_separation_m"], abs=1e-9)
    assert s["payload.final_error_m"] == approx(ex["final_error_m"], abs=1e-9)
    assert s["quadruped.max_tilt_deg"] == approx(ex["max_tilt_deg"], abs=1e-6)
    assert s["quadruped.fell"] is False and s["quadrotor.crashed"] is False


def test_obstacle_clearance(s, ex):
    assert s["obstacles"] == 1
    assert s["quadruped.min_obstacle_clearance_m"] == approx(ex["quadruped_clearance_m"], abs=1e-9)
    # the quadrotor sits inside the wall's footprint from 9.5 s, but above its top: ignored
    assert s["quadrotor.min_obstacle_clearance_m"] == approx(ex["quadrotor_clearance_m"], abs=1e-9)
    assert s["min_obstacle_clearance_m"] == approx(min(ex["quadruped_clearance_m"],
                                                       ex["quadrotor_clearance_m"]), abs=1e-9)


def test_observers(s, ex):
    assert s["quadrotor.mass_kg"] == 2.0
    assert "sim_plant" in s["quadrotor.mass_source"]
    assert s["observer.quadruped_force_rms_error_n"] == approx(ex["qp_err"], abs=1e-9)
    assert s["observer.quadruped_force_rms_n"] == approx(ex["qp_truth"], abs=1e-9)
    assert s["observer.quadruped_relative_error"] == approx(ex["qp_err"] / ex["qp_truth"])
    assert s["observer.quadrotor_rms_error"] == approx(ex["qr_err"], abs=1e-9)
    assert s["observer.quadrotor_rms_truth"] == approx(ex["qr_truth"], abs=1e-9)
    assert s["observer.quadrotor_relative_error"] == approx(ex["qr_err"] / ex["qr_truth"])
    assert s["observer.quadruped_samples"] == 601
    assert s["observer.quadrotor_samples"] == 601


def test_timing(s, ex):
    assert s["timing.quadruped_mpc.p50_ms"] == approx(4.0)  # 8 x 2 ms, 11 x 4 ms
    assert s["timing.quadruped_mpc.p99_ms"] == approx(ex["p99_qp"])
    assert s["timing.quadruped_mpc.deadline_misses"] == 8 + 2  # last of each pid, summed
    assert s["timing.quadruped_mpc.restarts"] == 1
    assert s["timing.quadrotor_mpc.p50_ms"] == approx(1.0)
    assert s["timing.quadrotor_mpc.p99_ms"] == approx(3.0)
    assert s["timing.quadrotor_mpc.deadline_misses"] == 0
    assert s["timing.quadrotor_mpc.restarts"] == 0


def test_messages(s):
    assert s["messages.recorded"] == synth.count_messages()
    assert s["messages.dropped"] == 3  # BASE_STATE seq 50..52; restarts and 2 publishers are not loss
    assert s["messages.dropped_by_channel.BASE_STATE"] == 3
    assert s["messages.undecodable_in_log"] == 2  # garbled BASE_STATE + unknown-type JUNK
    assert s["messages.undecodable_by_channel.JUNK"] == 1
    assert s["messages.decode_errors"] == (3 + 1) + 2 + 1


def test_exchange(s):
    times = synth.quadruped_trajectory_times()
    assert s["exchange.QUADRUPED_TRAJECTORY.count"] == len(times)
    assert s["exchange.QUADRUPED_TRAJECTORY.max_gap_s"] == approx(0.51, abs=1e-9)
    assert s["exchange.QUADROTOR_TRAJECTORY.count"] == 1001
    assert s["exchange.QUADROTOR_TRAJECTORY.max_gap_s"] == approx(0.01, abs=1e-9)


def test_faults(s):
    faults = {f["spec"]: f for f in s["faults"]}
    assert list(faults) == ["drop:BASE_STATE:0.5@2-3", "kill:quadruped_mpc@4", "nan:QUADRUPED_PLAN@20"]
    kill = faults["kill:quadruped_mpc@4"]
    assert kill["injected_at_s"] == approx(4.0)
    assert kill["detected_at_s"] == approx(4.1)
    assert kill["fallback"] == "stand"  # its event had no spec: goes to the latest injected fault
    assert kill["fallback_at_s"] == approx(4.12)
    assert kill["recovered_at_s"] == approx(4.6)
    assert kill["process"] == "launcher" and kill["detected_by"] == "quadruped_wbc"
    drop = faults["drop:BASE_STATE:0.5@2-3"]
    assert drop["injected_at_s"] == approx(2.0) and drop["detected_at_s"] is None
    assert faults["nan:QUADRUPED_PLAN@20"]["injected_at_s"] is None  # only in cabletow.run


def test_json_serialisable(s):
    text = json.dumps(s, allow_nan=False)
    assert json.loads(text) == s


def test_flattened_scenario_record(tmp_path, s):
    s2 = S.summarize(synth.write_log(tmp_path / "flat.mcap", meta=synth.metadata("dotted")))
    for key in ("min_obstacle_clearance_m", "quadruped.min_obstacle_clearance_m",
                "quadrotor.min_obstacle_clearance_m", "payload.final_error_m"):
        assert s2[key] == approx(s[key], abs=1e-12)


def test_scenario_name_only_uses_the_named_scenario(tmp_path):
    meta = {"cabletow.run": {"scenario": "obstacle"}}
    s2 = S.summarize(synth.write_log(tmp_path / "name.mcap", meta=meta))
    assert s2["duration_s"] == 50.0  # scenario("obstacle").duration_s
    assert s2["completed"] is False  # 10 s of 50
    # scenario("obstacle") has its wall at (1.5, 0.35), 0.2 x 1.0: the trunk (y = 0) walks
    # through its footprint, 0.1 m deep at most (signed clearance; samples every 3 mm)
    assert s2["quadruped.min_obstacle_clearance_m"] == approx(-0.1, abs=1.5e-3)
    assert s2["quadrotor.mass_source"].startswith("default")


def test_no_metadata(tmp_path, ex):
    s2 = S.summarize(synth.write_log(tmp_path / "bare.mcap", meta={}))
    assert s2["scenario"] is None and s2["completed"] is None
    assert s2["min_obstacle_clearance_m"] is None and s2["obstacles"] == 0
    assert s2["quadrotor.mass_kg"] == 1.8  # QuadrotorModel default
    # the truth is now force / 1.8 kg, so the estimate (built for 2.0 kg) is off by more
    assert s2["observer.quadrotor_rms_error"] > ex["qr_err"] + 0.05
    assert s2["quadruped.track_rms_m"] == approx(ex["track_rms_m"], abs=1e-9)
    assert s2["faults"][-1]["spec"] == "kill:quadruped_mpc@4"  # only the events' specs


def test_fell_and_interrupted(tmp_path):
    s2 = S.summarize(synth.write_log(tmp_path / "fell.mcap", evs=synth.events(fell_at=7.0)))
    assert s2["quadruped.fell"] is True and s2["completed"] is False
    meta = synth.metadata()
    meta["cabletow.run"]["interrupted"] = "true"
    s3 = S.summarize(synth.write_log(tmp_path / "int.mcap", meta=meta))
    assert s3["interrupted"] is True and s3["completed"] is False


def test_towing_fallbacks(tmp_path):
    no_plans = [e for e in synth.events() if e[1] != "QUADRUPED_PLAN"]
    s2 = S.summarize(synth.write_log(tmp_path / "np.mcap", evs=no_plans))
    assert s2["towing.source"] == "whole_run" and s2["quadruped.track_rms_m"] is None
    assert s2["towing.start_s"] == 0.0 and s2["towing.end_s"] == approx(10.0)
    # formation error over the whole run: mixes all phases (incl. the 9.5 s jump)
    assert s2["quadrotor.formation_rms_m"] > 0.1
    first_plan_only = []
    seen = False
    for e in synth.events():
        if e[1] == "QUADRUPED_PLAN":
            if seen:
                continue
            seen = True
        first_plan_only.append(e)
    s3 = S.summarize(synth.write_log(tmp_path / "fp.mcap", evs=first_plan_only))
    assert s3["towing.source"] == "first_plan"
    assert s3["towing.start_s"] == 0.0 and s3["towing.end_s"] == approx(10.0)
    assert s3["quadruped.track_rms_m"] == approx(0.5, abs=1e-9)


def test_command_latency_from_px4_links_record(tmp_path, s):
    """``quadrotor.command_latency_*``: the previous state's utime minus the command the state
    names, over consecutive states (seq + 1) naming one; a lost state breaks its two pairs."""
    assert s["quadrotor.command_latency_s"] is None and s["quadrotor.command_latency_samples"] == 0
    evs = []
    for k in range(200):
        if k == 100:
            continue  # lost: the pairs (99, 100) and (100, 101) cannot be formed
        m = msgs.quadrotor_state_t()
        m.utime, m.seq, m.quat = synth.us(1.0 + 0.01 * k), k, [1.0, 0.0, 0.0, 0.0]
        latency_s = 0.025 if k % 20 == 0 else 0.01
        m.command_utime = 0 if k % 50 == 7 else synth.us(1.0 + 0.01 * (k - 1) - latency_s)  # 0: a hover setpoint
        evs.append((m.utime, "QUADROTOR_STATE", wire.encode(m)))
    s2 = S.summarize(synth.write_log(tmp_path / "latency.mcap", meta={}, evs=evs))
    # 199 pairs, less the two around the lost state and the 4 hover setpoints; 8 of them at 25 ms
    assert s2["quadrotor.command_latency_samples"] == 193
    assert s2["quadrotor.command_latency_s"] == 0.01 and s2["quadrotor.command_latency_p99_s"] == 0.025


def test_truncated_log(tmp_path, log):
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    s2 = S.summarize(cut)
    assert s2["log_truncated"] is True
    assert 0 < s2["messages.recorded"] < synth.count_messages()
    assert s2["scenario"] == "obstacle"  # metadata sits at the front
    assert 0.0 < s2["sim_time_s"] < 10.0
    with pytest.raises(ValueError):
        (tmp_path / "empty.mcap").write_bytes(b"")
        S.summarize(tmp_path / "empty.mcap")


def test_box_clearance_and_helpers():
    c = S.box_clearance_xy(np.array([[1.0, 0.2], [2.0, 0.0], [1.0, 2.0], [3.0, 3.0]]),
                           (1.0, 0.0), (1.0, 2.0, 1.0))
    assert c == approx([-0.5, 0.5, 1.0, math.hypot(1.5, 2.0)])
    assert S.tilt_deg(np.array([[1.0, 0, 0, 0]]))[0] == approx(0.0)
    r, p = S.roll_pitch_deg(np.array([synth.quat_axis(0, 10.0), synth.quat_axis(1, -7.0)]))
    assert r == approx([10.0, 0.0], abs=1e-9) and p == approx([0.0, -7.0], abs=1e-9)
    assert S.scenario_from_metadata({"goal": '{"x": 1}', "name": "indoor"}) == \
        {"goal": {"x": 1}, "name": "indoor"}


def test_format_table(s):
    table = S.format_table(s)
    assert "quadruped.track_rms_m" in table and "0.05" in table
    assert "quadruped_mpc" in table and "kill:quadruped_mpc@4" in table


def test_metadata_values_stringified_by_str(tmp_path, s):
    """A launcher that hands the writer dicts/lists/bools (stringified with str()) still works."""
    from cabletow.sim import scenarios as SC

    sc = SC.to_dict(SC.scenario("obstacle"))
    sc["obstacle"].update(x=2.0, y=1.0, size=[0.2, 1.0, 2.0])
    sc["goal"].update(x=1.4, y=0.4)
    sc["duration_s"] = 10.0
    meta = synth.metadata()
    meta["cabletow.scenario"] = {k: str(v) for k, v in sc.items()}
    meta["cabletow.run"]["faults"] = str(["kill:quadruped_mpc@4"])
    meta["cabletow.run"]["lockstep"] = str(True)
    s2 = S.summarize(synth.write_log(tmp_path / "str.mcap", meta=meta))
    assert s2["min_obstacle_clearance_m"] == approx(s["min_obstacle_clearance_m"], abs=1e-12)
    assert s2["completed"] is True and s2["lockstep"] is True
    assert [f["spec"] for f in s2["faults"]] == ["drop:BASE_STATE:0.5@2-3", "kill:quadruped_mpc@4"]
