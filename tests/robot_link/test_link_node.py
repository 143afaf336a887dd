"""The two robot-link nodes joined in process (no sockets): forwarding, authentication, health,
loops, rate limits, and the exchange table against what the nodes read."""

from __future__ import annotations

import os

import pytest

from cabletow import channels, msgs, nodes
from cabletow.codec import pack_datagrams, split_datagrams
from cabletow.nodes.robot_link import RobotLinkNode
from cabletow.robot_link import datagram as D
from cabletow.robot_link.exchange import EXCHANGE, sent_by
from cabletow.runtime import wire
from cabletow.runtime.driver import NodeDriver

KEY = os.urandom(32)
TICK_US = 10_000


class Pair:
    """Both links, each with a driver; ``wire_ok(direction)`` decides what the Wi-Fi delivers."""

    def __init__(self, key_qp: bytes = KEY, key_qr: bytes = KEY):
        self.qp, self.qr = nodes.build("quadruped_link"), nodes.build("quadrotor_link")
        self.qp.attach(key_qp, 1_000)
        self.qr.attach(key_qr, 9_000_000)
        self.drivers = {"quadruped": NodeDriver(self.qp), "quadrotor": NodeDriver(self.qr)}
        self.bus: dict[str, list[tuple[str, object]]] = {"quadruped": [], "quadrotor": []}
        """What each link put on its robot's bus."""
        self.bus_bytes: dict[str, list[tuple[str, bytes]]] = {"quadruped": [], "quadrotor": []}
        self.events: list[msgs.fault_event_t] = []
        self.deliver = {"quadruped": True, "quadrotor": True}
        """Whether datagrams *from* that side reach the other."""
        self.captured: list[tuple[str, bytes]] = []

    def publish(self, side: str, channel: str, msg: object, utime: int) -> None:
        msg.utime = utime
        self.drivers[side].on_message(channel, wire.encode(msg))

    def step(self, utime: int, inject: dict[str, list[bytes]] | None = None) -> None:
        inbound: dict[str, list[bytes]] = {"quadruped": [], "quadrotor": []}
        for side, drv in self.drivers.items():
            for channel, data in drv.step(utime):
                if channel == drv.node.tx_channel:
                    other = "quadrotor" if side == "quadruped" else "quadruped"
                    datagrams = split_datagrams(wire.decode(data, msgs.link_datagrams_t))
                    self.captured += [(other, d) for d in datagrams]
                    if self.deliver[side]:
                        inbound[other] += datagrams
                elif channel == "FAULT_EVENT":
                    self.events.append(wire.decode(data, msgs.fault_event_t))
                else:
                    self.bus[side].append((channel, wire.decode(data, channels.type_of(channel))))
                    self.bus_bytes[side].append((channel, data))
        for side, extra in (inject or {}).items():
            inbound[side] += extra
        for side, datagrams in inbound.items():
            if datagrams:
                m = pack_datagrams(datagrams)
                m.utime = utime
                self.drivers[side].on_message(self.drivers[side].node.rx_channel, wire.encode(m))

    def run(self, t0_us: int, t1_us: int, each=None) -> None:
        for u in range(t0_us, t1_us, TICK_US):
            if each:
                each(u)
            self.step(u)


def trajectory(robot: int, x: float) -> msgs.predicted_trajectory_t:
    m = msgs.predicted_trajectory_t()
    m.robot, m.n, m.dt = robot, 2, 0.03
    m.p, m.v = [[x, 0.0, 0.4], [x + 0.1, 0.0, 0.4]], [[1.0, 0.0, 0.0]] * 2
    return m


def test_trajectories_cross_both_ways_with_their_seq_and_rate_limit() -> None:
    pair = Pair()

    def each(u: int) -> None:
        if u % 30_000 == 0:
            pair.publish("quadruped", "QUADRUPED_TRAJECTORY", trajectory(0, u / 1e6), u)
        pair.publish("quadrotor", "QUADROTOR_TRAJECTORY", trajectory(1, u / 1e6), u)  # 100 Hz
    pair.run(0, 2_000_000, each)
    got_qr = [m for c, m in pair.bus["quadrotor"] if c == "QUADRUPED_TRAJECTORY"]
    got_qp = [m for c, m in pair.bus["quadruped"] if c == "QUADROTOR_TRAJECTORY"]
    # every 33 Hz quadruped trajectory once the peers authenticated each other (first tick or two)
    assert 64 <= len(got_qr) <= 67
    assert [m.seq for m in got_qr] == sorted(m.seq for m in got_qr)
    # the 100 Hz quadrotor trajectory at its 25 Hz limit, always the newest one
    assert 48 <= len(got_qp) <= 51
    assert pair.qr.counts["superseded"] > 100
    assert pair.qp.status_values()["rejected_forged"] == 0 and pair.qp.peer_authenticated
    assert pair.qp.status_values()["loss"] == 0.0 and pair.qp.status_values()["rtt_ms"] == pytest.approx(20.0)  # one step each way


def test_key_mismatch_forwards_nothing_and_says_why() -> None:
    pair = Pair(key_qp=KEY, key_qr=os.urandom(32))
    pair.run(0, 1_000_000, lambda u: pair.publish("quadruped", "QUADRUPED_TRAJECTORY", trajectory(0, 0.0), u))
    assert pair.bus == {"quadruped": [], "quadrotor": []}
    assert not pair.qp.peer_authenticated and not pair.qr.peer_authenticated
    # only heartbeats crossed, each refused as forged
    assert pair.qr.counts["rejected_forged"] == pair.qp.counts["tx_datagrams"] > 5
    assert {D.parse(d).kind for _, d in pair.captured} == {D.HEARTBEAT}
    assert any("different link keys" in w for w in pair.qp.warnings + pair.qr.warnings)


def test_silent_peer_is_a_fault_event_and_rejoins() -> None:
    pair = Pair()
    feed = lambda u: pair.publish("quadrotor", "QUADROTOR_TRAJECTORY", trajectory(1, 0.0), u)  # noqa: E731
    pair.run(0, 1_000_000, feed)
    pair.deliver["quadrotor"] = False       # the quadrotor's datagrams stop arriving
    pair.run(1_000_000, 3_000_000, feed)
    detected = [e for e in pair.events if e.kind == "detected"]
    assert len(detected) == 1 and detected[0].process == "quadruped_link" and "silent" in detected[0].detail
    assert 1_990_000 <= detected[0].utime <= 2_030_000   # 1 s after the last datagram
    assert pair.qp.status_values()["peer_up"] == 0.0
    pair.deliver["quadrotor"] = True
    before = len(pair.bus["quadruped"])
    pair.run(3_000_000, 3_500_000, feed)
    assert [e.kind for e in pair.events] == ["detected", "recovered"]
    assert len(pair.bus["quadruped"]) > before


def test_no_loops_and_no_duplicates_of_a_message_both_buses_heard() -> None:
    pair = Pair()
    goal = msgs.mission_goal_t()
    goal.phase, goal.speed = 1, 0.3
    pair.run(0, 200_000)

    # the sim plant's goal is heard on both buses at once: neither link puts it there again
    pair.publish("quadruped", "MISSION_GOAL", goal, 200_000)
    pair.publish("quadrotor", "MISSION_GOAL", goal, 200_000)
    pair.run(200_000, 600_000)
    assert not pair.bus["quadruped"] and not pair.bus["quadrotor"]

    # a request made on the quadruped's computer reaches the quadrotor once, and is not sent back
    req = msgs.param_request_t()
    req.process, req.action, req.name = "quadrotor_mpc", 0, ""
    pair.publish("quadruped", "PARAM_REQUEST", req, 600_000)
    pair.step(610_000)  # sent
    pair.step(620_000)  # received and put on the quadrotor's bus
    (channel, republished), = pair.bus["quadrotor"]
    assert channel == "PARAM_REQUEST" and republished.process == "quadrotor_mpc"
    pair.drivers["quadrotor"].on_message(*pair.bus_bytes["quadrotor"][0])  # the quadrotor's bus hears it
    pair.run(630_000, 1_000_000)
    assert len(pair.bus["quadrotor"]) == 1 and not pair.bus["quadruped"]


def test_forged_replayed_and_malformed_injections_are_counted_not_forwarded() -> None:
    pair = Pair()
    pair.run(0, 500_000, lambda u: pair.publish("quadrotor", "QUADROTOR_TRAJECTORY", trajectory(1, 0.0), u))
    n_bus = len(pair.bus["quadruped"])
    old = [d for side, d in pair.captured if side == "quadruped"][:5]
    payload = wire.encode(trajectory(1, 9.0))
    forged = D.sign(os.urandom(32), D.Datagram(1, D.DATA, pair.qr.next_seq, 500_000, 0, 0, "QUADROTOR_TRAJECTORY",
                                               payload))
    # signed with the key, but a channel the quadrotor may not send
    wrong_channel = D.sign(KEY, D.Datagram(1, D.DATA, pair.qr.next_seq + 5, 500_000, 0, 0, "LOW_CMD", b"\0" * 8))
    pair.step(500_000, {"quadruped": [forged, *old, b"garbage", wrong_channel]})
    pair.step(510_000)
    c = pair.qp.counts
    assert (c["rejected_forged"], c["rejected_replayed"] + c["rejected_stale"], c["rejected_malformed"]) == (1, 5, 2)
    assert all(m.p[0][0] != 9.0 for ch, m in pair.bus["quadruped"][n_bus:])


def test_exchange_table_is_what_each_robot_reads_from_the_other() -> None:
    """Every input a node of one robot reads from the other robot's processes is in the table."""
    from cabletow.launcher.settings import SIDES
    from cabletow.launcher.stack import node_outputs
    table = {e.channel for e in EXCHANGE}
    for name in nodes.CONTROL_PROCESSES:
        side = SIDES[name]
        others = {c for n in nodes.CONTROL_PROCESSES if SIDES[n] != side for c in node_outputs(n)}
        reads = {i.channel for i in nodes.build(name).inputs}
        crossing = reads & others
        assert crossing <= table, (name, crossing - table)
        assert crossing <= {e.channel for e in sent_by("quadrotor" if side == "quadruped" else "quadruped")}
    assert {"QUADRUPED_TRAJECTORY", "QUADROTOR_TRAJECTORY"} <= table


def test_a_node_without_a_key_refuses_to_step_and_short_keys_are_refused() -> None:
    node = RobotLinkNode()
    drv = NodeDriver(node)
    assert drv.step(10_000) == [] and drv.counters.exceptions == 1
    with pytest.raises(ValueError, match="at least 32"):
        node.attach(b"short", 0)
