"""px4_link's logic: the offboard MAVLink client of the quadrotor's companion computer, pure.

:class:`Px4LinkLogic` ``step(t, inbound, command)`` turns the MAVLink messages received since
the last step, the latest MPC command and the time ``t`` [s] into the MAVLink messages to send,
the quadrotor state (world ENU / body FLU) and a status dict. It reads no clock or socket, so
it replays from a log message for message. The node around it is
:class:`cabletow.nodes.px4_link.Px4LinkNode`; the UDP shell :mod:`cabletow.shells.px4_link`;
the PX4 conventions it shares with the sim plant's emulator (modes, thrust curve, message
builders, frame codec) :mod:`cabletow.quadrotor.px4_protocol`; its parameters
:mod:`cabletow.quadrotor.px4_link_params`; the arm/mode requests and their retries
:mod:`cabletow.quadrotor.px4_requests`.

Clock: ``t`` must be on the clock of ``QuadrotorCommand.t``. With
``use_autopilot_time`` (default, simulation/lockstep) the published state is stamped with the
autopilot's sample time (``time_boot_ms``), commands carry that stamp back, and the shell should
pass ``t = max(host/sim clock, link.autopilot_time_s)`` on the same time base.

Command in force: the setpoint a step sends after receiving a sample (or, if it sends none, the
one still in force) is what the autopilot holds until its next sample, so the next state carries
that setpoint's command stamp (``QuadrotorState.command_t``, None for a hover or idle setpoint):
the quadrotor observer reads the thrust over (previous sample, sample] from it. The previous
state's time minus that stamp is the command's latency, stamp to forwarding, on the state's clock
(one tick in lockstep: the MPC's command reaches px4_link in the next tick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from cabletow import frames
from cabletow.math import so3
from cabletow.quadrotor import px4_protocol as proto
from cabletow.quadrotor.px4_link_params import Px4LinkParams
from cabletow.quadrotor.px4_protocol import (
    PX4_MAIN_MODE_OFFBOARD,
    decode_custom_mode,
    mode_name,
    normalized_thrust,
    normalized_thrust_inverse,
)
from cabletow.quadrotor.px4_requests import MODE_OF_ACTION, Requests
from cabletow.types import QuadrotorCommand, QuadrotorState


def _finite(*values: float) -> bool:
    return all(math.isfinite(float(v)) for v in values)


@dataclass(frozen=True)
class LinkOutput:
    """What one :meth:`Px4LinkLogic.step` produces."""

    messages: list
    """pymavlink message objects to send to the autopilot, in order."""
    state: QuadrotorState | None
    """Quadrotor state if new telemetry (attitude or position) arrived in this step, else None;
    its ``command_t`` is the command held since the previous state (see the module doc)."""
    status: dict
    """Internals for the status message and the log (see :meth:`Px4LinkLogic.status`)."""


@dataclass
class _Telemetry:
    quat_enu_flu: np.ndarray | None = None
    omega_flu: np.ndarray = field(default_factory=lambda: np.zeros(3))
    p_enu: np.ndarray | None = None
    v_enu: np.ndarray = field(default_factory=lambda: np.zeros(3))
    specific_force_flu: np.ndarray | None = None
    sample_time_s: float = 0.0


TELEMETRY_STREAMS = (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                     mavlink.MAVLINK_MSG_ID_HIGHRES_IMU)
"""Telemetry asked for at ``telemetry_rate_hz`` when the link comes up: the state and the IMU."""
ACTIONS = ("arm", "disarm", "offboard", "land", "hold", "calibrate_start", "calibrate_stop")


class Px4LinkLogic:
    """Offboard client logic: PX4 telemetry in, rate+thrust setpoints out (pure, replayable).

    Inputs of :meth:`step`:
      ``t`` [s] — time of the step (see module doc for the clock);
      ``inbound`` — pymavlink messages received since the last step (any order, any source);
      ``command`` — the latest :class:`QuadrotorCommand` (a^q [m/s^2] along body +z, body
      rates FLU [rad/s]) or None.
    Outputs: :class:`LinkOutput`.

    Behaviour: waits for an autopilot HEARTBEAT; then streams SET_ATTITUDE_TARGET (type_mask
    128, rates FRD, thrust = throttle 0..1) on every new command and at least at
    ``setpoint_min_rate_hz``; stale command (> ``command_timeout_s``) => hover setpoint (hover
    throttle, zero rates), still stale after ``stale_land_s`` while airborne in OFFBOARD =>
    one AUTO.LAND request per stale episode; requests from :meth:`request` are sent as
    COMMAND_LONG and retried with backoff until the HEARTBEAT shows them (ACKs are recorded).
    """

    def __init__(self, params: Px4LinkParams | None = None) -> None:
        self.params = params or Px4LinkParams()
        p = self.params
        self.hover_throttle = float(p.hover_throttle)
        self.calibrating = False
        self._target_system = 0
        self._target_component = 0
        self._last_heartbeat_s: float | None = None
        self._link_ok = False
        self._armed = False
        self._main_mode = 0
        self._sub_mode = 0
        self._landed = True
        self._tel = _Telemetry()
        self._last_own_heartbeat_s = -math.inf
        self._streams_requested = False
        self._last_setpoint_s = -math.inf
        self._stream_start_s: float | None = None
        self._last_command_t: float | None = None
        self._sent_command_t: float | None = None
        """Stamp of the command in the last setpoint sent [s]; None: a hover or idle setpoint."""
        self._held_command_t: float | None = None
        """The command of the setpoint in force after the step that published the last state: the
        autopilot holds it until its next sample, whose state reports it (:meth:`step`)."""
        self._last_sent_throttle = 0.0
        self._setpoint_source = "none"
        self._stale = False
        self._stale_land_done = False
        self._last_calib_s: float | None = None
        self._disturbance: np.ndarray | None = None
        self.calibration_used_s = 0.0
        """Time the hover-throttle estimate has been updated for, in IMU sample time [s]."""
        self.requests = Requests(p)
        """The pending arm/disarm and mode goals (:mod:`cabletow.quadrotor.px4_requests`)."""
        self._last_ack: dict[int, int] = {}
        self._statustext: str = ""
        self.counters = {
            "sent": 0,
            "received": 0,
            "rejected": 0,
            "stale_command_events": 0,
            "land_requests": 0,
            "link_lost_events": 0,
            "command_retries": 0,
            "command_denied": 0,
            "failed_requests": 0,
            "calibration_paused": 0,
        }

    # ----------------------------------------------------------------- mission API
    def request(self, action: str) -> None:
        """Ask for ``action`` in :data:`ACTIONS`; pursued (with retries) by later steps.

        "arm"/"disarm" replace each other; "offboard"/"land"/"hold" replace each other.
        Idempotent: repeating a pending request (a shell asserting a level every cycle) keeps
        its retry schedule; a request already met by the autopilot is dropped at the next step.
        "calibrate_start"/"calibrate_stop" switch the hover-throttle estimator (use it only
        while hovering free, before a cable is taut: it attributes all thrust error to the
        hover throttle).
        """
        if action in ("arm", "disarm") or action in MODE_OF_ACTION:
            self.requests.ask(action)
        elif action == "calibrate_start":
            self.calibrating = True
            self._last_calib_s = None
        elif action == "calibrate_stop":
            self.calibrating = False
        else:
            raise ValueError(f"unknown action {action!r}; expected one of {ACTIONS}")

    @property
    def autopilot_time_s(self) -> float:
        """Sample time of the newest telemetry, autopilot clock [s]."""
        return self._tel.sample_time_s

    @property
    def mode(self) -> tuple[int, int]:
        """(PX4 main mode, sub mode) of the latest autopilot HEARTBEAT ((0, 0) before one)."""
        return self._main_mode, self._sub_mode

    @property
    def specific_force_flu(self) -> np.ndarray:
        """Specific force of the latest HIGHRES_IMU, body FLU [m/s^2] (zeros before one)."""
        f = self._tel.specific_force_flu
        return np.zeros(3) if f is None else f.copy()

    @property
    def link_ok(self) -> bool:
        """An autopilot HEARTBEAT arrived within ``peer_timeout_s`` at the last step."""
        return self._link_ok

    # ----------------------------------------------------------------- conversions
    def throttle_for_accel(self, thrust_accel_m_s2: float) -> float:
        """Throttle [0..1] for thrust acceleration a^q [m/s^2]: s(u) = s(hover) a^q / g."""
        k = self.params.thrust_model_factor
        ratio = normalized_thrust(self.hover_throttle, k) * thrust_accel_m_s2 / self.params.gravity_m_s2
        return normalized_thrust_inverse(ratio, k)

    def accel_for_throttle(self, throttle: float) -> float:
        """Inverse of :meth:`throttle_for_accel` [m/s^2]."""
        k = self.params.thrust_model_factor
        return self.params.gravity_m_s2 * normalized_thrust(throttle, k) / normalized_thrust(
            self.hover_throttle, k
        )

    # ----------------------------------------------------------------- step
    def step(self, t: float, inbound: list, command: QuadrotorCommand | None,
             disturbance_m_s2: np.ndarray | None = None) -> LinkOutput:
        """One cycle at time ``t`` [s]; see the class doc. ``disturbance_m_s2``: the quadrotor
        observer's latest tau_2^q (external force / mass, world ENU [m/s^2]) or None; the
        hover-throttle calibration pauses while it shows a cable pulling (:meth:`_calibrate`)."""
        self._disturbance = None
        if disturbance_m_s2 is not None:
            d = np.asarray(disturbance_m_s2, dtype=float)
            if d.shape == (3,) and np.all(np.isfinite(d)):
                self._disturbance = d
            else:
                self.counters["rejected"] += 1
        new_state = False
        for msg in inbound:
            new_state |= self._handle(t, msg)
        self._update_link(t)
        out: list = []
        if self._target_system:
            self._own_heartbeat(t, out)
            if self._link_ok and not self._streams_requested:
                self._streams_requested = True
                out += [proto.set_message_interval(self._target, mid, self.params.telemetry_rate_hz)
                        for mid in TELEMETRY_STREAMS]
            out += self.requests.pursue(t, self._armed, (self._main_mode, self._sub_mode), self._link_ok,
                                        self._stream_start_s, self._target, self.counters)
            # the setpoint goes last: a lockstep autopilot (the sim's emulator) takes it as the
            # end of this step's frames, so a command sent with it is read at the same tick
            self._setpoint(t, command, out)
        self.counters["sent"] += len(out)
        state = self._state(t, self._held_command_t) if new_state else None
        if state is not None:
            # This step's setpoint (or the one still in force) is what the autopilot holds from
            # this sample to its next: the next state reports its command.
            self._held_command_t = self._sent_command_t
        return LinkOutput(out, state, self.status())

    def status(self) -> dict:
        """Status dict: link_ok, mode, armed, landed, hover_throttle, counters, ..."""
        return {
            "link_ok": self._link_ok,
            "mode": mode_name(self._main_mode, self._sub_mode) if self._target_system else "NONE",
            "armed": self._armed,
            "offboard": self._main_mode == PX4_MAIN_MODE_OFFBOARD,
            "landed": self._landed,
            "hover_throttle": self.hover_throttle,
            "calibrating": self.calibrating,
            "calibration_used_s": self.calibration_used_s,
            "setpoint_source": self._setpoint_source,
            "last_throttle": self._last_sent_throttle,
            "pending": self.requests.pending(),
            "last_ack": dict(self._last_ack),
            "last_statustext": self._statustext,
            **self.counters,
        }

    # ----------------------------------------------------------------- inbound
    def _handle(self, t: float, msg) -> bool:
        """Digest one message; True if it is new state telemetry."""
        try:
            mtype = msg.get_type()
        except Exception:  # noqa: BLE001 - anything odd off the wire is counted, not raised
            self.counters["rejected"] += 1
            return False
        if mtype == "BAD_DATA":
            self.counters["rejected"] += 1
            return False
        self.counters["received"] += 1
        src = msg.get_srcSystem()
        if mtype == "HEARTBEAT":
            return self._on_heartbeat(t, msg)
        if not self._target_system or src != self._target_system:
            return False
        try:
            if mtype == "ATTITUDE_QUATERNION":
                return self._on_attitude(msg)
            if mtype == "LOCAL_POSITION_NED":
                return self._on_position(msg)
            if mtype == "HIGHRES_IMU":
                self._on_imu(msg)
            elif mtype == "EXTENDED_SYS_STATE":
                if msg.landed_state in (mavlink.MAV_LANDED_STATE_ON_GROUND,):
                    self._landed = True
                elif msg.landed_state != mavlink.MAV_LANDED_STATE_UNDEFINED:
                    self._landed = False
            elif mtype == "COMMAND_ACK":
                self._on_ack(t, msg)
            elif mtype == "STATUSTEXT":
                text = msg.text
                self._statustext = text.decode(errors="replace") if isinstance(text, bytes) else str(text)
        except (TypeError, ValueError, AttributeError):
            self.counters["rejected"] += 1
        return False

    def _on_heartbeat(self, t: float, msg) -> bool:
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type in (
            mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER
        ):
            return False  # another client or a GCS, not an autopilot
        if self._target_system and msg.get_srcSystem() != self._target_system:
            return False
        self._target_system = msg.get_srcSystem()
        self._target_component = msg.get_srcComponent()
        self._last_heartbeat_s = t
        self._armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._main_mode, self._sub_mode = decode_custom_mode(msg.custom_mode)
        return False

    def _on_attitude(self, msg) -> bool:
        q = np.array([msg.q1, msg.q2, msg.q3, msg.q4], dtype=float)
        w = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(w))) or abs(
            np.linalg.norm(q) - 1.0
        ) > self.params.max_quat_norm_error:
            self.counters["rejected"] += 1
            return False
        self._tel.quat_enu_flu = frames.quat_ned_frd_to_enu_flu(q)
        self._tel.omega_flu = frames.frd_to_flu(w)
        self._tel.sample_time_s = max(self._tel.sample_time_s, msg.time_boot_ms * 1e-3)
        return True

    def _on_position(self, msg) -> bool:
        if not _finite(msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz):
            self.counters["rejected"] += 1
            return False
        self._tel.p_enu = frames.ned_to_enu(np.array([msg.x, msg.y, msg.z]))
        self._tel.v_enu = frames.ned_to_enu(np.array([msg.vx, msg.vy, msg.vz]))
        self._tel.sample_time_s = max(self._tel.sample_time_s, msg.time_boot_ms * 1e-3)
        return True

    def _on_imu(self, msg) -> None:
        if not _finite(msg.xacc, msg.yacc, msg.zacc, msg.xgyro, msg.ygyro, msg.zgyro):
            self.counters["rejected"] += 1
            return
        self._tel.specific_force_flu = frames.frd_to_flu(np.array([msg.xacc, msg.yacc, msg.zacc]))
        self._calibrate(msg.time_usec * 1e-6)

    def _on_ack(self, t: float, msg) -> None:
        self._last_ack[int(msg.command)] = int(msg.result)
        if msg.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            return
        self.counters["command_denied"] += 1

    # ----------------------------------------------------------------- calibration
    def _calibrate(self, sample_s: float) -> None:
        """Hover-throttle estimate from the specific force along body z (HIGHRES_IMU).

        Flying free at throttle u, the accelerometer reads the thrust alone: f_z = g s(u) / s(h)
        (at any vertical acceleration), so h = s^-1(s(u) g / f_z); the estimate follows it
        through a first-order low-pass with ``calibration_time_constant_s``.

        A pulling cable adds its force to f_z, and nothing on board tells a pull along the
        thrust axis from a thrust error (both are force per mass along body z). So the
        calibration *pauses* (counted in ``calibration_paused``) while the quadrotor observer's
        tau_2^q shows a pull: |tau_2^q| above ``calibration_max_disturbance_m_s2`` (room for the
        thrust error the estimate is still correcting, which tau_2^q also carries; once settled,
        ``calibration_settled_max_disturbance_m_s2``), or its part
        that is not a thrust-axis error, c = tau_2^q - (f_z - a(u)) R e_z with a(u) the thrust
        acceleration the link assumes at u, above ``calibration_max_pull_m_s2`` (a cable pulls
        at an angle; a thrust error cannot leave body z). Correcting f_z by tau_2^q instead
        cannot work: the observer infers tau_2^q from the same thrust model, so the corrected
        estimate would return the current one whatever the truth.
        """
        p = self.params
        tel = self._tel
        prev, self._last_calib_s = self._last_calib_s, sample_s
        if not (self.calibrating and self._armed and not self._landed
                and self._main_mode == PX4_MAIN_MODE_OFFBOARD and self._setpoint_source == "command"):
            return
        if tel.quat_enu_flu is None or tel.specific_force_flu is None or prev is None:
            return
        tilt = math.acos(min(1.0, max(-1.0, so3.quat_to_rot(tel.quat_enu_flu)[2, 2])))
        f_z = float(tel.specific_force_flu[2])
        if (abs(float(tel.v_enu[2])) > p.calibration_max_vz_m_s or tilt > p.calibration_max_tilt_rad
                or float(np.max(np.abs(tel.omega_flu))) > p.calibration_max_rate_rad_s
                or f_z < 0.3 * p.gravity_m_s2):
            return
        dt = min(max(sample_s - prev, 0.0), 0.1)
        if self._pulled(f_z):
            self.counters["calibration_paused"] += 1
            return
        k = p.thrust_model_factor
        h_meas = normalized_thrust_inverse(
            normalized_thrust(self._last_sent_throttle, k) * p.gravity_m_s2 / f_z, k
        )
        self.calibration_used_s += dt
        alpha = dt / (p.calibration_time_constant_s + dt)
        lo, hi = p.hover_throttle_bounds
        self.hover_throttle = float(np.clip(self.hover_throttle + alpha * (h_meas - self.hover_throttle), lo, hi))

    def _pulled(self, f_z: float) -> bool:
        """The observer's tau_2^q shows an external pull (see :meth:`_calibrate`)."""
        tau = self._disturbance
        if tau is None or self._tel.quat_enu_flu is None:
            return False
        p = self.params
        z_body = so3.quat_to_rot(self._tel.quat_enu_flu)[:, 2]
        thrust_axis_error = f_z - self.accel_for_throttle(self._last_sent_throttle)
        pull = tau - thrust_axis_error * z_body
        settled = self.calibration_used_s >= 3.0 * p.calibration_time_constant_s
        max_disturbance = (p.calibration_settled_max_disturbance_m_s2 if settled
                           else p.calibration_max_disturbance_m_s2)
        return bool(np.linalg.norm(tau) > max_disturbance
                    or np.linalg.norm(pull) > p.calibration_max_pull_m_s2)

    # ----------------------------------------------------------------- link
    def _update_link(self, t: float) -> None:
        ok = self._last_heartbeat_s is not None and t - self._last_heartbeat_s <= self.params.peer_timeout_s
        if self._link_ok and not ok:
            self.counters["link_lost_events"] += 1
            self._streams_requested = False  # ask again when the autopilot is back (it may have rebooted)
        self._link_ok = ok

    @property
    def _target(self) -> proto.Target:
        return self._target_system, self._target_component

    def _own_heartbeat(self, t: float, out: list) -> None:
        if t - self._last_own_heartbeat_s >= self.params.heartbeat_period_s:
            self._last_own_heartbeat_s = t
            out.append(proto.onboard_heartbeat())

    # ----------------------------------------------------------------- setpoints
    def _valid_command(self, c: QuadrotorCommand | None) -> bool:
        if c is None:
            return False
        try:
            rates = np.asarray(c.body_rates, dtype=float)
            ok = rates.shape == (3,) and np.all(np.isfinite(rates)) and _finite(c.t, c.thrust_accel)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            self.counters["rejected"] += 1
        return bool(ok)

    def _setpoint(self, t: float, command: QuadrotorCommand | None, out: list) -> None:
        p = self.params
        fresh = self._valid_command(command) and t - command.t <= p.command_timeout_s
        new = fresh and command.t != self._last_command_t
        if fresh:
            self._stale = False
            self._stale_land_done = False
        elif self._last_command_t is not None and not self._stale:
            self._stale = True
            self.counters["stale_command_events"] += 1
        if self._stale and not self._stale_land_done and self._last_command_t is not None and (
            t - self._last_command_t > p.stale_land_s and self._armed and not self._landed
            and self._main_mode == PX4_MAIN_MODE_OFFBOARD
        ):
            self._stale_land_done = True
            self.counters["land_requests"] += 1
            self.requests.land()
        if not new and t - self._last_setpoint_s < 1.0 / p.setpoint_min_rate_hz - 1e-9:
            return
        if fresh:
            self._last_command_t = command.t
            throttle = self.throttle_for_accel(command.thrust_accel)
            rates_frd = frames.flu_to_frd(command.body_rates)
            stamp_s = command.t
            self._sent_command_t = command.t
            self._setpoint_source = "command"
        else:
            hover = self._last_command_t is not None and not self._landed
            throttle = self.hover_throttle if hover else p.idle_throttle
            rates_frd = np.zeros(3)
            stamp_s = self._tel.sample_time_s if p.use_autopilot_time else t
            self._sent_command_t = None
            self._setpoint_source = "hover" if hover else "idle"
        if self._stream_start_s is None:
            self._stream_start_s = t
        self._last_setpoint_s = t
        self._last_sent_throttle = float(throttle)
        out.append(proto.rates_thrust_setpoint(round(max(stamp_s, 0.0) * 1000.0), self._target, rates_frd, throttle))

    # ----------------------------------------------------------------- state
    def _state(self, t: float, command_t: float | None) -> QuadrotorState | None:
        tel = self._tel
        if tel.quat_enu_flu is None or tel.p_enu is None:
            return None
        return QuadrotorState(
            t=tel.sample_time_s if self.params.use_autopilot_time else t,
            p_world=tel.p_enu.copy(), v_world=tel.v_enu.copy(), quat_wxyz=tel.quat_enu_flu.copy(),
            omega_body=tel.omega_flu.copy(), armed=self._armed,
            offboard=self._main_mode == PX4_MAIN_MODE_OFFBOARD, landed=self._landed, command_t=command_t)
