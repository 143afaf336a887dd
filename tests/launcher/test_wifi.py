"""The emulated Wi-Fi's pieces without sockets: the intruder's forgeries are well-formed (so only
the MAC can tell them), its LCM multicast is what the udpm provider sends, losses are seeded."""

from __future__ import annotations

import struct

import pytest

from cabletow import channels, msgs
from cabletow.launcher import wifi
from cabletow.robot_link.exchange import EXCHANGE
from cabletow.runtime import wire


@pytest.mark.parametrize("channel", [e.channel for e in EXCHANGE])
def test_every_exchange_channel_can_be_forged_well_formed(channel: str) -> None:
    authentic = None
    if channels.type_of(channel) is msgs.predicted_trajectory_t:
        m = msgs.predicted_trajectory_t()
        m.n, m.dt, m.p, m.v = 2, 0.03, [[1.0, 2.0, 0.5], [1.1, 2.0, 0.5]], [[1.0, 0.0, 0.0]] * 2
        authentic = wire.encode(m)
    forged = wifi.forged_message(channel, authentic, 5_000_000, "quadrotor")
    if forged is None:  # nothing overheard to imitate (a response is only ever an answer)
        assert channel == "PARAM_RESPONSE"
        return
    decoded = wire.decode(wire.encode(forged), channels.type_of(channel))
    assert decoded.utime == 5_000_000
    if channel.endswith("TRAJECTORY"):
        assert decoded.p[0][0] == pytest.approx(2.5) and decoded.t0_utime == 5_000_000
    if channel == "PARAM_REQUEST":
        assert (decoded.process, decoded.name, decoded.action, decoded.value) == ("quadrotor_mpc", "traj_max_age_s", 2, 0.0)
    if channel == "MISSION_GOAL":
        assert decoded.phase == 2
    if channel == "OBSTACLES":
        assert decoded.n == 5


def test_lcm_multicast_frame_is_the_udpm_small_message() -> None:
    data = wifi.lcm_datagram("PARAM_REQUEST", b"\x01\x02", 9)
    assert data[:4] == b"LC02" and struct.unpack(">I", data[4:8]) == (9,)
    assert data[8:].split(b"\0", 1) == [b"PARAM_REQUEST", b"\x01\x02"]


def test_losses_and_delays_are_seeded_by_the_datagram() -> None:
    air = wifi.Air([], delay_s=0.05, jitter_s=0.02, loss=0.1, impair=True, seed=3, faults=[], intruder=None)
    again = wifi.Air([], delay_s=0.05, jitter_s=0.02, loss=0.1, impair=True, seed=3, faults=[], intruder=None)
    decisions = [air._decide(i.to_bytes(2, 'little')) for i in range(2000)]
    assert decisions == [again._decide(i.to_bytes(2, 'little')) for i in range(2000)]
    lost = sum(1 for gone, _ in decisions if gone) / len(decisions)
    delays = [d for gone, d in decisions if not gone]
    assert 0.08 < lost < 0.12 and 0.03 <= min(delays) and max(delays) <= 0.07
    plain = wifi.Air([], delay_s=0.05, jitter_s=0.02, loss=0.1, impair=False, seed=3, faults=[], intruder=None)
    assert all(d == (False, 0.0) for d in (plain._decide(i.to_bytes(2, 'little')) for i in range(200)))
