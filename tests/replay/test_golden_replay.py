"""Replay regression: every node re-run on a golden log's inputs reproduces its outputs,
within the one declared float tolerance (the logs replay on other CPUs and package releases),
and a 1 % change of one controller weight does not."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cabletow import channels
from cabletow.replay import PARAMS_METADATA, read_log, replay, replay_node
from cabletow.runtime import wire
from tests.replay.golden import DATA, GOLDEN

CASES = [(log, node) for log, spec in GOLDEN.items() for node in spec["nodes"]]


@pytest.mark.parametrize("log,node", CASES, ids=[f"{l}:{n}" for l, n in CASES])
def test_node_reproduces_its_recorded_outputs(log: str, node: str) -> None:
    path = DATA / f"{log}.mcap"
    assert path.exists(), f"missing golden log {path}: run python -m tests.replay.golden"
    (result,) = replay(str(path), [node])
    assert not result.mismatches, "\n".join(str(m) for m in result.mismatches[:3])
    assert result.compared > 50, f"{node}: only {result.compared} outputs compared"


def test_a_one_line_controller_change_fails_with_a_readable_diff(monkeypatch) -> None:
    from cabletow.quadruped import wbc

    original = wbc.WholeBodyController._command

    def changed(self, t, base, tau, qdd_j, contact):  # the one-line change: 0.1 % more torque
        return original(self, t, base, tau * 1.001, qdd_j, contact)

    monkeypatch.setattr(wbc.WholeBodyController, "_command", changed)
    (result,) = replay(str(DATA / "quadruped_tow.mcap"), ["quadruped_wbc"])
    assert not result.ok
    text = str(result.mismatches[0])
    assert "LOW_CMD" in text and "tau_ff" in text


@pytest.mark.parametrize("change,channel,field", [
    # telemetry NED/FRD -> ENU/FLU: omega is ~1e-12 rad/s on the ground, within tolerance; the
    # first difference beyond it is the IMU's specific force (the plant's true one since issue
    # 19: ~1e-9 m/s^2 sideways on the ground), flipped in the published state
    ("frames", "QUADROTOR_STATE", "accel[1]"),
    ("throttle", "PX4_MAVLINK_TX", "SET_ATTITUDE_TARGET"),  # setpoint a^q -> normalised thrust
])
def test_a_changed_px4_link_conversion_fails_the_replay(monkeypatch, change, channel, field) -> None:
    """px4_link's MAVLink side is in the log (PX4_MAVLINK_RX/TX), so its conversions are
    guarded too: a forgotten sign in FRD <-> FLU, or 0.1 % more throttle, fails with a diff."""
    from cabletow import frames
    from cabletow.quadrotor.px4_link import Px4LinkLogic

    if change == "frames":
        original = frames.flu_to_frd
        monkeypatch.setattr(frames, "flu_to_frd", lambda v: original(v) * [1.0, -1.0, 1.0])
    else:
        original = Px4LinkLogic.throttle_for_accel
        monkeypatch.setattr(Px4LinkLogic, "throttle_for_accel", lambda self, a: original(self, a) * 1.001)
    (result,) = replay(str(DATA / "full_stack_takeoff.mcap"), ["px4_link"])
    assert not result.ok
    text = str(result.mismatches[0])
    assert field in text, text
    assert channel in text, text


def _last_bits_perturbed(log: list[tuple[str, bytes]], skip: set[str]) -> list[tuple[str, bytes]]:
    """The log with every double of every message moved two ulps up (what another CPU's
    rounding does to a sensor value), re-encoded with its CRC."""
    def bump(v):
        if hasattr(v, "__slots__"):
            for name in v.__slots__:
                setattr(v, name, bump(getattr(v, name)))
            return v
        if isinstance(v, list):
            return [bump(x) for x in v]
        if isinstance(v, tuple):
            return tuple(bump(x) for x in v)
        if isinstance(v, float) and np.isfinite(v) and v != 0.0:
            return float(np.nextafter(np.nextafter(v, np.inf), np.inf))
        return v

    out = []
    for channel, data in log:
        if channel not in skip:
            cls = channels.type_of(channel)
            data = wire.encode(bump(wire.decode(data, cls, check_finite=False)))
        out.append((channel, data))
    return out


@pytest.mark.parametrize("log,node", [("quadruped_tow", "quadruped_estimator"), ("quadruped_tow", "quadruped_mpc"),
                                      ("quadruped_tow", "quadruped_wbc"), ("full_stack_takeoff", "quadrotor_mpc")])
def test_last_bits_of_the_inputs_perturbed_the_replay_still_matches(log, node) -> None:
    messages, meta = read_log(str(DATA / f"{log}.mcap"))
    params = meta[PARAMS_METADATA][node]
    # the node's own outputs stay as recorded: they are what is compared
    own = _outputs_of(node)
    perturbed = _last_bits_perturbed(messages, own)
    assert sum(a != b for a, b in zip(messages, perturbed)) > 1000  # the inputs really changed
    result = replay_node(node, perturbed, params)
    assert result.ok and result.compared > 50, "\n".join(str(m) for m in result.mismatches[:3])


def _outputs_of(node: str) -> set[str]:
    from cabletow import nodes
    return set(nodes.build(node).outputs)


@pytest.mark.parametrize("log,node,path,expect", [
    ("quadruped_tow", "quadruped_mpc", ("mpc", "weight_p", 0), "QUADRUPED_PLAN"),
    ("quadruped_tow", "quadruped_wbc", ("wbc", "w_base_lin"), "QUADRUPED_GRF"),
    ("full_stack_takeoff", "quadrotor_mpc", ("mpc", "weight_p", 2), "QUADROTOR_COMMAND"),
])
def test_one_controller_weight_changed_by_one_percent_fails_the_replay(log, node, path, expect) -> None:
    messages, meta = read_log(str(DATA / f"{log}.mcap"))
    params = json.loads(meta[PARAMS_METADATA][node])
    holder = params
    for key in path[:-1]:
        holder = holder[key]
    holder[path[-1]] *= 1.01
    result = replay_node(node, messages, json.dumps(params))
    assert not result.ok
    text = str(result.mismatches[0])
    assert expect in text and "rel " in text, text  # names the channel, the field and the size
