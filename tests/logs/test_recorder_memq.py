"""Writer and Recorder in one process (memq://)."""

from __future__ import annotations

import threading

import lcm
import pytest
from mcap.reader import make_reader

from cabletow import msgs
from cabletow.mcaplog import McapLcmWriter, iter_lcm_messages, part_path, summary, tools
from cabletow.mcaplog.recorder import Recorder, bench_recorder_memq, recorder_url
from cabletow.runtime import wire
from tests.logs import helpers


def test_writer_uses_part_until_close(tmp_path):
    path = tmp_path / "w.mcap"
    w = McapLcmWriter(path, {"run": {"a": "1"}})
    w.write(*helpers.payload(0), 10)
    assert part_path(path).exists() and not path.exists()
    w.close()
    assert path.exists() and not part_path(path).exists()
    w.close()  # idempotent


def test_writer_flush_makes_messages_durable_before_close(tmp_path):
    w = McapLcmWriter(tmp_path / "w.mcap", {}, flush_period_s=1.0)
    for i in range(10):
        w.write(*helpers.payload(i), i)
    assert not w.maybe_flush(100.0)   # first call only starts the clock
    assert not w.maybe_flush(100.5)
    assert w.maybe_flush(101.0)
    from cabletow.mcaplog import tools

    rep = tools.recover(part_path(tmp_path / "w.mcap"), tmp_path / "r.mcap")
    assert rep.messages == 10
    w.close()


def test_writer_sequences_and_short_payload(tmp_path):
    with McapLcmWriter(tmp_path / "w.mcap", {}) as w:
        for i in range(20):
            w.write(*helpers.payload(i), 1000 + i)
        w.write("TINY", b"\x01\x02", 5000)  # shorter than a fingerprint: kept as unknown
    with open(tmp_path / "w.mcap", "rb") as f:
        seqs: dict[str, list[int]] = {}
        for _, ch, m in make_reader(f).iter_messages():
            seqs.setdefault(ch.topic, []).append(m.sequence)
            assert m.publish_time == m.log_time
    assert seqs["BASE_STATE"] == list(range(8)) and seqs["TINY"] == [0]
    s = summary(tmp_path / "w.mcap")
    assert s.channels["TINY"].schema == "unknown" and s.message_count == 21


def test_recorder_memq_counts_and_records_everything(tmp_path):
    lc = lcm.LCM("memq://")
    rec = Recorder(lc, McapLcmWriter(tmp_path / "r.mcap", {}), clock_ns=iter(range(10**6)).__next__)
    for i in range(500):
        lc.publish(*helpers.payload(i))
    while rec.received < 500:
        rec.poll(0)
    path = rec.close()
    assert rec.counts()["written"] == 500 and rec.dropped == 0
    assert [(m.channel, m.data) for m in iter_lcm_messages(path)] == [
        helpers.payload(i) for i in range(500)]


def test_a_retransmission_is_counted_not_written_again(tmp_path):
    """A repeated tick makes every process say its newest message again, byte for byte: the log
    keeps one copy, so it does not depend on how often the plant had to repeat (the load)."""
    lc = lcm.LCM("memq://")
    rec = Recorder(lc, McapLcmWriter(tmp_path / "r.mcap", {}), clock_ns=iter(range(10**6)).__next__)
    a, b = helpers.payload(1), helpers.payload(2)
    sent = [a, a, b, a, a, a]  # a again after b is a new message on a's channel if b shares it
    for channel, data in sent:
        lc.publish(channel, data)
    while rec.received < len(sent):
        rec.poll(0)
    path = rec.close()
    logged = [(m.channel, m.data) for m in iter_lcm_messages(path)]
    expected = [a, b, a] if a[0] == b[0] else [a, b]
    assert logged == expected
    assert rec.counts()["retransmissions"] == len(sent) - len(expected) and rec.dropped == 0


def test_recorder_survives_a_failing_write(tmp_path):
    class Flaky(McapLcmWriter):
        def write(self, channel, data, t, log_time=None):
            if channel == "SIM_CLOCK":
                raise OSError("disk full")
            super().write(channel, data, t, log_time)

    lc = lcm.LCM("memq://")
    rec = Recorder(lc, Flaky(tmp_path / "r.mcap", {}))
    for i in range(50):
        lc.publish(*helpers.payload(i))
    stop = threading.Event()
    while rec.received < 50:
        rec.poll(0)
    stop.set()
    rec.run(stop)  # returns at once when stopped
    rec.close()
    assert rec.dropped == 10 and rec.written == 40 and "disk full" in rec.last_error


def test_a_simulated_run_is_logged_on_the_sim_clock(tmp_path):
    """log_time = the sim time of the newest SIM_CLOCK tick (0 before the first); publish_time
    the wall clock of the receipt: durations and rates of a lockstep run read in sim time."""
    lc = lcm.LCM("memq://")
    rec = Recorder(lc, McapLcmWriter(tmp_path / "s.mcap", {}), clock_ns=lambda: 1_700_000_000_000_000_000,
                   sim_log_time=True)
    lc.publish(*helpers.payload(0))  # BASE_STATE before any tick
    for k in range(1, 4):
        clock = msgs.sim_clock_t()
        clock.utime = 2000 * k
        lc.publish("SIM_CLOCK", wire.encode(clock))
        lc.publish(*helpers.payload(5 * k))  # the same channel, a new message
    while rec.received < 7:
        rec.poll(0)
    path = rec.close()
    got = [(m.channel, m.log_time_ns, m.publish_time_ns) for m in iter_lcm_messages(path)]
    assert [t for _, t, _ in got] == [0, 2_000_000, 2_000_000, 4_000_000, 4_000_000, 6_000_000, 6_000_000]
    assert {p for _, _, p in got} == {1_700_000_000_000_000_000}
    assert tools.info(path)["duration_s"] == pytest.approx(0.006)


def test_recorder_url_adds_receive_buffer():
    assert recorder_url("udpm://239.255.76.67:7667?ttl=0").endswith("&recv_buf_size=4194304")
    assert recorder_url("memq://") == "memq://"
    assert recorder_url("udpm://x:1?recv_buf_size=5") == "udpm://x:1?recv_buf_size=5"


def test_bench_memq_returns_figures():
    r = bench_recorder_memq(2000)
    assert r["unit"] == "msg/s" and r["messages"] == 2000 and r["lost"] == 0 and r["p50"] > 0
