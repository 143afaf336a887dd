"""The whole product as a user runs it: `cabletow sim` with every process of both robots, the
plant and the recorder as separate processes over LCM, lockstep, in a private network
namespace. Each threshold sits near the figure measured for that run (the figure, its ratio
or margin, in the comment beside it), so that a 2x regression, or an observer switched off,
fails here and not first in the field.

Figures: AMD EPYC (AVX2), 2 cores, 2026-12-21 (elastic cables, the emulated PX4's errors on). Lockstep runs are deterministic, so the same
code gives the same figures on a loaded machine; across CPUs they agree to rounding.
"""

from __future__ import annotations

import pytest

from cabletow import nodes
from cabletow.mcaplog.reader import iter_lcm_messages
from tests.launcher.helpers import sim_runs

pytestmark = [pytest.mark.slow, pytest.mark.netns, pytest.mark.needs("netns")]

PAYLOAD_S = 24.0  # take-off, form-up (to 7.4 s), the 4 m tow with the 2 kg added at 15 s (to 21.8 s), stop


FAULTS = ["corrupt:*:0.05@6-9", "nan:BASE_STATE@10", "drop:*:0.1@11-14", "delay:*:20@15-17"]

SPLIT_S = 16.0
SPLIT_FAULTS = ["forge:QUADRUPED_TRAJECTORY@5-9", "forge:PARAM_REQUEST@5-9", "replay:QUADROTOR_TRAJECTORY@9-11"]

RUNS = {
    "on": ["payload", "--duration", str(PAYLOAD_S)],
    "off": ["payload", "--duration", str(PAYLOAD_S), "--set", "observer.enabled=false"],
    "faults": ["indoor", "--duration", "20", *sum((["--fault", f] for f in FAULTS), [])],
    "split": ["indoor", "--split", "--duration", str(SPLIT_S), "--set", "link.delay_ms=50", "link.jitter_ms=20",
              "link.loss=0.1", *sum((["--fault", f] for f in SPLIT_FAULTS), [])],
}
"""The `payload` tow with the observers and without, `indoor` under message faults, and `indoor`
with each robot in its own namespace, over a bad Wi-Fi with an intruder on it."""


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, dict]:
    """The three runs at once, each in its own network namespace: lockstep makes each one's
    messages the same however the machine is shared, and together they keep both cores busy."""
    return sim_runs(RUNS, tmp_path_factory.mktemp("missions"))


@pytest.fixture(scope="module")
def payload_runs(runs) -> tuple[dict, dict]:
    return runs["on"], runs["off"]


def assert_nothing_lost(s: dict) -> None:
    """Every process stepped every tick with its inputs: no lockstep time-out, no exception,
    no restart; the recorder dropped nothing."""
    for p in nodes.CONTROL_PROCESSES:
        assert s[f"timing.{p}.lockstep_timeouts"] == 0, p
        assert s[f"timing.{p}.exceptions"] == 0, p
        assert s[f"timing.{p}.restarts"] == 0, p
    assert s["messages.dropped"] == 0 and s["launcher.restarts"] == 0


def test_payload_tow_holds_the_measured_figures(payload_runs) -> None:
    s, _ = payload_runs
    assert s["completed"] and s["launcher.reason"] == "completed"
    assert s["sim_time_s"] == pytest.approx(PAYLOAD_S, abs=0.05)
    assert not s["quadruped.fell"] and not s["quadrotor.crashed"]
    assert s["towing.end_s"] - s["towing.start_s"] >= 12.0     # measured 14.5 s: it really towed
    assert s["quadruped.track_rms_m"] <= 0.030                   # measured 0.0148
    assert s["quadrotor.formation_rms_m"] <= 0.045               # measured 0.0236
    assert s["quadruped.max_tilt_deg"] <= 1.2                    # measured 0.60
    assert s["payload.final_error_m"] <= 0.03                    # measured 0.0056
    assert s["min_separation_m"] >= 1.2                          # measured 1.288 (margin 0.09 m)
    assert s["observer.quadrotor_relative_error"] <= 0.33        # measured 0.165
    assert s["observer.quadruped_relative_error"] <= 0.9         # measured 0.63 (1.0 = an observer reading 0)
    # against each observer's own filter run on the true force (cabletow/observers/figures.py)
    assert s["observer.quadruped_implementation_error"] <= 0.17  # measured 0.084 (issue 19: <= 0.25)
    assert s["observer.quadruped_bias_n"] <= 0.6                 # measured 0.32 N (issue 19: <= 0.5 N here)
    assert s["observer.quadrotor_implementation_error"] <= 0.23  # measured 0.116 (the 2 kg landing at 15 s; noisy telemetry)
    assert s["messages.decode_errors"] == 0
    assert_nothing_lost(s)
    for ch in ("QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY"):  # the robots heard each other throughout
        assert s[f"exchange.{ch}.count"] > 700 and s[f"exchange.{ch}.max_gap_s"] <= 0.031


def test_the_observers_earn_their_place(payload_runs) -> None:
    """The same tow without the observers (estimates held at zero): the quadruped falls behind
    its reference and the quadrotor sags out of formation."""
    on, off = payload_runs
    assert not off["quadruped.fell"] and not off["quadrotor.crashed"]
    assert off["observer.quadruped_relative_error"] == 1.0 and off["observer.quadrotor_relative_error"] == 1.0
    track = off["quadruped.track_rms_m"] / on["quadruped.track_rms_m"]
    formation = off["quadrotor.formation_rms_m"] / on["quadrotor.formation_rms_m"]
    print(f"observers off / on: track {track:.2f}x, formation {formation:.2f}x")
    assert track >= 1.5       # measured 0.0326 / 0.0148 = 2.20
    assert formation >= 1.3   # measured 0.0399 / 0.0236 = 1.69


def test_message_faults_on_every_channel_of_the_real_stack(runs) -> None:
    """5 % garbled payloads on every channel for 3 s, a NaN burst, 10 % loss on every channel for
    3 s, 20 ms delay on every channel for 2 s, during the tow: every bad payload rejected and
    counted, nobody crashes, and the robots keep tracking."""
    s = runs["faults"]
    assert s["completed"] and not s["quadruped.fell"] and not s["quadrotor.crashed"]
    assert s["messages.decode_errors"] >= 360                   # measured 722 (half: a rejection stopped counting)
    assert s["quadruped.track_rms_m"] <= 0.035                  # measured 0.0175
    assert s["quadrotor.formation_rms_m"] <= 0.051              # measured 0.0255
    assert s["quadruped.max_tilt_deg"] <= 4.9                   # measured 2.47
    assert s["min_separation_m"] >= 1.2                         # measured 1.288
    assert s["messages.dropped"] == 0
    injected = {f["spec"] for f in s["faults"] if f.get("injected_at_s") is not None}
    assert injected == set(FAULTS)
    for p in nodes.CONTROL_PROCESSES:
        assert s[f"timing.{p}.exceptions"] == 0 and s[f"timing.{p}.restarts"] == 0, p


@pytest.mark.needs("split")
def test_split_robots_over_a_bad_wifi_with_an_intruder(runs) -> None:
    """Each robot's processes in its own namespace, their links over an emulated Wi-Fi with
    50 +- 20 ms and 10 % loss; an intruder forges trajectories and parameter changes for 4 s and
    replays captured trajectories for 2 s. (A silent peer: tests/launcher/test_sim.py.)"""
    s = runs["split"]
    assert s["completed"] and not s["quadruped.fell"] and not s["quadrotor.crashed"]
    assert s["quadrotor.formation_rms_m"] <= 0.055              # measured 0.0277
    assert s["quadruped.track_rms_m"] <= 0.035                  # measured 0.0179
    assert s["min_separation_m"] >= 1.2                         # measured 1.288
    # every forgery and every replay refused and counted; the multicast ones reached no bus
    assert s["link.intruder.forged_unicast"] >= 150 and s["link.intruder.replayed"] >= 55   # measured 204, 74
    assert s["link.rejected.forged"] == s["link.intruder.forged_unicast"]
    assert s["link.rejected.replayed"] + s["link.rejected.stale"] == s["link.intruder.replayed"]
    assert s["link.rejected.malformed"] == 0
    # no parameter changed: every node answers a request it obeys, and none answered
    assert not list(iter_lcm_messages(s["log"], ["PARAM_RESPONSE"]))
    # only what the other robot needs crossed: <= 5 % of what multicast over the Wi-Fi carried
    # (83,393 and 24,253 datagrams in 40 s)
    assert s["link.wifi.quadruped_to_quadrotor.datagrams_per_s"] <= 0.05 * 83_393 / 40   # measured 44.4
    assert s["link.wifi.quadrotor_to_quadruped.datagrams_per_s"] <= 0.05 * 24_253 / 40   # measured 26.0
    assert set(s["link.wifi.quadruped_to_quadrotor.channels"]) <= {"QUADRUPED_TRAJECTORY", "OBSTACLES",
                                                                    "MISSION_GOAL"}
    assert s["link.quadruped_link.peer_timeouts"] == 0 and s["link.quadrotor_link.peer_timeouts"] == 0
