"""Restarted processes resume without upsetting the robots (issue 8): the in-process equivalent
of ``cabletow sim indoor --fault kill:...`` (in lockstep the plant waits for a restarted
process, so a restart is a fresh node taking over at the same sim time)."""

from __future__ import annotations

import pytest

from cabletow.sim.full_stack import FullStack
from cabletow.summary import summarize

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
    assert s["quadruped.max_tilt_deg"] < 10.0
    assert s["payload.final_error_m"] <= 0.3
    assert s["quadrotor.formation_rms_m"] <= 0.25
