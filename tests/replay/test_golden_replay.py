"""Replay regression: every node re-run on a golden log's inputs reproduces its outputs."""

from __future__ import annotations

import pathlib

import pytest

from cabletow.replay import replay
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
    ("frames", "QUADROTOR_STATE", "omega"),       # telemetry NED/FRD -> ENU/FLU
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
    assert channel in text and field in text, text
