"""px4_link's arm/disarm and mode requests: COMMAND_LONG goals retried with exponential backoff
until the autopilot's HEARTBEAT shows them (part of :class:`cabletow.quadrotor.px4_link.Px4LinkLogic`).

At most one arm/disarm and one mode goal are pending; a new goal of the same slot replaces the
pending one, repeating it keeps its retry schedule. A goal is sent only while the link is up,
OFFBOARD only after ``offboard_prestream_s`` of setpoint stream (PX4 refuses it before), and is
given up after ``max_attempts`` sends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cabletow.quadrotor import px4_protocol as proto
from cabletow.quadrotor.px4_link_params import Px4LinkParams
from cabletow.quadrotor.px4_protocol import (
    MODE_LAND,
    MODE_LOITER,
    MODE_OFFBOARD,
    PX4_MAIN_MODE_AUTO,
    mode_name,
)

MODE_OF_ACTION = {"offboard": MODE_OFFBOARD, "land": MODE_LAND, "hold": MODE_LOITER}
"""Mode goal of each mode action."""


@dataclass
class Request:
    """A pending arm/disarm or mode goal, retried with exponential backoff until confirmed."""

    kind: str  # "arm" | "disarm" | "mode"
    mode: tuple[int, int] = (0, 0)
    next_send_s: float = -math.inf
    delay_s: float = 0.0
    attempts: int = 0

    @property
    def name(self) -> str:
        return self.kind if self.kind != "mode" else mode_name(*self.mode)


class Requests:
    """The pending arm/disarm goal (``arm``) and mode goal (``mode``)."""

    def __init__(self, params: Px4LinkParams) -> None:
        self.params = params
        self.arm: Request | None = None
        self.mode: Request | None = None

    def ask(self, action: str) -> None:
        """Pursue "arm"/"disarm" or a mode action of :data:`MODE_OF_ACTION` (idempotent)."""
        if action in ("arm", "disarm"):
            if self.arm is None or self.arm.kind != action:
                self.arm = Request(action)
        else:
            mode = MODE_OF_ACTION[action]
            if self.mode is None or self.mode.mode != mode:
                self.mode = Request("mode", mode)

    def land(self) -> None:
        """Request AUTO.LAND afresh (a new retry schedule even if it is pending)."""
        self.mode = Request("mode", MODE_LAND)

    def pending(self) -> list[str]:
        return [r.name for r in (self.arm, self.mode) if r is not None]

    def pursue(self, t: float, armed: bool, mode: tuple[int, int], link_ok: bool, stream_start_s: float | None,
               target: proto.Target, counters: dict) -> list:
        """The COMMAND_LONGs due at ``t``; drops the goals the HEARTBEAT (``armed``, (main, sub)
        ``mode``) shows met and those given up (``failed_requests``; ``command_retries`` counts resends)."""
        p = self.params
        out = []
        for slot in ("arm", "mode"):
            r: Request | None = getattr(self, slot)
            if r is None:
                continue
            if _done(r, armed, mode):
                setattr(self, slot, None)
                continue
            if not link_ok or t < r.next_send_s:
                continue
            if r.mode == MODE_OFFBOARD and (stream_start_s is None or t - stream_start_s < p.offboard_prestream_s):
                continue  # PX4 needs the setpoint stream before it accepts OFFBOARD
            if r.attempts >= p.max_attempts:
                counters["failed_requests"] += 1
                setattr(self, slot, None)
                continue
            if r.attempts:
                counters["command_retries"] += 1
            r.attempts += 1
            r.delay_s = p.retry_initial_s if r.delay_s == 0.0 else min(r.delay_s * p.retry_backoff, p.retry_max_s)
            r.next_send_s = t + r.delay_s
            out.append(_command(r, target))
        return out


def _done(r: Request, armed: bool, mode: tuple[int, int]) -> bool:
    if r.kind == "arm":
        return armed
    if r.kind == "disarm":
        return not armed
    main, sub = r.mode
    return mode[0] == main and (main != PX4_MAIN_MODE_AUTO or mode[1] == sub)


def _command(r: Request, target: proto.Target):
    if r.kind in ("arm", "disarm"):
        return proto.arm_disarm(target, r.kind == "arm", r.attempts - 1)
    return proto.set_mode(target, r.mode, r.attempts - 1)
