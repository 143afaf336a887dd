"""The bus's lanes and monitor: each channel on its own port, everything on the monitor."""

import json
import pathlib
import subprocess
import sys

import pytest

from cabletow import channels
from cabletow.runtime import bus, netns

REPO = pathlib.Path(__file__).resolve().parents[2]
URL = "udpm://239.255.76.67:7667?ttl=0"


SCRIPT_PREAMBLE = """
import json, time
import lcm
from cabletow import msgs
from cabletow.runtime import wire
from cabletow.runtime.bus import Bus, lane_offset, lane_url
URL = "udpm://239.255.76.67:7667?ttl=0"

def clock_tick(utime):
    tick = msgs.sim_clock_t()
    tick.utime = utime
    return wire.encode(tick)

def listen(bus, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        bus.handle_timeout(10)
"""


def run_in_netns(script: str):
    """Run ``script`` (after SCRIPT_PREAMBLE) in a private network namespace; what it printed,
    as JSON."""
    out = subprocess.run(netns.in_private_netns([sys.executable, "-c", SCRIPT_PREAMBLE + script]), capture_output=True,
                         text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_every_product_channel_has_a_lane_of_its_own() -> None:
    """(but those that travel with the clock: they share its lane)"""
    offsets = [bus.lane_offset(c) for c in channels.CHANNELS if c not in channels.CLOCK_ORDERED]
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
    sender.publish("SIM_CLOCK", clock_tick(utime))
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
    heard = run_in_netns(LANES_SCRIPT)
    assert heard["lane"] == ["BASE_STATE"]  # the kernel delivers the lane's port nothing else
    assert heard["node"] == ["BASE_STATE"]
    assert heard["monitor"] == ["BASE_STATE", "LOW_STATE", "QUADROTOR_STATE"] + ["SIM_CLOCK"] * 15
    assert heard["clock_all"] == list(range(0, 30_000, 2_000))
    assert heard["clock_10ms"] == [0, 10_000, 20_000]


WAKE_SCRIPT = """
node, sender = Bus(URL), Bus(URL)
got = []
node.subscribe("BASE_STATE", lambda c, d: got.append(c))
node.subscribe_clock(lambda c, d: got.append(wire.decode(d, msgs.sim_clock_t).utime), 10_000)
time.sleep(0.2)
for _ in range(5):
    sender.publish("BASE_STATE", b"x")
time.sleep(0.1)
t0 = time.monotonic()
first = node.handle_clock_timeout(300)   # no tick comes: waits it out, then takes the five
waited_s = time.monotonic() - t0
sender.publish("SIM_CLOCK", clock_tick(10_000))
t0 = time.monotonic()
second = node.handle_clock_timeout(5000)  # returns with the tick, long before 5 s
print(json.dumps({"first": first, "waited_s": waited_s, "second": second,
                  "tick_s": time.monotonic() - t0, "got": got}))
"""


@pytest.mark.netns
def test_between_steps_a_process_wakes_for_its_tick_and_takes_the_rest_with_it() -> None:
    result = run_in_netns(WAKE_SCRIPT)
    r = result
    assert r["first"] == 5 and r["waited_s"] >= 0.29  # five messages came: none of them woke it
    assert r["second"] == 1 and r["tick_s"] < 2.0
    assert r["got"] == ["BASE_STATE"] * 5 + [10_000]


def test_every_input_read_without_a_lockstep_wait_travels_with_the_clock() -> None:
    """An input with no period is not waited for: a step has it only if it came before the
    step's tick, which on lanes holds only for the channels that share the clock's queue."""
    from cabletow import nodes

    unwaited = set()
    for name in (*nodes.CONTROL_PROCESSES, *nodes.INTERFACE_PROCESSES.values()):
        node = nodes.build(name)
        shell = {"UNITREE_UDP_RX", "PX4_MAVLINK_RX"}  # delivered by the process's own link, not heard on the bus
        unwaited |= {i.channel for i in node.inputs if i.period_s is None and i.channel not in shell}
    assert unwaited == channels.CLOCK_ORDERED
    assert all(bus.lane_offset(c) == bus.lane_offset("SIM_CLOCK") for c in channels.CLOCK_ORDERED)


def test_the_clock_comes_before_the_channels_that_join_its_lane() -> None:
    b = bus.Bus(URL)
    b.subscribe("OBSTACLES", lambda c, d: None)
    with pytest.raises(RuntimeError, match="clock before"):
        b.subscribe_clock(lambda c, d: None, 10_000)


ORDER_SCRIPT = """
node, sender = Bus(URL), Bus(URL)
got = []
node.subscribe_clock(lambda c, d: got.append("tick"), 30_000).set_queue_capacity(1000)
node.subscribe("OBSTACLES", lambda c, d: got.append(c)).set_queue_capacity(1000)
node.subscribe("BASE_STATE", lambda c, d: None)
time.sleep(0.2)
for k in range(1, 101):
    sender.publish("OBSTACLES", b"x")
    sender.publish("BASE_STATE", b"y")
    sender.publish("SIM_CLOCK", clock_tick(30_000 * k))
listen(node, 1.0)
print(json.dumps(got))
"""


@pytest.mark.netns
def test_a_clock_ordered_channel_arrives_in_order_with_the_ticks() -> None:
    result = run_in_netns(ORDER_SCRIPT)
    assert result == ["OBSTACLES", "tick"] * 100


REPEAT_SCRIPT = """
mpc, plant = Bus(URL), Bus(URL)
got = []
mpc.subscribe_clock(lambda c, d: got.append(wire.decode(d, msgs.sim_clock_t).utime), 30_000).set_queue_capacity(100)
time.sleep(0.2)
for utime in (30_000, 32_000, 32_000, 32_000, 34_000):   # 32 ms: the plant waits, repeating it
    plant.publish("SIM_CLOCK", clock_tick(utime))
listen(mpc, 0.5)
print(json.dumps(got))
"""


@pytest.mark.netns
def test_a_repeated_tick_repeats_the_newest_tick_of_every_clock_lane() -> None:
    """A 33 Hz process must hear that the plant waits at a tick not on its lane: its lane's
    newest tick comes again, and the runner says its newest outputs again."""
    result = run_in_netns(REPEAT_SCRIPT)
    assert result == [30_000, 30_000, 30_000]
