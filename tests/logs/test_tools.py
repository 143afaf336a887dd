"""Log tools on small logs written in-process: info, diff, export, play, recover, CLI."""

from __future__ import annotations

import pathlib

import json
import math
import shutil
import platform

import lcm
import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader

from cabletow import msgs
from cabletow.cli_log import log_group, play_command
from cabletow.mcaplog import McapLcmWriter, iter_lcm_messages, tools
from cabletow.runtime import wire
from tests.logs import helpers

N = 300
T0_NS = 1_700_000_000_000_000_000
DT_NS = 2_000_000  # 500 Hz


def write_log(path, n=N, change=None, meta=None, chunk_size=4096):
    """A log of helpers.payload(i) at 500 Hz; ``change``: {i: (channel, data)} overrides."""
    with McapLcmWriter(path, meta or {"run": {"scenario": "indoor"}}, chunk_size=chunk_size) as w:
        for i in range(n):
            ch, data = (change or {}).get(i) or helpers.payload(i)
            w.write(ch, data, T0_NS + i * DT_NS)
    return path


@pytest.fixture
def log(tmp_path):
    return write_log(tmp_path / "a.mcap")


def test_info_reports_channels_rates_and_metadata(log):
    d = tools.info(log)
    assert d["complete"] and d["messages"] == N
    assert d["channels"]["BASE_STATE"]["count"] == 2 * N // 5
    assert d["channels"]["BASE_STATE"]["type"] == "cabletow.msgs.base_state_t"
    assert d["channels"]["SIM_CLOCK"]["rate_hz"] == pytest.approx(100.0, rel=0.01)
    assert d["duration_s"] == pytest.approx((N - 1) * DT_NS / 1e9)
    assert d["metadata"]["run"] == {"scenario": "indoor"}
    machine = d["metadata"]["cabletow.machine"]  # every log says where it was recorded
    assert machine["python"] == platform.python_version() and machine["numpy"] == np.__version__
    assert machine["cpu"] and "cpu_flags" in machine and machine["osqp"] and machine["mujoco"]
    text = tools.format_info(d)
    assert "BASE_STATE" in text and "scenario = indoor" in text
    assert f"numpy = {np.__version__}" in text and "cpu_flags = " in text


def test_info_on_unfinished_file(log, tmp_path):
    raw = log.read_bytes()
    part = tmp_path / "x.mcap.part"
    part.write_bytes(raw[: len(raw) // 2])
    d = tools.info(part)
    assert not d["complete"] and 0 < d["messages"] < N and d["notes"]


def test_diff_equal_and_copy(log, tmp_path):
    shutil.copy(log, tmp_path / "b.mcap")
    res = tools.diff(log, tmp_path / "b.mcap")
    assert res.equal and res.a_count == N
    # a second recording with other log times but the same payloads is equal too
    with McapLcmWriter(tmp_path / "c.mcap", {}) as w:
        for i in range(N):
            w.write(*helpers.payload(i), T0_NS + 5 + i * 3 * DT_NS)
    assert tools.diff(log, tmp_path / "c.mcap").equal


def test_diff_reports_first_changed_field(log, tmp_path):
    m = msgs.base_state_t()
    m.seq, m.utime, m.p = 105, 105, [0.105, 0.0, 0.4]
    b = write_log(tmp_path / "b.mcap", change={105: ("BASE_STATE", wire.encode(m))})
    res = tools.diff(log, b)
    assert not res.equal and res.index == 105
    assert "BASE_STATE" in res.message and "field p" in res.message and "0.4" in res.message


def test_diff_missing_message_and_channels(log, tmp_path):
    short = write_log(tmp_path / "short.mcap", n=N - 1)
    res = tools.diff(log, short)
    assert not res.equal and res.index == N - 1 and "B ended" in res.message
    few = write_log(tmp_path / "few.mcap", n=3)  # no STATUS / JUNK channel yet
    res = tools.diff(log, few)
    assert not res.equal and res.index is None and "STATUS_QUADRUPED_MPC" in res.message


def test_export_json_opens_with_mcap_reader(log, tmp_path):
    nan = msgs.base_state_t()
    nan.seq, nan.v = 7, [math.nan, 1.0, 2.0]
    src = write_log(tmp_path / "n.mcap", change={0: ("BASE_STATE", wire.encode(nan))})
    rep = tools.export_json(src, tmp_path / "j.mcap")
    unknown = sum(1 for i in range(N) if helpers.payload(i)[0] == helpers.UNKNOWN_PAYLOAD_CHANNEL)
    assert rep.skipped == unknown and rep.messages == N - unknown
    with open(tmp_path / "j.mcap", "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s is not None
        for ch in s.channels.values():
            assert ch.message_encoding == "json"
            sc = s.schemas[ch.schema_id]
            assert sc.encoding == "jsonschema"
            js = json.loads(sc.data)
            cls = wire.registry()[sc.name].cls
            assert list(js["properties"]) == list(cls.__slots__)
        base = json.loads(s.schemas[next(c.schema_id for c in s.channels.values()
                                         if c.topic == "BASE_STATE")].data)
        assert base["properties"]["quat"] == {"type": "array", "items": {"type": ["number", "null"]},
                                              "minItems": 4, "maxItems": 4,
                                              "description": "trunk orientation, body(FLU)->world(ENU), (w, x, y, z) [-]"}
        assert base["properties"]["foot_force"]["description"].endswith("world ENU, foot-major FR, FL, RR, RL [N]")
        assert base["properties"]["contact"]["items"] == {"type": "boolean"}
        msgs_out = [(ch.topic, json.loads(m.data)) for _, ch, m in r.iter_messages()]
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert meta["run"] == {"scenario": "indoor"} and set(meta) == {"run", "cabletow.machine"}
    first = msgs_out[0][1]
    assert first["seq"] == 7 and first["v"] == [None, 1.0, 2.0]
    status = next(d for t, d in msgs_out if t == "STATUS_QUADRUPED_MPC")
    assert status["process"] == "quadruped_mpc" and status["keys"] == ["iterations"]
    assert status["values"] == [3.0]


def test_export_lcmlog_readable_by_lcm_eventlog(log, tmp_path):
    out = tmp_path / "a.lcmlog"
    rep = tools.export_lcmlog(log, out)
    assert rep.messages == N
    ev = lcm.EventLog(str(out), "r")
    events = [(e.channel, e.data, e.timestamp) for e in ev]
    ev.close()
    assert events == [(*helpers.payload(i), (T0_NS + i * DT_NS) // 1000) for i in range(N)]


def _memq_collect():
    lc = lcm.LCM("memq://")
    got = []
    sub = lc.subscribe(".*", lambda ch, data: got.append((ch, bytes(data))))
    sub.set_queue_capacity(100_000)
    return lc, got


def test_play_republishes_in_order_on_memq(log):
    lc, got = _memq_collect()
    rep = tools.play(log, speed=0, lc=lc)
    while lc.handle_timeout(0) > 0:
        pass
    assert rep.messages == N
    assert got == [helpers.payload(i) for i in range(N)]


def test_play_keeps_timing_scaled_by_speed(log):
    """Fake clock: every publish happens at (log time - first) / speed."""
    now = [0.0]
    publish_times = []

    class FakeLc:
        def publish(self, ch, data):
            publish_times.append(now[0])

    def sleep(dt):
        now[0] += dt

    rep = tools.play(log, speed=2.0, lc=FakeLc(), clock=lambda: now[0], sleep=sleep,
                     channels=["SIM_CLOCK"])
    n = rep.messages
    assert n == N // 5
    expected = [i * 5 * DT_NS / 1e9 / 2.0 for i in range(n)]
    assert publish_times == pytest.approx(expected, abs=1e-9)


def test_recover_of_finished_file_is_lossless(log, tmp_path):
    rep = tools.recover(log, tmp_path / "r.mcap")
    assert rep.complete and rep.messages == N and rep.metadata == 2  # the run's and the machine's
    assert tools.diff(log, tmp_path / "r.mcap").equal


def test_recover_part_next_to_its_own_name_keeps_the_source(log, tmp_path):
    """``recover run.mcap.part run.mcap``: the output's temporary name is the source's name."""
    part = tmp_path / "run.mcap.part"
    data = pathlib.Path(log).read_bytes()[:-200]  # unfinished: no footer
    part.write_bytes(data)
    rep = tools.recover(part, tmp_path / "run.mcap")
    assert rep.messages > 0 and part.read_bytes() == data
    again = tools.recover(tmp_path / "run.mcap", tmp_path / "again.mcap")
    assert again.complete and again.messages == rep.messages


def test_recover_drops_only_a_corrupt_chunk(tmp_path):
    src = write_log(tmp_path / "a.mcap", chunk_size=2048)
    raw = bytearray(src.read_bytes())
    with open(src, "rb") as f:
        s = make_reader(f).get_summary()
    chunks = sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 4
    victim = chunks[2]
    mid = victim.chunk_start_offset + victim.chunk_length - 20
    raw[mid] ^= 0xFF  # flip a byte inside the compressed records of chunk 2
    (tmp_path / "bad.mcap").write_bytes(bytes(raw))
    rep = tools.recover(tmp_path / "bad.mcap", tmp_path / "fixed.mcap")
    assert rep.bad_chunks == 1 and rep.chunks == len(chunks) - 1
    got = [(m.channel, m.data) for m in iter_lcm_messages(tmp_path / "fixed.mcap")]
    allm = [helpers.payload(i) for i in range(N)]
    assert 0 < N - len(got) < N // 10
    assert all(g in allm for g in got)  # channels known from the summary, nothing garbled
    assert got[:3] == allm[:3] and got[-10:] == allm[-10:]
    # the same damage without the summary: messages whose channel record was lost are kept
    # under a placeholder channel, typed by their fingerprint
    cut = tmp_path / "bad_cut.mcap.part"
    cut.write_bytes(bytes(raw[: chunks[-1].chunk_start_offset]))
    rep = tools.recover(cut, tmp_path / "fixed2.mcap")
    assert rep.bad_chunks == 1 and rep.orphan_messages > 0
    info = tools.info(tmp_path / "fixed2.mcap")["channels"]
    placeholders = [t for t in info if t.startswith("_recovered_")]
    assert placeholders
    assert {info[t]["type"] for t in placeholders} == {"cabletow.msgs.node_status_t", ""}


def test_recover_garbage_is_an_error_not_a_crash(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    rep = tools.recover(tmp_path / "junk.mcap", tmp_path / "out.mcap")
    assert rep.messages == 0 and "bad magic" in rep.errors[0]


# -- CLI -------------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [[], ["info"], ["export"], ["recover"], ["diff"]])
def test_log_cli_help(args):
    r = CliRunner().invoke(log_group, [*args, "--help"])
    assert r.exit_code == 0 and "Usage" in r.output


def test_play_cli_help():
    r = CliRunner().invoke(play_command, ["--help"])
    assert r.exit_code == 0 and "--speed" in r.output


def test_cli_diff_exit_codes(log, tmp_path):
    b = write_log(tmp_path / "b.mcap", n=N - 1)
    runner = CliRunner()
    assert runner.invoke(log_group, ["diff", str(log), str(log)]).exit_code == 0
    r = runner.invoke(log_group, ["diff", str(log), str(b)])
    assert r.exit_code == 1 and "message #299" in r.output


def test_cli_info_export_recover(log, tmp_path):
    runner = CliRunner()
    r = runner.invoke(log_group, ["info", str(log)])
    assert r.exit_code == 0 and "SIM_CLOCK" in r.output
    r = runner.invoke(log_group, ["info", "--json", str(log)])
    assert json.loads(r.output)["messages"] == N
    r = runner.invoke(log_group, ["export", str(log), str(tmp_path / "o.lcmlog"), "--format", "lcmlog"])
    assert r.exit_code == 0 and (tmp_path / "o.lcmlog").exists()
    r = runner.invoke(log_group, ["recover", str(log), str(tmp_path / "r.mcap")])
    assert r.exit_code == 0 and f"{N} messages" in r.output


def test_cli_play_runs(log):
    r = CliRunner().invoke(play_command, [str(log), "--speed", "0", "--lcm-url", "memq://"])
    assert r.exit_code == 0 and f"published {N} messages" in r.output
    r = CliRunner().invoke(play_command, [str(log), "--speed", "-1", "--lcm-url", "memq://"])
    assert r.exit_code != 0
