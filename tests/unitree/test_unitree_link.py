"""unitree_link: its node (datagrams <-> LOW_STATE / LOW_CMD, rejections, damping), and its UDP
shell against the sim plant's A1 emulator over real loopback sockets."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from cabletow import codec, msgs
from cabletow.codec import pack_datagrams, split_datagrams
from cabletow.models import a1
from cabletow.nodes.unitree_link import LOW_CMD, LOW_STATE, RX, TX, UnitreeLinkNode
from cabletow.runtime import wire
from cabletow.runtime.node import Inbox
from cabletow.sim.a1_emulator import A1Emulator
from cabletow.types import LowCommand, LowState
from cabletow.unitree import protocol as P
from cabletow.shells.unitree_link import UnitreeShell

STAND = a1.STAND_JOINT_POSITIONS_RAD


def state_datagram(tick_us: int, q=STAND, quat=(1.0, 0.0, 0.0, 0.0)) -> bytes:
    return P.LowState(np.array(quat), np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, 9.81]), np.array(q, float),
                      np.zeros(12), np.full(12, 2.0), np.array([40.0, 41.0, 0.0, 39.0]), tick_us).pack()


def wbc_command(t: float) -> msgs.low_cmd_t:
    return codec.low_cmd_to_msg(LowCommand(t, np.full(12, 3.0), STAND.copy(), np.zeros(12), np.full(12, 5.0),
                                           np.full(12, 1.0)))


def inbox(datagrams: list[bytes], cmd: msgs.low_cmd_t | None) -> Inbox:
    every = {RX: [pack_datagrams(datagrams)]} if datagrams else {}
    return Inbox({LOW_CMD: cmd, RX: None}, {}, every)


def sent(out: dict) -> P.LowCmd:
    (batch,) = out[TX]
    (data,) = split_datagrams(batch)
    return P.LowCmd.unpack(data)


def test_a_low_state_becomes_low_state_and_the_command_answers_its_tick() -> None:
    node = UnitreeLinkNode()
    out = node.step(0.002, inbox([state_datagram(2000)], wbc_command(0.0)))
    (ls,) = out[LOW_STATE]
    assert ls.utime == 2000 and np.allclose(ls.q, STAND, atol=1e-6) and ls.foot_force == [40.0, 41.0, 0.0, 39.0]
    assert np.allclose(ls.imu_accel, [0, 0, 9.81], atol=1e-5) and ls.motor_mode == 0
    cmd = sent(out)
    assert cmd.reserve == 2000 and np.all(cmd.mode == P.MOTOR_SERVO)
    assert np.allclose(cmd.tau, 3.0) and np.allclose(cmd.kp, 5.0) and np.allclose(cmd.q, STAND, atol=1e-6)


def test_garbled_and_implausible_states_are_counted_and_dropped() -> None:
    node = UnitreeLinkNode()
    flipped = bytearray(state_datagram(2000))
    flipped[200] ^= 0x04
    wild = state_datagram(2000, q=np.full(12, 40.0))
    tilted = state_datagram(2000, quat=(0.5, 0.0, 0.0, 0.0))
    out = node.step(0.002, inbox([bytes(flipped), wild, tilted, b"\xff" * 20], None))
    assert LOW_STATE not in out
    v = node.status_values()
    assert v["rejected_malformed"] == 2 and v["rejected_implausible"] == 2 and v["rx_datagrams"] == 4
    assert sent(out).kp.max() == 0.0  # no state: damping, never a command on a pose it does not know


def test_a_silent_wbc_is_damped_within_the_declared_time_and_announced() -> None:
    node = UnitreeLinkNode()
    timeout = node.params.safety.command_timeout_s
    node.step(0.002, inbox([state_datagram(2000)], wbc_command(0.0)))
    last = wbc_command(0.002)
    t, events = 0.004, []
    while True:
        # the runner hands over the newest LOW_CMD while it is younger than the timeout
        out = node.step(t, inbox([state_datagram(round(t * 1e6))], last if t - last.utime / 1e6 <= timeout + 1e-9 else None))
        events += out.get("FAULT_EVENT", [])
        if sent(out).kp.max() == 0.0:
            break
        t = round(t + 0.002, 6)
    assert t - 0.002 <= timeout + node.period_s + 1e-9
    assert [(e.kind, e.detail) for e in events] == [("fallback", f"damping: no valid LOW_CMD within {timeout:g} s")]
    assert out[LOW_STATE][0].motor_mode == 1
    back = node.step(t + 0.002, inbox([state_datagram(round((t + 0.002) * 1e6))], wbc_command(t)))
    assert [e.kind for e in back["FAULT_EVENT"]] == ["recovered"] and sent(back).kp.max() == 5.0


def test_safe_output_is_damping() -> None:
    node = UnitreeLinkNode()
    cmd = sent(node.safe_output(1.0, "exception"))
    assert np.all(cmd.kp == 0.0) and np.all(cmd.kd == node.params.safety.damping_kd_nm_s_rad)


def test_the_shell_and_the_a1_emulator_speak_the_wire_format_over_udp() -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    emulator = A1Emulator(("127.0.0.1", 0), sock.getsockname())
    node = UnitreeLinkNode()
    shell = UnitreeShell(node, sock, emulator.sock.getsockname(), lockstep=True, wait_timeout_s=2.0)
    delivered = []
    shell.deliver = lambda channel, data: delivered.append(wire.decode(data, msgs.link_datagrams_t))
    try:
        for k in range(1, 4):
            utime = 2000 * k
            emulator.send_state(LowState(utime / 1e6, q=STAND.copy(), foot_force=np.full(4, 30.0)), utime)
            shell.pre_step(utime)                                   # waits for this tick's LowState
            out = node.step(utime / 1e6, inbox(split_datagrams(delivered[-1]), wbc_command(utime / 1e6 - 0.002)))
            shell.send(TX, wire.encode(out[TX][0]))
            emulator.wait(2.0)
            assert emulator.poll() and emulator.answered_tick == utime
            applied = emulator.low_command(utime / 1e6)
            assert np.allclose(applied.tau_ff, 3.0) and np.allclose(applied.kp, 5.0)
        sock.sendto(b"\x00" * P.LOW_CMD_SIZE, emulator.sock.getsockname())   # garbage at the robot's port
        emulator.wait(2.0)
        assert not emulator.poll() and emulator.counters["rejected_malformed"] == 1
        assert shell.timeouts == 0 and emulator.counters["rx_datagrams"] == 3
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:     # a LowState from elsewhere
            stranger.sendto(state_datagram(8000), sock.getsockname())
            shell.lockstep = False
            emulator.wait(0.2)
            shell.pre_step(8000)
        assert shell.foreign == 1 and node.shell_counts["foreign_datagrams"] == 1
    finally:
        sock.close()
        emulator.close()
