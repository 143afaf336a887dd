"""`cabletow sim` end to end: real processes (sim plant, toy nodes, recorder) over real LCM
multicast in private network namespaces, through the real command line."""

from __future__ import annotations

import pathlib
import signal
import subprocess
import time

import pytest
from mcap.reader import make_reader

from cabletow import channels
from cabletow.launcher import split
from cabletow.mcaplog.reader import iter_lcm_messages, read_metadata
from cabletow.runtime import wire
from tests.launcher.helpers import TOYS, fault_events, sim, sim_popen, status_pids, summary

needs_netns = pytest.mark.needs("netns")


@pytest.mark.netns
@needs_netns
def test_lockstep_toy_run_writes_a_finished_log_with_metadata(tmp_path: pathlib.Path) -> None:
    log = tmp_path / "run.mcap"
    t0 = time.monotonic()
    out = sim(["--processes", TOYS, "--duration", "2", "--log", str(log), "--set", "payload.mass=2.5",
               "toy_filter.alpha=0.5"])
    wall = time.monotonic() - t0
    assert out.returncode == 0, out.stderr[-3000:]
    assert log.exists() and not pathlib.Path(f"{log}.part").exists()
    with open(log, "rb") as f:  # the official reader, with its summary section
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        names = {m.name for m in reader.iter_metadata()}
    assert {"SIM_CLOCK", "GROUND_TRUTH", "STATUS_TOY_SOURCE", "STATUS_TOY_FILTER", "TOY_FILTERED"} <= topics
    assert {"cabletow.run", "cabletow.scenario", "cabletow.params"} <= names
    meta = read_metadata(log)
    run = meta["cabletow.run"]
    assert run["scenario"] == "indoor" and run["lockstep"] == "true" and run["interrupted"] == "false"
    assert run["faults"] == "[]" and float(run["duration_s"]) == 2.0 and run["seed"] == "0"
    assert meta["cabletow.scenario"]["payload"].startswith("{") and '"mass": 2.5' in meta["cabletow.scenario"]["payload"]
    assert '"alpha": 0.5' in meta["cabletow.params"]["toy_filter"]
    s = summary(log)
    assert s["interrupted"] is False and s["launcher.exit_code"] == 0 and s["launcher.restarts"] == 0
    assert s["sim_time_s"] == pytest.approx(2.0, abs=0.01)
    assert "launcher.completed" in out.stdout  # the table
    assert (tmp_path / "run.mcap.d" / "toy_filter.log").exists()
    # where the CPU went: per step and phase from each STATUS, per process and computer from /proc
    for p in ("toy_source", "toy_filter"):
        assert 0.0 < s[f"timing.{p}.cpu_step_ms"] < s[f"timing.{p}.cpu_other_ms"], p  # a toy's step is nothing
        assert s[f"timing.{p}.cpu_encode_ms"] > 0.0 and s[f"timing.{p}.cpu_publish_ms"] > 0.0, p
        assert 0.0 < s[f"timing.{p}.cpu_s"] < 2.0, p  # start-up (imports) not counted
    assert s["timing.toy_filter.cpu_receive_ms"] > 0.0 == s["timing.toy_source.cpu_receive_ms"]  # no inputs
    assert 0.1 < s["stack.cpu_cores.plant"] < 2.0 and s["stack.cpu_cores.recorder"] > 0.0
    assert s["stack.cpu_cores.quadruped"] == pytest.approx(s["timing.toy_source.cpu_s"] / s["sim_time_s"], abs=0.01)
    print(f"lockstep toy run, 2 s sim: {wall:.2f} s wall")


@pytest.mark.netns
@needs_netns
def test_killed_process_is_restarted_and_fault_events_are_logged(tmp_path: pathlib.Path) -> None:
    log = tmp_path / "kill.mcap"
    out = sim(["--processes", TOYS, "--duration", "4", "--log", str(log),
               "--fault", "kill:toy_filter@1", "--fault", "drop:TOY_SIGNAL:0.5@1-2"])
    assert out.returncode == 0, out.stderr[-3000:]
    assert len(status_pids(log, "toy_filter")) == 2
    assert len(status_pids(log, "toy_source")) == 1
    events = [(e.kind, e.spec) for e in fault_events(log)]
    assert ("injected", "kill:toy_filter@1") in events
    assert ("recovered", "kill:toy_filter@1") in events
    assert ("injected", "drop:TOY_SIGNAL:0.5@1-2") in events
    kill = next(e for e in fault_events(log) if e.kind == "injected" and e.spec.startswith("kill"))
    assert kill.utime >= 1_000_000 and kill.process == "launcher"
    s = summary(log)
    assert s["launcher.restarts"] == 1 and s["launcher.restart_events"][0]["process"] == "toy_filter"
    assert "restarted toy_filter" in out.stderr


@pytest.mark.netns
@needs_netns
def test_stopped_process_resumes_and_is_reported_recovered(tmp_path: pathlib.Path) -> None:
    log = tmp_path / "stop.mcap"
    out = sim(["--processes", TOYS, "--duration", "3", "--log", str(log), "--fault", "stop:toy_source@1-1.5"])
    assert out.returncode == 0, out.stderr[-3000:]
    kinds = [(e.kind, e.process) for e in fault_events(log) if e.spec == "stop:toy_source@1-1.5"]
    assert kinds == [("injected", "launcher"), ("recovered", "toy_source")]
    assert len(status_pids(log, "toy_source")) == 1  # stopped, never restarted


@pytest.mark.netns
@needs_netns
def test_sigint_mid_run_leaves_a_finished_log_marked_interrupted(tmp_path: pathlib.Path) -> None:
    log = tmp_path / "int.mcap"
    proc = sim_popen(["--processes", TOYS, "--duration", "600", "--realtime", "--log", str(log)])
    try:
        deadline = time.monotonic() + 60
        part = pathlib.Path(f"{log}.part")
        while not part.exists() and time.monotonic() < deadline:  # the recorder is up
            time.sleep(0.1)
        time.sleep(2.5)  # ... and the plant ticking for a while: on a loaded machine the
        # plant may start late, so also wait (bounded) for the log to fill up a little
        while (time.monotonic() < deadline and part.exists()
               and part.stat().st_size < 256 * 1024):
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert log.exists() and not pathlib.Path(f"{log}.part").exists()
    assert read_metadata(log)["cabletow.run"]["interrupted"] == "true"
    s = summary(log)
    assert s["interrupted"] is True and s["launcher.completed"] is False
    assert 0.5 < s["sim_time_s"] < 60
    assert sum(1 for _ in iter_lcm_messages(log, ["SIM_CLOCK"])) > 100


def test_bad_fault_spec_exits_2_with_a_message(tmp_path: pathlib.Path) -> None:
    out = sim(["--processes", TOYS, "--log", str(tmp_path / "x.mcap"), "--fault", "kill:toy_filter"])
    assert out.returncode == 2
    assert "bad fault spec 'kill:toy_filter'" in out.stderr and "kill:PROCESS@T" in out.stderr
    out = sim(["--processes", TOYS, "--log", str(tmp_path / "x.mcap"), "--fault", "kill:quadruped_mpc@3"])
    assert out.returncode == 2 and "not a launched process" in out.stderr
    out = sim(["--processes", TOYS, "--log", str(tmp_path / "x.mcap"), "--set", "no.such.key=1"])
    assert out.returncode == 2 and "unknown --set key" in out.stderr
    assert not (tmp_path / "x.mcap").exists()


def _ours(pid: int) -> list[str]:
    return [n for n in split.netns_names() if n.startswith(f"ctw{pid}-")]


@pytest.mark.netns
@pytest.mark.needs("split")
def test_split_carries_robot_traffic_over_the_degraded_link_and_cleans_up(tmp_path: pathlib.Path) -> None:
    log = tmp_path / "split.mcap"
    backend = "netem" if split.netem_available() else "relay"
    proc = sim_popen(["--processes", TOYS, "--duration", "5", "--split", "--log", str(log),
                      "--set", "link.delay_ms=20", "link.jitter_ms=5", "link.loss=0.1",
                      "--fault", "stop:quadrotor_link@2-3.5"])
    names = ("plant", "quadruped", "quadrotor", "wifi", "intruder")
    seen_ns: list[str] = []
    qdisc, addrs = "", ""
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if len(_ours(proc.pid)) == len(names) and not seen_ns:
                seen_ns = _ours(proc.pid)
                time.sleep(0.3)
                qdisc = subprocess.run(["tc", "-n", f"ctw{proc.pid}-wifi", "qdisc", "show"],
                                       capture_output=True, text=True).stdout
                addrs = subprocess.run(["ip", "-n", f"ctw{proc.pid}-quadrotor", "-4", "addr", "show"],
                                       capture_output=True, text=True).stdout
                break
            time.sleep(0.05)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-3000:]
    assert sorted(seen_ns) == sorted(f"ctw{proc.pid}-{s}" for s in names)
    assert split.QUADROTOR_IP in addrs and split.WIFI_ADDRESSES["quadrotor"] in addrs
    assert _ours(proc.pid) == []  # every namespace (and with them veths and bridges) is gone
    s = summary(log)
    assert s["launcher.split"] is True and s["link.backend"] == backend
    assert s["link.delay_ms"] == 20 and s["link.loss"] == 0.1
    assert {"quadruped_link", "quadrotor_link"} <= set(s["launcher.processes"])
    if backend == "netem":
        assert "netem" in qdisc and "delay 20ms" in qdisc
    # every robot-to-robot datagram crossed the access point, nothing else did
    there = s["link.wifi.quadruped_to_quadrotor.channels"]
    assert there.get("TOY_SIGNAL", 0) > 300 and "SIM_CLOCK" not in there and "GROUND_TRUTH" not in there
    if backend == "relay":  # the access point applies the loss and the delay itself
        sent, lost = s["link.wifi.quadruped_to_quadrotor.datagrams"], s["link.wifi.quadruped_to_quadrotor.dropped"]
        assert 0.05 < lost / sent < 0.15
        assert 18.0 < s["link.wifi.quadruped_to_quadrotor.mean_delay_ms"] < 30.0
    # both links authenticated each other; nothing forged, replayed or malformed on this Wi-Fi
    # (stale ones there are: the frozen link, resumed, first steps through the sim ticks it missed)
    for reason in ("forged", "replayed", "malformed"):
        assert s[f"link.rejected.{reason}"] == 0, reason
    # the quadrotor's link frozen for 1.5 s: its peer says so after peer_timeout_s (1 s), and
    # says so again when it is back
    events = [(e.kind, e.utime / 1e6) for e in fault_events(log) if e.process == "quadruped_link"]
    assert [k for k, _ in events] == ["detected", "recovered"], events
    assert 2.95 <= events[0][1] <= 3.2 and 3.45 <= events[1][1] <= 3.8
    assert s["link.quadruped_link.peer_timeouts"] == 1
    # the filter (quadrotor namespace) heard the source (quadruped namespace) across the link
    from cabletow import msgs
    from tests.runtime.toy_nodes import FILTERED
    ys = [msgs.odometry_pose_t.decode(m.data).p[0] for m in iter_lcm_messages(log, [FILTERED])]
    assert len(ys) > 100 and max(abs(y) for y in ys) > 0.1
    meta = read_metadata(log)
    assert meta["cabletow.link"]["delay_ms"] == "20" and meta["cabletow.link"]["backend"] == backend


@pytest.mark.netns
@pytest.mark.needs("split")
def test_split_netem_backend_refused_clearly_without_kernel_netem(tmp_path: pathlib.Path) -> None:
    if split.netem_available():
        pytest.skip("this kernel has netem")
    proc = sim_popen(["--processes", TOYS, "--duration", "1", "--split", "--log", str(tmp_path / "n.mcap"),
                      "--set", "link.backend=netem"])
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "no netem qdisc" in err
    assert _ours(proc.pid) == []


@pytest.mark.netns
@pytest.mark.slow
@needs_netns
def test_full_stack_short_lockstep_run(tmp_path: pathlib.Path) -> None:
    from cabletow import nodes
    from cabletow.mcaplog import tools
    log = tmp_path / "full.mcap"
    out = sim(["indoor", "--duration", "3", "--log", str(log)], timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    for p in nodes.CONTROL_PROCESSES:
        assert len(status_pids(log, p)) == 1, p
    # the log is on the sim clock: a 3 s run lasts 3 s and BASE_STATE comes at 500 Hz (it
    # said 14.8 s and 112 Hz on the wall clock of a lockstep run)
    info = tools.info(log)
    assert info["duration_s"] == pytest.approx(3.0, abs=0.05)
    assert info["channels"]["BASE_STATE"]["rate_hz"] == pytest.approx(500.0, rel=0.01)
    assert "of sim time" in tools.format_info(info)
    s = summary(log)
    assert s["completed"] is True and s["mission.succeeded"] is False  # 3 s: not the mission
    # every message is logged before anyone reacts to it: each node replays from the log
    from cabletow.replay import replay
    results = {r.node: r for r in replay(str(log))}
    assert sorted(results) == sorted(nodes.CONTROL_PROCESSES)
    for name, r in results.items():
        assert r.ok and r.steps > 0, f"{name}: {r.mismatches[:1]}"


@pytest.mark.netns
@pytest.mark.slow
@needs_netns
def test_a_killed_estimator_or_px4_link_rejoins_the_tick_it_missed(tmp_path: pathlib.Path) -> None:
    # The plant repeats the tick's LOW_STATE and telemetry with its clock while it waits, and
    # the new estimator waits for its MPC's last trajectory: each newcomer steps the tick it
    # missed (the estimator from where the robot was predicted to be), nobody times out or
    # steps without it, and the trot and the flight go on.
    from cabletow import msgs
    log = tmp_path / "kill.mcap"
    out = sim(["indoor", "--duration", "9.5", "--log", str(log), "--fault", "kill:quadruped_estimator@8",
               "--fault", "kill:px4_link@8.5"], timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    s = summary(log)
    assert s["launcher.restarts"] == 2
    assert len(status_pids(log, "quadruped_estimator")) == 2 and len(status_pids(log, "px4_link")) == 2
    assert not s["quadruped.fell"] and s["quadruped.max_tilt_deg"] < 5.0 and not s["quadrotor.crashed"]
    last = {}
    for m in iter_lcm_messages(log, [f"STATUS_{p.upper()}" for p in
                                     ("quadruped_estimator", "quadruped_wbc", "quadrotor_mpc", "quadrotor_observer")]):
        last[m.channel] = msgs.node_status_t.decode(m.data)
    est = last["STATUS_QUADRUPED_ESTIMATOR"]
    assert dict(zip(est.keys, est.values))["started_from_prediction"] == 1.0
    assert {c: st.lockstep_timeouts for c, st in last.items()} == dict.fromkeys(last, 0)


@pytest.mark.netns
@pytest.mark.slow
@needs_netns
def test_full_stack_lockstep_runs_are_identical_message_for_message(tmp_path: pathlib.Path) -> None:
    import collections

    duration_s, tail_s = 1.5, 0.1

    def payloads(log: pathlib.Path) -> dict[str, list[tuple[int, bytes]]]:
        """Per channel, (stamp, payload) in log order, up to the shutdown tail (where a process
        may be stopped before its last step), a tick's repeats (the plant repeats a tick it
        waits long for, and every node then says its last thing again) counted once."""
        out: dict[str, list[tuple[int, bytes]]] = collections.defaultdict(list)
        for m in iter_lcm_messages(log):
            if m.channel.startswith("STATUS_") or m.channel == "LCM_SELF_TEST":  # pids, timings
                continue
            stamp = wire.stamp_of(m.data, channels.type_of(m.channel))
            if stamp is None or stamp > (duration_s - tail_s) * 1e6:
                continue
            if out[m.channel] and out[m.channel][-1][1] == m.data:
                continue
            out[m.channel].append((stamp, m.data))
        return out

    runs = []
    for k in range(2):
        log = tmp_path / f"det{k}.mcap"
        out = sim(["indoor", "--duration", str(duration_s), "--log", str(log), "--seed", "4"], timeout=600)
        assert out.returncode == 0, out.stderr[-3000:]
        runs.append(payloads(log))
    assert runs[0].keys() == runs[1].keys() and "QUADRUPED_TRAJECTORY" in runs[0]
    first_differences = []
    for channel, a in runs[0].items():
        b = runs[1][channel]
        k = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        if k < max(len(a), len(b)):
            first_differences.append((min(a[k:k + 1] + b[k:k + 1])[0] / 1e6, channel, k, len(a), len(b)))
    assert not first_differences, sorted(first_differences)[:5]  # (t [s], channel, index, lengths)
