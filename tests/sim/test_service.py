"""The sim plant as a process: `run sim_plant` alone is a live robot pair on LCM and MAVLink;
lockstep runs of the service are identical."""

import json
import pathlib
import subprocess
import sys

import lcm
import pytest

from cabletow import msgs
from cabletow.runtime import netns
from cabletow.sim import scenarios as S
from cabletow.sim.service import ServiceParams, SimPlantService

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.mark.netns
def test_sim_plant_alone_serves_lcm_and_mavlink() -> None:
    cmd = netns.in_private_netns([sys.executable, "-m", "tests.sim.service_probe"])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["autopilot"] == 12 and report["type"] == 2  # PX4, quadrotor
    for channel in ("LOW_STATE", "SIM_CLOCK", "GROUND_TRUTH", "QUADRUPED_ODOM", "QUADROTOR_ODOM",
                    "QUADRUPED_CLOUD", "MISSION_GOAL"):
        assert report["counts"].get(channel, 0) > 0, channel
    assert report["rc"] == 0  # clean exit on SIGTERM


def ground_truth_trace(port: int) -> list[bytes]:
    lc = lcm.LCM("memq://")
    seen: list[bytes] = []
    lc.subscribe("GROUND_TRUTH", lambda c, d: seen.append(d))
    svc = SimPlantService(S.scenario("push"), lc, lockstep=True, duration_s=0.6,
                          params=ServiceParams(lockstep_timeout_s=0.01),
                          px4_bind=("127.0.0.1", port), px4_remote=("127.0.0.1", port + 1))
    svc.run()
    svc.close()
    while lc.handle_timeout(0) > 0:
        pass
    return seen


def test_lockstep_service_runs_are_identical() -> None:
    a, b = ground_truth_trace(24580), ground_truth_trace(24590)
    assert len(a) == 60
    assert a == b
    gt = msgs.ground_truth_t.decode(a[-1])
    assert gt.bodies[0].name == "quadruped" and gt.n_cables == 2


def test_every_tick_of_a_long_run_is_on_its_sensor_grid() -> None:
    # sim time is a float sum of 1 ms physics steps; ground truth, odometry, clouds and the
    # px4_link lockstep wait are due on their grids for the whole run, not only its first 27 s
    t, due = 0.0, {0.01: 0, 0.02: 0, 0.1: 0, 1.0: 0}
    for _ in range(60_000):
        t += 0.001
        for period in due:
            due[period] += SimPlantService._due(t, period)
    assert due == {0.01: 6000, 0.02: 3000, 0.1: 600, 1.0: 60}
