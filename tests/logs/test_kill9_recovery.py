"""kill -9 of a live recording: the ``*.part`` left behind recovers to a readable MCAP holding
every message published up to 1 s before the kill (issue 8, item 5).

Inside a private network namespace a driver starts two real processes: the recorder
(``python -m processes.recorder``, default flush period) and a publisher sending five channels
round-robin at 500 msg/s in all, each channel with its own increasing ``seq``, logging
``channel seq publish_time_ns`` per message to a file just before sending it (unbuffered
``os.write``: survives SIGKILL). After ~3 s of publishing the test SIGKILLs the recorder by its pid and then the whole
process group it started. ``cabletow log recover`` turns the ``.part`` into an MCAP that the
official reader (``mcap.reader.make_reader``) reads, and it must hold, byte for byte, every
message the publisher logged at least 1 s before the kill, and nothing it did not send.

Run the processes by hand: ``python -m tests.logs.test_kill9_recovery driver OUT LOG PIDS``.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from mcap.reader import make_reader

from cabletow import channels, msgs
from cabletow.runtime import netns, wire
from tests.logs import helpers

pytestmark = [
    pytest.mark.netns,
    # (not probed when this file runs as the publisher/driver process)
    pytest.mark.needs("netns"),
]

URL = helpers.URL
RATE_HZ = 500.0
RUN_S = 3.0
MAX_LOSS_S = 1.0
CHANNELS = ["BASE_STATE", "SIM_CLOCK", "LOW_STATE", "QUADROTOR_ODOM", "STATUS_KILL9_PUBLISHER"]


def payload(channel: str, seq: int, utime: int) -> bytes:
    """The message the publisher sends as number ``seq`` of ``channel`` (deterministic)."""
    cls = channels.type_of(channel)
    m = cls()
    m.seq, m.utime = seq, utime
    if cls is msgs.base_state_t:
        m.p = [0.001 * seq, -0.5, 0.3]
    elif cls is msgs.sim_clock_t:
        m.tick_us, m.realtime_factor = 2000, 1.0
    elif cls is msgs.low_state_t:
        m.q = [0.01 * (seq % 100) + k for k in range(12)]
    elif cls is msgs.odometry_pose_t:
        m.robot, m.quat, m.position_std = 1, [1.0, 0.0, 0.0, 0.0], 0.02
    elif cls is msgs.node_status_t:
        m.process, m.steps = "kill9_publisher", seq
        m.n_values, m.keys, m.values = 1, ["seq"], [float(seq)]
    return wire.encode(m)


# -- the processes (run inside the namespace) ----------------------------------------------

def publish(log_path: str, rate_hz: float) -> None:
    """Publish forever (until killed); one log line per message, written just before sending it."""
    import lcm

    lc = lcm.LCM(URL)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    seqs = dict.fromkeys(CHANNELS, 0)
    t0 = time.perf_counter()
    i = 0
    while True:
        channel = CHANNELS[i % len(CHANNELS)]
        seq = seqs[channel]
        t_ns = time.time_ns()
        data = payload(channel, seq, t_ns // 1000)
        # logged before it is sent: a kill in between leaves a logged, unsent message (newer
        # than the kill - 1 s cut, so harmless), never a recorded message missing from the log
        os.write(fd, f"{channel} {seq} {t_ns}\n".encode())
        lc.publish(channel, data)
        seqs[channel] = seq + 1
        i += 1
        delay = t0 + i / rate_hz - time.perf_counter()
        if delay > 0:
            time.sleep(delay)


def drive(out: str, log_path: str, pids_path: str) -> None:
    """Start recorder, wait for it, start the publisher, write both pids, wait to be killed."""
    rec = subprocess.Popen([sys.executable, "-m", "processes.recorder", "--out", out, "--lcm-url", URL],
                           stdout=subprocess.PIPE, text=True)
    assert rec.stdout is not None
    line = rec.stdout.readline().strip()
    if line != "recorder: ready":
        rec.kill()
        raise SystemExit(f"recorder did not start: {line!r}")
    pub = subprocess.Popen([sys.executable, "-m", "tests.logs.test_kill9_recovery", "publish",
                            log_path, str(RATE_HZ)])
    tmp = pids_path + ".tmp"
    pathlib.Path(tmp).write_text(json.dumps({"recorder": rec.pid, "publisher": pub.pid}))
    os.replace(tmp, pids_path)
    rec.wait()
    pub.wait()


# -- the test ------------------------------------------------------------------------------

def _wait_for(pred, timeout_s: float, what: str, proc: subprocess.Popen, errlog: pathlib.Path) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if proc.poll() is not None:
            raise AssertionError(f"driver exited ({proc.returncode}) before {what}: {errlog.read_text()[-3000:]}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}: {errlog.read_text()[-3000:]}")
        time.sleep(0.02)


def _read_log(path: pathlib.Path) -> list[tuple[str, int, int]]:
    out = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] in CHANNELS:  # a line cut by the kill is ignored
            out.append((parts[0], int(parts[1]), int(parts[2])))
    return out


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


@pytest.mark.timeout(180)
def test_kill_9_recorder_and_publisher_then_recover(tmp_path) -> None:
    out, pub_log, pids = tmp_path / "run.mcap", tmp_path / "published.txt", tmp_path / "pids.json"
    errlog = tmp_path / "driver.err"
    argv = [sys.executable, "-m", "tests.logs.test_kill9_recovery", "driver", str(out), str(pub_log), str(pids)]
    with open(errlog, "w") as err:
        proc = subprocess.Popen(netns.in_private_netns(argv), stdout=err, stderr=subprocess.STDOUT,
                                env=helpers.env(), cwd=helpers.ROOT, start_new_session=True)
    pgid = proc.pid  # start_new_session: the driver (exec'd by unshare/sh) leads its group
    try:
        _wait_for(pids.exists, 60, "recorder ready", proc, errlog)
        pid = json.loads(pids.read_text())
        _wait_for(lambda: pub_log.exists() and pub_log.stat().st_size > 0, 30, "first publish", proc, errlog)
        first_ns = _read_log(pub_log)[0][2]
        time.sleep(max(0.0, RUN_S - (time.time_ns() - first_ns) / 1e9))
        kill_ns = time.time_ns()
        os.kill(pid["recorder"], signal.SIGKILL)
        _kill_group(pgid)
        proc.wait(timeout=30)
    finally:
        _kill_group(pgid)
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)

    part = out.with_name(out.name + ".part")
    assert part.exists() and not out.exists(), sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(Exception):  # unfinished: no footer/summary, the official reader fails
        with open(part, "rb") as f:
            list(make_reader(f).iter_messages())

    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([sys.executable, "-c", "from cabletow.cli import main; main()", "log", "recover",
                        str(part), str(fixed)], capture_output=True, text=True, env=helpers.env(),
                       cwd=helpers.ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert fixed.exists()

    with open(fixed, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        got = [(ch.topic, msg.data, msg.log_time) for _, ch, msg in reader.iter_messages()]
    assert summary is not None and summary.statistics.message_count == len(got)

    sent = _read_log(pub_log)
    sent_at = {(c, s): t for c, s, t in sent}
    assert len(sent_at) == len(sent)
    due = {k for k, t in sent_at.items() if t <= kill_ns - MAX_LOSS_S * 1e9}
    assert len(due) >= RATE_HZ * (RUN_S - MAX_LOSS_S) * 0.8, len(due)

    recorded: dict[tuple[str, int], int] = {}
    for topic, data, log_time in got:
        msg = wire.decode(data, channels.type_of(topic), check_finite=False)  # structure, not physics
        key = (topic, int(msg.seq))
        assert key in sent_at, f"recorded a message that was never sent: {key}"
        assert data == payload(topic, key[1], int(msg.utime)), key  # byte for byte
        assert int(msg.utime) == sent_at[key] // 1000
        assert key not in recorded, f"duplicate {key}"
        recorded[key] = log_time
    missing = sorted(due - set(recorded), key=lambda k: sent_at[k])
    assert not missing, (f"{len(missing)} messages sent >= {MAX_LOSS_S} s before the kill are not in the "
                         f"recovered log, first {missing[:5]}")
    for channel in CHANNELS:  # per channel: a gap-free prefix, in publish order
        seqs = [k[1] for k in recorded if k[0] == channel]
        assert seqs == list(range(len(seqs))), channel
        times = [recorded[(channel, s)] for s in seqs]
        assert times == sorted(times)
    last_ns = max(sent_at[k] for k in recorded)
    print(f"\nkill -9: sent {len(sent)} ({len(due)} due), recovered {len(recorded)}; newest recovered message "
          f"published {(kill_ns - last_ns) / 1e9:.3f} s before the kill; recover: {r.stdout.strip()}")


if __name__ == "__main__":
    cmd, *rest = sys.argv[1:]
    if cmd == "publish":
        publish(rest[0], float(rest[1]))
    elif cmd == "driver":
        drive(*rest)
    else:
        raise SystemExit(f"unknown command {cmd}")
