"""The bus's lanes and monitor: each channel on its own port, everything on the monitor."""

import pathlib
import subprocess
import sys

import pytest

from cabletow import channels
from cabletow.runtime import bus, netns

REPO = pathlib.Path(__file__).resolve().parents[2]
URL = "udpm://239.255.76.67:7667?ttl=0"


def test_every_product_channel_has_a_lane_of_its_own() -> None:
    offsets = [bus.lane_offset(c) for c in channels.CHANNELS]
    assert len(set(offsets)) == len(offsets)
    taken = set(offsets) | {bus.STATUS_LANE} | set(bus.CLOCK_LANES.values())
    assert len(taken) == len(offsets) + 1 + len(bus.CLOCK_LANES)
    assert 0 not in taken  # offset 0 is the monitor
    first, count = bus.EXTRA_LANES
    assert max(offsets) < min(bus.CLOCK_LANES.values()) and max(bus.CLOCK_LANES.values()) < first
    assert first <= bus.lane_offset("SOME_TEST_CHANNEL") < first + count


def test_patterns_find_their_lane_or_the_monitor() -> None:
    assert bus.subscription_lane("BASE_STATE") == bus.lane_offset("BASE_STATE")
    assert bus.subscription_lane("STATUS_.*") == bus.STATUS_LANE
    assert bus.subscription_lane("STATUS_QUADRUPED_WBC") == bus.STATUS_LANE
    assert bus.subscription_lane(".*") is None
    assert bus.subscription_lane("QUADR.*") is None


def test_lane_url_keeps_group_and_options() -> None:
    assert bus.lane_url(URL, 3) == "udpm://239.255.76.67:7670?ttl=0"
    assert bus.lane_url("udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304", 1) == \
        "udpm://239.255.76.67:7668?ttl=0&recv_buf_size=4194304"
    assert bus.lane_url("memq://", 1) is None


def test_a_memq_bus_is_one_queue() -> None:
    b = bus.Bus("memq://")
    got = []
    b.subscribe("BASE_STATE", lambda c, d: got.append((c, d)))
    b.subscribe_clock(lambda c, d: got.append((c, d)), 10_000)
    b.publish("BASE_STATE", b"x")
    b.publish("LOW_STATE", b"y")
    while b.handle_timeout(0) > 0:
        pass
    assert got == [("BASE_STATE", b"x")]


LANES_SCRIPT = """
import json, time, lcm
from cabletow import msgs
from cabletow.runtime import wire
from cabletow.runtime.bus import Bus, lane_url, lane_offset
URL = "udpm://239.255.76.67:7667?ttl=0"
heard = {"lane": [], "monitor": [], "node": [], "clock_10ms": [], "clock_all": []}
# raw LCM on one lane's port and on the monitor, hearing whatever arrives there
lane = lcm.LCM(lane_url(URL, lane_offset("BASE_STATE")))
lane.subscribe("[A-Z_]*", lambda c, d: c != "LCM_SELF_TEST" and heard["lane"].append(c))
monitor = lcm.LCM(URL)
monitor.subscribe("[A-Z_]*", lambda c, d: c != "LCM_SELF_TEST" and heard["monitor"].append(c))
node = Bus(URL)
node.subscribe("BASE_STATE", lambda c, d: heard["node"].append(c))
node.subscribe_clock(lambda c, d: heard["clock_10ms"].append(wire.decode(d, msgs.sim_clock_t).utime), 10_000)
node.subscribe("SIM_CLOCK", lambda c, d: heard["clock_all"].append(wire.decode(d, msgs.sim_clock_t).utime))
sender = Bus(URL)
time.sleep(0.2)
for channel in ("BASE_STATE", "LOW_STATE", "QUADROTOR_STATE"):
    sender.publish(channel, b"payload")
for utime in range(0, 30_000, 2_000):
    tick = msgs.sim_clock_t()
    tick.utime = utime
    sender.publish("SIM_CLOCK", wire.encode(tick))
end = time.monotonic() + 1.0
while time.monotonic() < end:
    for lc in (lane, monitor):
        while lc.handle_timeout(0) > 0:
            pass
    node.handle_timeout(10)
print(json.dumps(heard))
"""


@pytest.mark.netns
def test_lanes_carry_their_channel_and_the_monitor_everything() -> None:
    import json

    out = subprocess.run(netns.in_private_netns([sys.executable, "-c", LANES_SCRIPT]), capture_output=True,
                         text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    heard = json.loads(out.stdout)
    assert heard["lane"] == ["BASE_STATE"]  # the kernel delivers the lane's port nothing else
    assert heard["node"] == ["BASE_STATE"]
    assert heard["monitor"] == ["BASE_STATE", "LOW_STATE", "QUADROTOR_STATE"] + ["SIM_CLOCK"] * 15
    assert heard["clock_all"] == list(range(0, 30_000, 2_000))
    assert heard["clock_10ms"] == [0, 10_000, 20_000]
