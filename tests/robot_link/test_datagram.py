"""The link datagram: layout, signature, and each reason a receiver refuses one."""

from __future__ import annotations

import hashlib
import hmac
import os

import pytest

from cabletow.robot_link import datagram as D

KEY = bytes(range(32))
PEER = D.SIDES.index("quadrotor")


def make(seq: int = 100, stamp: int = 1_000_000, channel: str = "QUADROTOR_TRAJECTORY", payload: bytes = b"xyz",
         key: bytes = KEY, sender: int = PEER) -> bytes:
    return D.sign(key, D.Datagram(sender, D.DATA if channel else D.HEARTBEAT, seq, stamp, 0, 0, channel, payload))


def receiver(started_us: int = 0) -> D.Receiver:
    return D.Receiver(KEY, PEER, max_skew_us=500_000, started_us=started_us)


def test_layout_and_mac_match_the_documented_format() -> None:
    data = make(seq=7, stamp=123, channel="AB", payload=b"\x01\x02")
    assert data[:4] == b"CTL1" and data[4] == PEER and data[5] == D.DATA
    assert int.from_bytes(data[6:14], "big") == 7 and int.from_bytes(data[14:22], "big", signed=True) == 123
    assert data[34] == 2 and data[35:37] == b"AB" and data[37:39] == b"\x01\x02"
    assert len(data) == D.HEADER.size + 2 + 2 + 32
    assert data[-32:] == hmac.new(KEY, data[:-32], hashlib.sha256).digest()
    d = D.parse(data)
    assert (d.seq, d.stamp_us, d.channel, d.payload) == (7, 123, "AB", b"\x01\x02")


def test_an_authentic_fresh_datagram_is_accepted_once() -> None:
    r = receiver()
    d = r.check(make(), now_us=1_000_000)
    assert isinstance(d, D.Datagram) and d.payload == b"xyz"
    assert r.check(make(), now_us=1_000_000) is D.Reject.REPLAYED


@pytest.mark.parametrize("data, reason", [
    (b"", D.Reject.MALFORMED),
    (b"CTL1" + bytes(40), D.Reject.MALFORMED),                          # too short for a header and a MAC
    (b"XXXX" + make()[4:], D.Reject.MALFORMED),                         # not our magic
    (make(sender=D.SIDES.index("quadruped")), D.Reject.MALFORMED),      # our own side, not the peer
    (make()[:5] + b"\x07" + make()[6:], D.Reject.MALFORMED),             # no such kind
])
def test_malformed(data: bytes, reason: D.Reject) -> None:
    assert receiver().check(data, now_us=1_000_000) is reason


def test_a_channel_length_running_into_the_mac_is_malformed() -> None:
    data = bytearray(make())
    data[34] = 200
    assert receiver().check(bytes(data), 1_000_000) is D.Reject.MALFORMED


def test_forged_wrong_key_no_key_or_one_flipped_bit() -> None:
    r = receiver()
    assert r.check(make(key=os.urandom(32)), 1_000_000) is D.Reject.FORGED
    unsigned = make()[:-32] + bytes(32)
    assert r.check(unsigned, 1_000_000) is D.Reject.FORGED
    flipped = bytearray(make())
    flipped[-40] ^= 0x01  # a payload bit
    assert r.check(bytes(flipped), 1_000_000) is D.Reject.FORGED
    # a forgery never moves the window: the authentic datagram with that seq still gets in
    assert isinstance(r.check(make(), 1_000_000), D.Datagram)


def test_stale_against_the_skew_bound_and_the_receivers_start() -> None:
    r = receiver(started_us=10_000_000)
    now = 20_000_000
    assert r.check(make(seq=1, stamp=now - 600_000), now) is D.Reject.STALE  # 0.6 s old
    assert r.check(make(seq=2, stamp=now + 600_000), now) is D.Reject.STALE  # 0.6 s ahead
    assert isinstance(r.check(make(seq=3, stamp=now - 400_000), now), D.Datagram)
    # within the skew but stamped before this receiver started: refused (no window then)
    assert r.check(make(seq=4, stamp=10_000_000 - 1), 10_000_000 + 100_000) is D.Reject.STALE


def test_replay_window_slides_and_takes_late_but_new_sequence_numbers() -> None:
    w = D.ReplayWindow(size=64)
    for seq in (10, 12, 11, 80):
        assert w.check(seq)
        w.accept(seq)
    assert not w.check(80) and not w.check(12)  # seen
    assert w.check(79) and w.check(20)           # inside the window, not seen
    assert not w.check(16)                       # 64 below the top: older than the window
    w.accept(79)
    assert not w.check(79)


def test_replay_window_across_restarts() -> None:
    now = 50_000_000
    r = receiver()
    before = [make(seq=1_000 + i, stamp=now) for i in range(5)]
    for data in before:
        assert isinstance(r.check(data, now), D.Datagram)
    # the sender restarts: its counter starts from its clock in us, far above the old one
    after = make(seq=1_000 + 3_000_000, stamp=now + 3_000_000)
    assert isinstance(r.check(after, now + 3_000_000), D.Datagram)
    assert all(r.check(d, now + 3_000_000) in (D.Reject.REPLAYED, D.Reject.STALE) for d in before)
    # the receiver restarts (empty window): what was recorded before its start is stale
    r2 = receiver(started_us=now + 3_100_000)
    for d in before + [after]:
        assert r2.check(d, now + 3_100_000) is D.Reject.STALE


def test_bench_entries_run_and_report_per_message() -> None:
    from cabletow.robot_link.bench import bench_link
    out = bench_link(n=400)
    assert set(out) == {"link.sign", "link.verify"}
    for entry in out.values():
        assert 0 < entry["p50"] <= entry["p99"] and entry["unit"] == "us" and entry["datagram_bytes"] > 500
