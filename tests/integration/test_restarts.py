"""Restarted processes resume without upsetting the robots (issue 8): the in-process equivalent
of ``cabletow sim indoor --fault kill:...`` (in lockstep the plant waits for a restarted
process, so a restart is a fresh node taking over at the same sim time)."""

from __future__ import annotations

import pytest

from cabletow.sim.full_stack import FullStack
from cabletow.summary import summarize

pytestmark = pytest.mark.parallel  # in-process (memq://, ephemeral ports): runs beside the rest

RESTARTS = (("quadruped_mpc", 9.0), ("quadrotor_mpc", 12.0), ("quadruped_wbc", 16.0),
            ("quadrotor_observer", 20.0), ("quadruped_observer", 23.0))


@pytest.mark.slow
def test_mission_survives_a_restart_of_each_controller(tmp_path):
    log = tmp_path / "restarts.mcap"
    fs = FullStack("indoor", record=str(log))
    try:
        for name, at in RESTARTS:
            fs.run(at - fs.plant.time)
            fresh = fs.restart(name)
            assert fs.driver(name).node is fresh and fresh.fallback == ""
        fs.run(26.0 - fs.plant.time)
    finally:
        fs.close()
    s = summarize(str(log))
    print({k: s[k] for k in ("payload.final_error_m", "quadruped.track_rms_m", "quadruped.max_tilt_deg",
                             "quadrotor.formation_rms_m")})
    assert not s["quadruped.fell"] and not s["quadrotor.crashed"]
    # thresholds ~2x the figures measured on 2026-12-18 (in brackets)
    assert s["quadruped.max_tilt_deg"] < 7.0           # (3.39 deg)
    assert s["payload.final_error_m"] <= 0.09          # (0.044 m)
    assert s["quadruped.track_rms_m"] <= 0.035         # (0.0169 m)
    assert s["quadrotor.formation_rms_m"] <= 0.03      # (0.0147 m)
