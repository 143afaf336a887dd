"""Publisher process -> recorder process over UDP multicast in a private network namespace."""

from __future__ import annotations

import json
import pathlib

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.data_stream import ReadDataStream
from mcap.stream_reader import breakup_chunk

from cabletow import channels, msgs
from cabletow.mcaplog import iter_lcm_messages, read_metadata, tools
from cabletow.runtime import wire
from tests.logs import helpers

pytestmark = [
    pytest.mark.netns,
    pytest.mark.needs("netns"),
]

N_MESSAGES = 4000
RATE_HZ = 4000.0


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("rec")
    out, res = d / "run.mcap", d / "result.json"
    helpers.run_in_netns("record", str(out), str(N_MESSAGES), str(RATE_HZ), str(res))
    result = json.loads(res.read_text())
    return {"path": out, **result}


def test_recorder_exits_cleanly_and_finishes_file(recorded):
    assert recorded["rc"] == 0
    counts = json.loads(recorded["tail"].strip().splitlines()[-1])
    assert counts["received"] == counts["written"] == N_MESSAGES
    assert counts["dropped"] == 0
    assert recorded["path"].exists()
    assert not recorded["path"].with_name("run.mcap.part").exists()


def test_log_follows_lcm_in_mcap_convention(recorded):
    with open(recorded["path"], "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None
    topics = {ch.topic: ch for ch in s.channels.values()}
    assert set(topics) == {"BASE_STATE", "SIM_CLOCK", "STATUS_QUADRUPED_MPC",
                           helpers.UNKNOWN_PAYLOAD_CHANNEL}
    for topic, ch in topics.items():
        assert ch.message_encoding == "lcm"
        schema = s.schemas[ch.schema_id]
        assert schema.encoding == "lcm"
        if topic == helpers.UNKNOWN_PAYLOAD_CHANNEL:
            assert schema.name == "unknown" and schema.data == b""
            assert ch.metadata["fingerprint"] == "0102030405060708"
            continue
        mt = wire.message_type(channels.type_of(topic))
        assert schema.name == mt.name
        assert schema.data.decode() == mt.source
        assert ch.metadata["fingerprint"] == mt.fingerprint.hex()
    assert s.chunk_indexes and all(c.compression == "zstd" for c in s.chunk_indexes)


def test_every_message_recorded_in_order_with_metadata(recorded):
    got = list(iter_lcm_messages(recorded["path"]))
    expected = [helpers.payload(i) for i in range(N_MESSAGES)]
    assert [(m.channel, m.data) for m in got] == expected
    times = [m.log_time_ns for m in got]
    assert times == sorted(times)
    meta = read_metadata(recorded["path"])
    assert meta["run"] == {"scenario": "indoor", "payload.mass": "1.5"}
    assert meta["recorder"]["lcm_url"] == helpers.URL
    decoded = msgs.base_state_t.decode(got[0].data)
    assert decoded.seq == 0


def _messages_of_complete_chunks(path: pathlib.Path, cut: int) -> list[tuple[str, bytes]]:
    """Independent oracle: the messages of every chunk that ends before byte ``cut``."""
    raw = path.read_bytes()
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None
    topics = {cid: ch.topic for cid, ch in s.channels.items()}
    out = []
    for ci in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if ci.chunk_start_offset + ci.chunk_length > cut:
            break
        body = raw[ci.chunk_start_offset + 9: ci.chunk_start_offset + ci.chunk_length]
        import io

        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        out += [(topics[r.channel_id], r.data) for r in breakup_chunk(chunk)
                if isinstance(r, Message)]
    return out


def test_recover_file_cut_at_70_percent(recorded, tmp_path):
    raw = recorded["path"].read_bytes()
    cut = int(len(raw) * 0.7)
    src = tmp_path / "cut.mcap.part"
    src.write_bytes(raw[:cut])
    with pytest.raises(Exception):
        with open(src, "rb") as f:
            list(make_reader(f).iter_messages())  # the official reader gives up on it
    rep = tools.recover(src, tmp_path / "fixed.mcap")
    expected = _messages_of_complete_chunks(recorded["path"], cut)
    assert len(expected) > N_MESSAGES // 2
    got = [(m.channel, m.data) for m in iter_lcm_messages(tmp_path / "fixed.mcap")]
    assert got == expected
    assert got == [(c, d) for c, d in (helpers.payload(i) for i in range(len(got)))]
    assert rep.messages == len(expected) and not rep.complete and rep.bad_chunks == 0
    assert read_metadata(tmp_path / "fixed.mcap")["run"]["scenario"] == "indoor"
    with open(tmp_path / "fixed.mcap", "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics.message_count == len(expected)


def test_kill_9_leaves_recoverable_part_losing_at_most_1s(tmp_path):
    out, res = tmp_path / "killed.mcap", tmp_path / "res.json"
    helpers.run_in_netns("kill", str(out), "1000", "2.5", str(res))
    r = json.loads(res.read_text())
    assert r["rc"] == -9
    part = tmp_path / "killed.mcap.part"
    assert part.exists() and not out.exists()
    rep = tools.recover(part, tmp_path / "fixed.mcap")
    got = list(iter_lcm_messages(tmp_path / "fixed.mcap"))
    assert rep.messages == len(got) > 0
    seqs = [wire.decode(m.data, check_finite=False).seq for m in got if m.channel != helpers.UNKNOWN_PAYLOAD_CHANNEL]
    assert seqs == sorted(seqs)
    assert [(m.channel, m.data[:8]) for m in got][:3] == [
        (c, d[:8]) for c, d in (helpers.payload(i) for i in range(3))]
    last_utime = max(wire.decode(m.data, check_finite=False).utime for m in got
                     if m.channel != helpers.UNKNOWN_PAYLOAD_CHANNEL)
    assert last_utime >= r["kill_us"] - 1_000_000, (r["kill_us"] - last_utime) / 1e6


def test_bench_recorder_throughput_runs_and_reports():
    from cabletow.mcaplog.recorder import bench_recorder_throughput

    r = bench_recorder_throughput(rate_hz=2000.0, duration_s=0.5)
    assert r["unit"] == "msg/s" and r["messages"] + r["lost"] == 1000
    assert r["lost"] == 0 and r["p50"] > 0
