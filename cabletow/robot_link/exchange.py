"""What crosses between the two robots: the one table of exchange channels.

Everything else stays on the robot that produced it (each computer's LCM bus has ttl=0). The
table is what the other robot's processes read from this one (``tests/robot_link`` checks it
against the nodes' declared inputs), plus the operator's channels that may come from either
computer.
"""

from __future__ import annotations

from dataclasses import dataclass

ANY = "any"


@dataclass(frozen=True)
class Exchange:
    channel: str
    sender: str
    """The side whose bus it is forwarded from: quadruped, quadrotor or ``any``."""
    max_rate_hz: float | None
    """At most this many forwarded per second (the newest waits for its turn, none is lost
    for good); None: every message (events)."""
    why: str


EXCHANGE: tuple[Exchange, ...] = (
    Exchange("QUADRUPED_TRAJECTORY", "quadruped", None,
             "the quadruped's predicted CoM for the quadrotor's separation term (9c); 33 Hz"),
    Exchange("QUADROTOR_TRAJECTORY", "quadrotor", 25.0,
             "the quadrotor's predicted body centre for the quadruped's (9c); its MPC makes it at "
             "100 Hz, the quadruped MPC steps at 33 Hz and time-indexes the samples"),
    Exchange("OBSTACLES", "quadruped", 10.0,
             "the quadruped's lidar obstacle map for the quadrotor's obstacle term (10d); one per point cloud, 10 Hz"),
    Exchange("MISSION_GOAL", ANY, 2.0, "the mission, issued on either computer"),
    Exchange("PARAM_REQUEST", ANY, None, "live tuning from the operator's computer"),
    Exchange("PARAM_RESPONSE", ANY, None, "the answers to it"),
)


def sent_by(side: str) -> tuple[Exchange, ...]:
    """The table's channels that ``side``'s link forwards from its bus to the peer."""
    return tuple(e for e in EXCHANGE if e.sender in (side, ANY))


def received_by(side: str) -> tuple[Exchange, ...]:
    """The channels ``side``'s link accepts from the peer (what the peer sends)."""
    return sent_by(other(side))


def other(side: str) -> str:
    return "quadrotor" if side == "quadruped" else "quadruped"
