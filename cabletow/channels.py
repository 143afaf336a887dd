"""Every LCM channel of the system and the message type it carries: the one list.

Processes, the recorder, replay and the fault injector all look channels up here.
"""

from __future__ import annotations

from cabletow import msgs

CHANNELS: dict[str, type] = {
    # sim plant / robot low level
    "SIM_CLOCK": msgs.sim_clock_t,
    "LOW_STATE": msgs.low_state_t,
    "LOW_CMD": msgs.low_cmd_t,
    "GROUND_TRUTH": msgs.ground_truth_t,
    "QUADRUPED_ODOM": msgs.odometry_pose_t,
    "QUADROTOR_ODOM": msgs.odometry_pose_t,
    "QUADRUPED_CLOUD": msgs.point_cloud_t,
    # quadruped stack
    "BASE_STATE": msgs.base_state_t,
    "OBSTACLES": msgs.obstacle_list_t,
    "QUADRUPED_OBSERVER": msgs.quadruped_observer_t,
    "QUADRUPED_PLAN": msgs.quadruped_plan_t,
    "QUADRUPED_TRAJECTORY": msgs.predicted_trajectory_t,
    "QUADRUPED_GRF": msgs.contact_forces_t,
    # quadrotor stack
    "QUADROTOR_STATE": msgs.quadrotor_state_t,
    "QUADROTOR_OBSERVER": msgs.quadrotor_observer_t,
    "QUADROTOR_COMMAND": msgs.quadrotor_command_t,
    "QUADROTOR_TRAJECTORY": msgs.predicted_trajectory_t,
    "PX4_MAVLINK_RX": msgs.mavlink_frames_t,   # px4_link's MAVLink traffic, for the log and replay
    "PX4_MAVLINK_TX": msgs.mavlink_frames_t,
    # unitree_link's datagrams with the A1's motion controller (SDK LowState in, LowCmd out)
    "UNITREE_UDP_RX": msgs.link_datagrams_t,
    "UNITREE_UDP_TX": msgs.link_datagrams_t,
    # the robot-to-robot link's datagrams (each robot's link process; cabletow/nodes/robot_link.py)
    "ROBOT_LINK_RX_QUADRUPED": msgs.link_datagrams_t,
    "ROBOT_LINK_TX_QUADRUPED": msgs.link_datagrams_t,
    "ROBOT_LINK_RX_QUADROTOR": msgs.link_datagrams_t,
    "ROBOT_LINK_TX_QUADROTOR": msgs.link_datagrams_t,
    # mission and operations
    "MISSION_GOAL": msgs.mission_goal_t,
    "PARAM_REQUEST": msgs.param_request_t,
    "PARAM_RESPONSE": msgs.param_response_t,
    "FAULT_EVENT": msgs.fault_event_t,
}

CLOCK_ORDERED = frozenset({"QUADRUPED_ODOM", "QUADRUPED_CLOUD", "MISSION_GOAL", "OBSTACLES", "QUADROTOR_OBSERVER"})
"""The channels some control process reads without a lockstep wait (an input with no period):
whether its step at a tick has the message depends on the message arriving before the tick.
They travel on the clock's lanes, in one queue with the ticks (``cabletow/runtime/bus.py``), so
each runner has every one sent before the tick when it steps on it, as on a single bus."""

STATUS_PREFIX = "STATUS_"
"""Each process publishes ``node_status_t`` on ``STATUS_<PROCESS>`` (upper case)."""


def status_channel(process: str) -> str:
    return STATUS_PREFIX + process.upper()


_EXTRA: dict[str, type] = {}


def register(channel: str, cls: type) -> None:
    """Declare an extra channel (tests and tools); product channels belong in CHANNELS."""
    if CHANNELS.get(channel, cls) is not cls:
        raise ValueError(f"{channel} already carries {CHANNELS[channel].__name__}")
    _EXTRA[channel] = cls


def type_of(channel: str) -> type:
    """The message type of ``channel``; raises KeyError for a channel nobody declared."""
    if channel.startswith(STATUS_PREFIX):
        return msgs.node_status_t
    if channel in CHANNELS:
        return CHANNELS[channel]
    return _EXTRA[channel]
