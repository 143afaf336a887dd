"""PX4's side of MAVLink as both ends of cabletow's link speak it: px4_link (the offboard client,
:mod:`cabletow.quadrotor.px4_link`) and the sim plant's PX4 emulator (:mod:`cabletow.sim.px4_emulator`).

One module, so the two agree by construction:

* PX4 flight modes and their ``custom_mode`` encoding in HEARTBEAT;
* the thrust-curve family (PX4 THR_MDL_FAC) mapping throttle to thrust;
* builders of the messages px4_link sends (SET_ATTITUDE_TARGET with rates + thrust,
  COMMAND_LONG arm/disarm, set-mode, set-message-interval, its own HEARTBEAT) and the checks
  the emulator applies to them;
* the frame codec: pymavlink parsing that never raises, splitting back-to-back frames and
  peeking at a frame's ``time_boot_ms`` without decoding it;
* :class:`MavlinkConnection`, the non-blocking UDP endpoint both ends use.

NED/FRD never leave the MAVLink messages: conversions live in :mod:`cabletow.frames`.
"""

from __future__ import annotations

import math
import select
import socket
import struct

from pymavlink.dialects.v20 import common as mavlink

# --------------------------------------------------------------------------- modes
PX4_MAIN_MODE_MANUAL = 1
PX4_MAIN_MODE_ALTCTL = 2
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_ACRO = 5
PX4_MAIN_MODE_OFFBOARD = 6
PX4_MAIN_MODE_STABILIZED = 7
PX4_AUTO_SUB_MODE_LOITER = 3
PX4_AUTO_SUB_MODE_LAND = 6

MODE_POSCTL = (PX4_MAIN_MODE_POSCTL, 0)
MODE_OFFBOARD = (PX4_MAIN_MODE_OFFBOARD, 0)
MODE_LOITER = (PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MODE_LOITER)
MODE_LAND = (PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MODE_LAND)

_MODE_NAMES = {
    (1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (5, 0): "ACRO", (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED", (4, 1): "AUTO.READY", (4, 2): "AUTO.TAKEOFF", (4, 3): "AUTO.LOITER",
    (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND",
}


def encode_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 ``custom_mode`` of HEARTBEAT: bytes [reserved, reserved, main_mode, sub_mode]."""
    return ((int(main_mode) & 0xFF) << 16) | ((int(sub_mode) & 0xFF) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a PX4 ``custom_mode``."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_name(main_mode: int, sub_mode: int) -> str:
    """Human-readable PX4 mode name, e.g. ``"AUTO.LAND"``."""
    if main_mode != PX4_MAIN_MODE_AUTO:
        sub_mode = 0
    return _MODE_NAMES.get((main_mode, sub_mode), f"UNKNOWN({main_mode},{sub_mode})")


# --------------------------------------------------------------------------- thrust curve
def normalized_thrust(throttle: float, thrust_model_factor: float) -> float:
    """Thrust curve family (PX4 THR_MDL_FAC): thrust / max_thrust = k u^2 + (1 - k) u.

    ``throttle`` u in [0, 1] (clipped), ``thrust_model_factor`` k in [0, 1]. Returns [0, 1].
    """
    u = min(max(float(throttle), 0.0), 1.0)
    k = float(thrust_model_factor)
    return k * u * u + (1.0 - k) * u


def normalized_thrust_inverse(thrust_ratio: float, thrust_model_factor: float) -> float:
    """Throttle u in [0, 1] producing thrust / max_thrust = ``thrust_ratio`` (clipped to [0, 1])."""
    s = min(max(float(thrust_ratio), 0.0), 1.0)
    k = float(thrust_model_factor)
    if k < 1e-9:
        return s
    b = 1.0 - k
    return (-b + math.sqrt(b * b + 4.0 * k * s)) / (2.0 * k)


def thrust_model_factor_for_hover(hover_throttle: float, hover_thrust_ratio: float) -> float:
    """The k of :func:`normalized_thrust` with k h^2 + (1 - k) h = r (hover at throttle h).

    ``hover_thrust_ratio`` r = weight / max_thrust. Valid (k in [0, 1]) for r <= h <= sqrt(r).
    """
    h, r = float(hover_throttle), float(hover_thrust_ratio)
    k = (h - r) / (h - h * h)
    if not 0.0 <= k <= 1.0:
        raise ValueError(f"hover throttle {h} impossible for weight/max-thrust ratio {r}")
    return k


# --------------------------------------------------------------------------- messages
ATTITUDE_TARGET_TYPEMASK_RATES_THRUST = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
"""type_mask 128: ignore the attitude quaternion; use body rates and collective thrust."""
_RATES_THRUST_IGNORED = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                         | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                         | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                         | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)

FORCE_DISARM_MAGIC = 21196.0
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces (dis)arming in PX4."""

Target = tuple[int, int]
"""(system id, component id) a command or setpoint is addressed to."""


def onboard_heartbeat() -> mavlink.MAVLink_heartbeat_message:
    """The HEARTBEAT of an onboard computer (not an autopilot: PX4 and other clients ignore it)."""
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, mavlink.MAV_STATE_ACTIVE, 3)


def rates_thrust_setpoint(time_boot_ms: int, target: Target, rates_frd, throttle: float):
    """SET_ATTITUDE_TARGET with type_mask 128: body rates FRD [rad/s] and throttle [0..1]."""
    return mavlink.MAVLink_set_attitude_target_message(
        int(time_boot_ms) & 0xFFFFFFFF, target[0], target[1], ATTITUDE_TARGET_TYPEMASK_RATES_THRUST,
        [1.0, 0.0, 0.0, 0.0], float(rates_frd[0]), float(rates_frd[1]), float(rates_frd[2]), float(throttle))


def is_rates_thrust_setpoint(msg) -> bool:
    """Whether a SET_ATTITUDE_TARGET carries body rates and thrust (what PX4's offboard rate
    control uses) with none of them marked ignored."""
    return bool(msg.type_mask & ATTITUDE_TARGET_TYPEMASK_RATES_THRUST) and not msg.type_mask & _RATES_THRUST_IGNORED


def arm_disarm(target: Target, arm: bool, confirmation: int = 0):
    """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (param1 1 arms, 0 disarms; not forced)."""
    return mavlink.MAVLink_command_long_message(target[0], target[1], mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                                min(confirmation, 255), 1.0 if arm else 0.0, 0, 0, 0, 0, 0, 0)


def is_forced(msg) -> bool:
    """Whether an arm/disarm COMMAND_LONG carries PX4's force magic in param2."""
    return abs(msg.param2 - FORCE_DISARM_MAGIC) < 0.5


def set_mode(target: Target, mode: tuple[int, int], confirmation: int = 0):
    """COMMAND_LONG MAV_CMD_DO_SET_MODE to the PX4 custom ``mode`` (main, sub)."""
    main, sub = mode
    return mavlink.MAVLink_command_long_message(
        target[0], target[1], mavlink.MAV_CMD_DO_SET_MODE, min(confirmation, 255),
        float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub), 0, 0, 0, 0)


def requested_mode(msg) -> tuple[int, int] | None:
    """The PX4 (main, sub) mode a MAV_CMD_DO_SET_MODE asks for (sub 0 outside AUTO), or None
    if it is not a custom-mode request."""
    if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    main, sub = int(msg.param2), int(msg.param3)
    return main, sub if main == PX4_MAIN_MODE_AUTO else 0


def set_message_interval(target: Target, message_id: int, rate_hz: float):
    """COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL: stream ``message_id`` at ``rate_hz`` (<= 0 stops it)."""
    interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
    return mavlink.MAVLink_command_long_message(target[0], target[1], mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                float(message_id), float(interval_us), 0, 0, 0, 0, 0)


# --------------------------------------------------------------------------- frames
_V1, _V2 = 0xFE, 0xFD
_SIGNED = 0x01
"""MAVLink v2 incompat flag: a 13-byte signature follows the CRC."""
STAMPED_TELEMETRY = {mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
                     mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED"}
"""Telemetry whose payload starts with ``time_boot_ms`` (uint32) and marks a tick complete."""


def mavlink_codec(system_id: int, component_id: int) -> mavlink.MAVLink:
    """A pymavlink encoder/parser with our ids, tolerant of garbage (robust parsing)."""
    codec = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    codec.robust_parsing = True
    return codec


def parse_frames(parser: mavlink.MAVLink, data: bytes) -> tuple[list, int]:
    """(messages, number of bad frames) in ``data`` (one datagram, or frames back to back)."""
    try:
        decoded = parser.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - pymavlink raises various errors on garbage
        return [], 1
    good = [m for m in decoded if m.get_type() != "BAD_DATA"]
    return good, len(decoded) - len(good)


def _frame_length(data: bytes, at: int) -> int:
    """Length of the frame starting at ``data[at]`` by its header, 0 if none starts there."""
    if len(data) - at < 2:
        return 0
    if data[at] == _V2:
        signed = len(data) - at > 2 and data[at + 2] & _SIGNED
        return 12 + data[at + 1] + (13 if signed else 0)
    if data[at] == _V1:
        return 8 + data[at + 1]
    return 0


def split_frames(data: bytes) -> list[bytes]:
    """Back-to-back frames cut by their headers (no CRC check); bytes that do not start a
    complete frame end the list as one chunk."""
    out, at = [], 0
    while at < len(data):
        n = _frame_length(data, at)
        if n == 0 or at + n > len(data):
            out.append(bytes(data[at:]))
            break
        out.append(bytes(data[at:at + n]))
        at += n
    return out


def telemetry_stamp(frame: bytes) -> tuple[str, int] | None:
    """(name, time_boot_ms) of an ATTITUDE_QUATERNION or LOCAL_POSITION_NED v2 frame, read
    from its header and first payload bytes (unchecked: the receiving node checks the CRC);
    None for any other frame."""
    if len(frame) < 12 or frame[0] != _V2:
        return None
    name = STAMPED_TELEMETRY.get(frame[7] | frame[8] << 8 | frame[9] << 16)
    if name is None:
        return None
    payload = bytes(frame[10:10 + min(frame[1], 4)]).ljust(4, b"\0")  # v2 trims trailing zeros
    return name, struct.unpack("<I", payload)[0]


def describe_frames(data: bytes) -> list[str]:
    """One line per MAVLink message in ``data``: type and fields without the header (for diffs)."""
    msgs, _ = parse_frames(mavlink_codec(0, 0), data)
    return [f"{m.get_type()}{ {k: v for k, v in m.to_dict().items() if k != 'mavpackettype'} }" for m in msgs]


# --------------------------------------------------------------------------- UDP endpoint
class MavlinkConnection:
    """Non-blocking MAVLink-over-UDP endpoint (pymavlink codec on a plain socket).

    Binds ``bind_host:bind_port``; sends to ``remote`` if given, else to the address of the
    last datagram received (``follow_sender``, PX4 onboard-client style, as MAVSDK/MAVROS do
    with PX4 SITL). Undecodable bytes are counted in ``decode_errors``; send failures in
    ``send_errors``; nothing raises per packet.
    """

    def __init__(self, bind_host: str = "127.0.0.1", bind_port: int = 14540, *,
                 remote: tuple[str, int] | None = None, follow_sender: bool = True,
                 system_id: int = 1, component_id: int = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((bind_host, bind_port))
        self.sock.setblocking(False)
        self.remote = remote
        self.follow_sender = follow_sender and remote is None
        self._encoder = mavlink_codec(system_id, component_id)
        self._decoder = mavlink_codec(system_id, component_id)
        self.rx_packets = 0
        self.tx_packets = 0
        self.decode_errors = 0
        self.send_errors = 0

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def wait(self, timeout_s: float) -> bool:
        """Block (select, no busy loop) until a datagram is readable or ``timeout_s`` passes."""
        try:
            readable, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return False
        return bool(readable)

    def receive_datagrams(self, max_packets: int = 10_000) -> list[bytes]:
        """All datagrams pending now, undecoded."""
        out: list[bytes] = []
        for _ in range(max_packets):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable surfaced on a UDP socket
                continue
            self.rx_packets += 1
            if self.follow_sender:
                self.remote = addr
            out.append(data)
        return out

    def receive(self, max_packets: int = 10_000) -> list:
        """All datagrams pending now, decoded into pymavlink messages (BAD_DATA filtered out)."""
        msgs: list = []
        for data in self.receive_datagrams(max_packets):
            good, bad = parse_frames(self._decoder, data)
            msgs += good
            self.decode_errors += bad
        return msgs

    def send(self, msgs: list) -> int:
        """Send ``msgs`` to the remote, one datagram each: packed frames (bytes) as they are,
        pymavlink messages packed with this endpoint's ids; returns how many went out."""
        if self.remote is None:
            return 0
        n = 0
        for m in msgs:
            try:
                self.sock.sendto(m if isinstance(m, bytes) else m.pack(self._encoder), self.remote)
                n += 1
            except Exception:  # noqa: BLE001 - a failed send is counted, never raised
                self.send_errors += 1
        self.tx_packets += n
        return n

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> MavlinkConnection:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
