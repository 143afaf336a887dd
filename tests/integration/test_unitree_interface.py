"""The whole quadruped chain through the A1's own wire format: `cabletow sim` with
``quadruped.interface=unitree_udp`` (the sim plant's A1 emulator <-> unitree_link over UDP,
legged SDK 3.2 datagrams), as a full `indoor` mission and with the WBC killed mid-trot.

Figures: AMD EPYC (AVX2), 2 cores, 2026-12-21 (lockstep: the same on a loaded machine).
"""

from __future__ import annotations

import pytest

from cabletow import msgs
from cabletow.codec import split_datagrams
from cabletow.mcaplog.reader import iter_lcm_messages
from cabletow.nodes.unitree_link import UnitreeLinkNodeParams
from cabletow.unitree import protocol as P
from tests.launcher.helpers import fault_events, sim_runs

pytestmark = [pytest.mark.slow, pytest.mark.netns, pytest.mark.needs("netns")]

A1_WIRE = ["--set", "quadruped.interface=unitree_udp"]
INDOOR_S = 24.0  # take-off, form-up (to 7.4 s), the 4 m tow (to 21.8 s), stop; the landing left out
KILL_AT_S, KILL_RUN_S = 9.0, 12.0
RUNS = {
    "indoor": ["indoor", "--duration", str(INDOOR_S), *A1_WIRE],
    "kill": ["indoor", "--duration", str(KILL_RUN_S), *A1_WIRE, "--fault", f"kill:quadruped_wbc@{KILL_AT_S:g}"],
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict]:
    return sim_runs(RUNS, tmp_path_factory.mktemp("a1_wire"))


def test_indoor_through_the_a1_protocol_meets_the_indoor_thresholds(runs) -> None:
    s = runs["indoor"]
    assert s["completed"] and s["launcher.reason"] == "completed" and s["towing.end_s"] - s["towing.start_s"] >= 12.0
    assert not s["quadruped.fell"] and not s["quadrotor.crashed"]
    # issue 6's indoor lines, then guards near today's figures (the LCM interface's in brackets)
    assert s["payload.final_error_m"] <= 0.3 and s["min_separation_m"] >= 0.5
    assert s["quadruped.track_rms_m"] <= 0.10 and s["quadrotor.formation_rms_m"] <= 0.25
    assert s["quadruped.max_tilt_deg"] <= 10.0
    assert s["quadruped.track_rms_m"] <= 0.035                   # measured 0.0164 (LCM 0.0163)
    assert s["quadrotor.formation_rms_m"] <= 0.05                # measured 0.0248 (LCM 0.025)
    assert s["payload.final_error_m"] <= 0.05                    # measured 0.020 at 24 s (LCM 0.007 at 40 s)
    assert s["messages.dropped"] == 0 and s["launcher.restarts"] == 0
    for p in ("unitree_link", "quadruped_wbc", "quadruped_estimator"):
        assert s[f"timing.{p}.lockstep_timeouts"] == 0 and s[f"timing.{p}.exceptions"] == 0, p
    assert s["timing.unitree_link.fallbacks"] == 0               # never damped: every command in time
    assert s["unitree_link.damping_entries"] == 0 and s["unitree_link.rejected_malformed"] == 0
    assert s["unitree_link.rejected_implausible"] == 0 and s["unitree_link.rx_datagrams"] >= 11_500
    tx = list(iter_lcm_messages(s["log"], ["UNITREE_UDP_TX"]))
    assert len(tx) == pytest.approx(INDOOR_S / 0.002, abs=2)    # one LowCmd per 500 Hz tick
    assert s["quadruped.max_tilt_deg"] <= 1.2                    # measured 0.63 (LCM 0.56)


def test_a_killed_wbc_is_damped_in_time_and_the_restarted_one_takes_over(runs) -> None:
    s = runs["kill"]
    assert s["completed"] and not s["quadruped.fell"] and s["launcher.restarts"] == 1
    timeout = UnitreeLinkNodeParams().safety.command_timeout_s
    events = [e for e in fault_events(s["log"]) if e.process in ("unitree_link", "quadruped_wbc", "launcher")]
    kill = next(e for e in events if e.kind == "injected")
    damp = next(e for e in events if e.process == "unitree_link" and e.kind == "fallback")
    back = next(e for e in events if e.process == "unitree_link" and e.kind == "recovered")
    restarted = next(e for e in events if e.kind == "recovered" and e.detail.startswith("restarted"))
    last_cmd = max(msgs.low_cmd_t.decode(m.data).utime for m in iter_lcm_messages(s["log"], ["LOW_CMD"])
                   if msgs.low_cmd_t.decode(m.data).utime <= damp.utime)
    # The plant's tick after the WBC's last command needs only unitree_link's LowCmd, which carries
    # the WBC's command of the tick before (a lag input): the kill can land while the WBC is still
    # stepping the tick in between, so its last command is one or two ticks before the kill.
    assert kill.utime <= last_cmd + 2 * 2000 + 1 and damp.utime - last_cmd <= (timeout + 0.002) * 1e6 + 1
    assert restarted.utime <= back.utime and s["unitree_link.damping_entries"] == 1
    # damping on the wire from then until the restarted WBC's commands come back
    for m in iter_lcm_messages(s["log"], ["UNITREE_UDP_TX"]):
        batch = msgs.link_datagrams_t.decode(m.data)
        if damp.utime <= batch.utime < back.utime:
            assert P.LowCmd.unpack(split_datagrams(batch)[0]).kp.max() == 0.0
    assert s["quadruped.max_tilt_deg"] <= 6.0                    # measured 3.5
    assert s["quadruped.track_rms_m"] <= 0.065                   # measured 0.041 (the tow begins at 7.2 s)
