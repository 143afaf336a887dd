"""The launcher's pure parts, the plant's fault option and the runner's remote channels."""

from __future__ import annotations

import json
import struct
import time

import lcm
import pytest

from cabletow import msgs
from cabletow.launcher import settings, stack
from cabletow.launcher.bench_stack import window_factors
from cabletow.launcher.settings import ConfigError, build_config
from cabletow.runtime import faults as F
from cabletow.runtime.runner import REMOTE_CHANNELS_ENV, LcmRunner, remote_channels


def cfg(**kw):
    kw.setdefault("log_path", "/tmp/x.mcap")
    kw.setdefault("processes", "toy_source,toy_filter")
    return build_config(kw.pop("scenario", "indoor"), **kw)


def test_set_keys_route_to_scenario_nodes_and_link() -> None:
    c = cfg(sets=["payload.mass=3.5", "toy_filter.alpha=0.7", "link.delay_ms=50", "link.jitter_ms=20",
                  "link.loss=0.1"], split=True, seed=7)
    assert c.scenario_sets == {"payload.mass": "3.5", "seed": "7"}
    assert c.scenario_dict["payload"]["mass"] == 3.5 and c.seed == 7
    links = dict.fromkeys(("quadruped_link", "quadrotor_link"), {"extra_channels": "TOY_FILTERED,TOY_SIGNAL"})
    assert c.node_sets == {"toy_filter": {"alpha": "0.7"}, **links}  # the toys' channels cross the links too
    assert json.loads(c.node_params["toy_filter"])["alpha"] == 0.7
    assert (c.link.delay_ms, c.link.jitter_ms, c.link.loss) == (50.0, 20.0, 0.1)
    assert c.lcm_url.endswith("ttl=1")
    assert settings.from_json(c.to_json()) == c


@pytest.mark.parametrize("sets, fault, match", [
    (["nope=1"], None, "unknown --set key"),
    (["toy_filter.nope=1"], None, "unknown --set key .toy_filter.nope."),
    (["payload.mass=heavy"], None, "bad value"),
    (["link.loss=2"], None, "out of range"),
    ([], "drop:X@1", "bad fault spec"),
    ([], "stop:toy_filter@3-2", "ends before it starts"),
    ([], "kill:quadruped_wbc@1", "not a launched process"),
])
def test_bad_command_lines_raise_config_errors(sets, fault, match) -> None:
    with pytest.raises(ConfigError, match=match):
        cfg(sets=sets, faults=[fault] if fault else [])


def test_the_a1_protocol_interface_adds_unitree_link_and_the_plant_waits_for_it() -> None:
    c = build_config("indoor", log_path="/tmp/x.mcap", sets=["quadruped.interface=unitree_udp"],
                     faults=["kill:unitree_link@3"])
    assert c.processes[-1] == "unitree_link" and c.sides["unitree_link"] == "quadruped"
    assert c.scenario_dict["quadruped"]["interface"] == "unitree_udp"
    plant = stack.plant_spec(c).argv
    assert "--no-wait-low-cmd" not in plant and "quadruped.interface=unitree_udp" in plant
    without_wbc = build_config("indoor", log_path="/tmp/x.mcap", sets=["quadruped.interface=unitree_udp"],
                               processes="quadruped_estimator")
    assert "unitree_link" not in without_wbc.processes and "--no-wait-low-cmd" in stack.plant_spec(without_wbc).argv
    assert "unitree_link" not in build_config("indoor", log_path="/tmp/x.mcap").processes
    with pytest.raises(ConfigError, match="quadruped.interface = can is not one of lcm, unitree_udp"):
        build_config("indoor", log_path="/tmp/x.mcap", sets=["quadruped.interface=can"])


def test_processes_sides_and_default_list() -> None:
    names, sides = settings.parse_processes("toy_source@quadrotor,toy_filter")
    assert names == ("toy_source", "toy_filter") and sides == {"toy_source": "quadrotor", "toy_filter": "quadrotor"}
    names, sides = settings.parse_processes(None)
    assert names[0] == "quadruped_estimator" and sides["px4_link"] == "quadrotor" and len(names) == 7
    with pytest.raises(ConfigError):
        settings.parse_processes("toy_source@moon")


def test_command_lines_and_environment() -> None:
    c = cfg(faults=["drop:TOY_SIGNAL:0.5@1-2", "push:0,40,0:0.3@1", "mavlink-loss@2-3", "kill:toy_filter@1"],
            split=True, seed=3)
    plant = stack.plant_spec(c, None, "0.0.0.0:14580", "10.213.0.3:14540").argv
    assert "--lockstep" in plant and "--no-wait-low-cmd" in plant and "--no-wait-mavlink" in plant
    assert plant.count("--fault") == 2 and "push:0,40,0:0.3@1" in plant and "mavlink-loss@2-3" in plant
    assert plant[plant.index("--px4-remote") + 1] == "10.213.0.3:14540"
    filt = stack.control_spec(c, "toy_filter", "ns-b")
    assert filt.argv[:4] == ["ip", "netns", "exec", "ns-b"] and filt.restart
    env = json.loads(filt.env[F.ENV])
    assert env["seed"] == 3 and [f["kind"] for f in env["faults"]] == ["drop"]
    assert filt.env[REMOTE_CHANNELS_ENV] == "TOY_SIGNAL"  # toy_source is on the other robot
    assert stack.control_spec(c, "toy_source").env[REMOTE_CHANNELS_ENV] == "TOY_FILTERED"
    rt = cfg(lockstep=False)
    assert "--no-lockstep" in stack.control_spec(rt, "toy_filter").argv
    assert "--lockstep" not in stack.plant_spec(rt).argv


def test_runner_never_waits_for_remote_channels(monkeypatch) -> None:
    from tests.runtime.toy_nodes import SIGNAL, ToyFilter
    assert remote_channels({REMOTE_CHANNELS_ENV: " A,B ,,"}) == {"A", "B"}
    monkeypatch.setenv(REMOTE_CHANNELS_ENV, SIGNAL)
    runner = LcmRunner(ToyFilter(), lc=lcm.LCM("memq://"), lockstep_timeout_s=1.0, log=lambda s: None)
    t0 = time.monotonic()
    runner._wait_inputs(20_000)
    assert time.monotonic() - t0 < 0.2
    assert runner.driver.counters.lockstep_timeouts == 0


def test_window_factors() -> None:
    ticks = [(k * 2000, k * 1_000_000) for k in range(2001)]  # 2 ms sim per 1 ms wall
    f = window_factors(ticks)
    assert len(f) == 4 and all(x == pytest.approx(2.0) for x in f)


def test_plant_applies_and_announces_push_and_mavlink_loss() -> None:
    from cabletow.sim import scenarios as S
    from cabletow.sim.service import SimPlantService
    lc = lcm.LCM("memq://")
    events, pushes = [], []
    lc.subscribe("FAULT_EVENT", lambda c, d: events.append(msgs.fault_event_t.decode(d)))
    lc.subscribe("GROUND_TRUTH", lambda c, d: pushes.append(msgs.ground_truth_t.decode(d).push_force[1]))
    faults = (F.parse("push:0,40,0:0.1@0.1"), F.parse("mavlink-loss@0.05-0.15"))
    svc = SimPlantService(S.scenario("indoor"), lc, lockstep=True, duration_s=0.3, faults=faults,
                          wait_low_cmd=False, wait_mavlink=False, px4_bind=("127.0.0.1", 24680),
                          px4_remote=("127.0.0.1", 24681))
    t0 = time.monotonic()
    blocked = []
    while svc.plant.time < 0.3 - 1e-9:
        svc.tick()
        blocked.append(svc.mavlink_blocked_until)
    svc.close()
    assert time.monotonic() - t0 < 5  # never waited for the absent command sources
    while lc.handle_timeout(0) > 0:
        pass
    assert [(e.spec, e.kind, e.process) for e in events] == [
        ("mavlink-loss@0.05-0.15", "injected", "sim_plant"), ("push:0,40,0:0.1@0.1", "injected", "sim_plant")]
    assert events[0].utime == 50_000 and events[1].utime == 100_000
    assert max(pushes) == pytest.approx(40.0) and pushes[-1] == 0.0
    assert max(blocked) == pytest.approx(0.15)


def test_supervisor_restarts_on_failure_up_to_the_start_limit(tmp_path) -> None:
    import sys

    from cabletow.launcher.supervisor import Supervisor
    logs: list[str] = []
    sup = Supervisor(tmp_path, logs.append, restart_delay_s=0.05, start_limit_burst=3, start_limit_interval_s=60)
    crash = stack.ProcessSpec("crasher", [sys.executable, "-c", "import sys; print('up'); sys.exit(3)"],
                              stack.CONTROL, restart=True)
    clean = stack.ProcessSpec("clean", [sys.executable, "-c", "pass"], stack.CONTROL, restart=True)
    sup.start(crash)
    sup.start(clean)
    kinds: list[tuple[str, str]] = []
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and sup.children["crasher"].state != "failed":
        kinds += [(k, c.spec.name) for k, c in sup.poll()]
        time.sleep(0.02)
    kinds += [(k, c.spec.name) for k, c in sup.poll()]
    assert sup.children["crasher"].state == "failed" and len(sup.children["crasher"].starts) == 3
    assert kinds.count(("restarted", "crasher")) == 2 and ("failed", "crasher") in kinds
    assert ("exited", "clean") in kinds and sup.children["clean"].restarts == 0  # Restart=on-failure
    assert len(sup.restarts) == 2 and sup.restarts[0].reason == "exited with status 3"
    assert (tmp_path / "crasher.log").read_text().splitlines().count("up") == 3
    assert any("start limit hit" in line for line in logs)


def test_observer_aliases_reach_both_observers_and_each_process_gets_its_checked_params() -> None:
    c = cfg(processes="quadruped_observer,quadrotor_observer",
            sets=["observer.enabled=false", "observer.epsilon=0.1"])
    assert c.scenario_sets == {}
    for n in ("quadruped_observer", "quadrotor_observer"):
        assert c.node_sets[n] == {"observer.enabled": "false", "observer.epsilon": "0.1"}
        p = json.loads(c.node_params[n])
        assert p["observer"]["enabled"] is False and p["observer"]["epsilon"] == 0.1
        argv = stack.control_argv(c, n)
        assert "--set" not in argv and argv[argv.index("--params-json") + 1] == c.node_params[n]
    assert not c.warnings
    alone = cfg(processes="quadruped_estimator", sets=["observer.epsilon=0.1"])
    assert alone.warnings and "not launched" in alone.warnings[0]


def test_the_quadruped_cable_length_sets_the_sims_cable_and_the_tether_the_robot_knows() -> None:
    def lengths(c) -> tuple[float, float]:
        """(the sim's cable, the quadruped mission's tether) [m], as the log records them."""
        tether = json.loads(c.node_params["quadruped_mpc"])["mission"]["tether_length_m"]
        return c.scenario_dict["cable"]["quadruped"]["length"], tether

    both = cfg(processes="quadruped_mpc", sets=["cable.quadruped.length=1.2"])
    assert both.scenario_sets == {"cable.quadruped.length": "1.2"}
    assert both.node_sets == {"quadruped_mpc": {"mission.tether_length_m": "1.2"}}
    assert lengths(both) == (1.2, 1.2) and not both.warnings
    assert lengths(cfg(processes="quadruped_mpc")) == (1.0, 1.0)
    robot = cfg(processes="quadruped_mpc", sets=["quadruped_mpc.mission.tether_length_m=1.1"])
    assert robot.scenario_sets == {} and lengths(robot) == (1.0, 1.1)  # a misconfigured robot
    explicit = ["quadruped_mpc.mission.tether_length_m=1.0", "cable.quadruped.length=1.2"]
    for sets in (explicit, explicit[::-1]):  # the explicit key wins, whatever the order
        assert lengths(cfg(processes="quadruped_mpc", sets=sets)) == (1.2, 1.0)
    plant_only = cfg(sets=["cable.quadruped.length=1.2"])  # no quadruped_mpc: the sim's cable still
    assert plant_only.scenario_sets == {"cable.quadruped.length": "1.2"} and not plant_only.warnings
    with pytest.raises(ConfigError, match="out of range"):
        cfg(processes="quadruped_mpc", sets=["cable.quadruped.length=0.1"])


def test_cpu_of_a_process_from_proc_and_per_computer() -> None:
    import os
    from cabletow.launcher.run_summary import cpu_summary
    from cabletow.launcher.supervisor import process_cpu_s
    before = process_cpu_s(os.getpid())
    t_end = time.process_time() + 0.2
    while time.process_time() < t_end:
        pass
    assert process_cpu_s(os.getpid()) - before >= 0.15
    assert process_cpu_s(2**22 + 12345) is None  # no such process
    s = cpu_summary({"sim_plant": 8.0, "recorder": 1.0, "quadruped_mpc": 3.0, "quadruped_link": 1.0,
                     "quadrotor_mpc": 2.0, "wifi": 0.5}, {"quadruped_link": "quadruped"}, 10.0)
    assert (s["stack.cpu_cores.quadruped"], s["stack.cpu_cores.quadrotor"]) == (0.4, 0.2)
    assert (s["stack.cpu_cores.plant"], s["stack.cpu_cores.recorder"]) == (0.8, 0.1)
    assert s["timing.wifi.cpu_s"] == 0.5  # the emulated Wi-Fi is no robot's


def test_cpu_of_a_child_that_exited_on_its_own_is_read_before_it_is_reaped() -> None:
    """The sim plant ends the run by exiting: its CPU is read from /proc while it is a zombie."""
    import sys
    import tempfile

    from cabletow.launcher import stack
    from cabletow.launcher.supervisor import Supervisor
    burn = "import time\nt = time.process_time() + 0.4\nwhile time.process_time() < t: pass"
    with tempfile.TemporaryDirectory() as d:
        sup = Supervisor(d, lambda s: None)
        sup.start(stack.ProcessSpec("burner", [sys.executable, "-c", burn], stack.PLANT, {}))
        deadline = time.monotonic() + 30
        events: list = []
        while not events and time.monotonic() < deadline:
            time.sleep(0.02)
            events = [e for e in sup.poll() if e[0] == "exited"]
        assert events and 0.35 <= sup.children["burner"].cpu_s < 2.0
