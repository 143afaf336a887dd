"""px4_link: the quadrotor's offboard link to PX4, the pure part (the socket lives in
:mod:`cabletow.shells.px4_link`).

Wraps :class:`cabletow.quadrotor.px4_link.Px4LinkLogic`. Its MAVLink traffic is an ordinary
input and output: the shell hands it the frames the socket read (``PX4_MAVLINK_RX``, in the
inbox like any message) and sends the frames it produced (``PX4_MAVLINK_TX``); both channels
are published, so the log holds them and a replay re-runs px4_link's conversions (NED/FRD <->
ENU/FLU, thrust <-> throttle, mode logic) like every other node's. The node touches no socket
or clock.

Inputs:
  QUADROTOR_COMMAND (quadrotor_mpc, ``lag``): a^q [m/s^2], omega^q FLU [rad/s] and the mission's
  request (1 arm + offboard, 2 land, 3 disarm; a level, asserted while it is sent). px4_link
  steps before the MPC in a tick (the MPC needs this tick's state), so it forwards the MPC's
  previous-tick command: a fixed one-tick (10 ms) transport delay.
  QUADROTOR_OBSERVER (quadrotor_observer, ``lag``, never waited for): tau_2^q, the pull on the
  quadrotor per kg; the hover-throttle calibration pauses while it shows a cable pulling. The
  observer steps before the MPC whose command this step waits for, so its message of the
  previous tick is always in.
  PX4_MAVLINK_RX (the shell, ``history``): the raw frames the socket read before the step, from
  the autopilot: HEARTBEAT, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HIGHRES_IMU,
  EXTENDED_SYS_STATE, COMMAND_ACK, STATUSTEXT. Frames that do not parse (bad CRC, truncated,
  garbage) are counted (``bad_frames``) and dropped.
Outputs:
  QUADROTOR_STATE (world ENU / body FLU, stamped with the autopilot's sample time) whenever
  new telemetry arrived, with ``command_utime`` the stamp of the command whose setpoint the
  autopilot held since the previous sample (0: hover or idle; see
  :mod:`cabletow.quadrotor.px4_link`); PX4_MAVLINK_TX, the frames to the autopilot: HEARTBEAT, SET_MESSAGE_INTERVAL requests,
  COMMAND_LONG arm / set-mode (retried until the HEARTBEAT shows them; COMMAND_ACK results
  recorded, denials counted) and SET_ATTITUDE_TARGET (type_mask 128, thrust + FRD rates) at
  every step, stamped ``time_boot_ms`` = the step's time in ms (what the lockstep sim plant
  waits for), from the first autopilot HEARTBEAT on, OFFBOARD requested only after
  ``link.offboard_prestream_s`` of stream.
  FAULT_EVENT on every fallback transition, and ``detected`` when the autopilot denies a
  command (COMMAND_ACK) or a request is given up after its retries.
  The node packs its own frames (its ids, its sequence numbers): what it logs is what is sent.

Safe behaviours (``self.fallback``): ``hover_setpoint`` (command stale > ``link.command_timeout_s``
while airborne: hover throttle, zero rates), ``land_request`` (still stale after
``link.stale_land_s`` in OFFBOARD: AUTO.LAND requested once), ``link_lost`` (no autopilot
HEARTBEAT for ``link.peer_timeout_s``; state publishing stops with the telemetry).

Hover throttle: ``link.hover_throttle`` is the initial value; with ``calibrate`` on,
the logic refines it from the IMU's specific force over ``calibration_duration_s`` of commanded
flight in which no cable pulls (it attributes every thrust error to the throttle curve, so it
pauses while the observer's tau_2^q shows a pull, see
:meth:`~cabletow.quadrotor.px4_link.Px4LinkLogic._calibrate`), then stops. ``calibrate`` is
tunable: setting it to 1 live starts a new run.
"""

from __future__ import annotations

from dataclasses import replace

from cabletow import channels, codec, msgs
from cabletow.nodes.events import FAULT_EVENT, FallbackEvents
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadrotor.px4_link import LinkOutput, Px4LinkLogic
from cabletow.quadrotor.px4_link_params import Px4LinkParams
from cabletow.quadrotor.px4_protocol import mavlink_codec, parse_frames
from cabletow.runtime.node import Inbox, Input, Node, Outputs, to_utime

STATE, COMMAND, OBSERVER = "QUADROTOR_STATE", "QUADROTOR_COMMAND", "QUADROTOR_OBSERVER"
MAVLINK_RX, MAVLINK_TX = "PX4_MAVLINK_RX", "PX4_MAVLINK_TX"
assert all(c in channels.CHANNELS for c in (STATE, COMMAND, OBSERVER, MAVLINK_RX, MAVLINK_TX))

REQUEST_NONE, REQUEST_FLY, REQUEST_LAND, REQUEST_DISARM = 0, 1, 2, 3


def event(t: float, kind: str, process: str, detail: str) -> msgs.fault_event_t:
    m = msgs.fault_event_t()
    m.utime = to_utime(t)
    m.kind, m.process, m.detail, m.spec = kind, process, detail, ""
    return m


def frames_msg(frames: list[bytes]) -> msgs.mavlink_frames_t:
    m = msgs.mavlink_frames_t()
    m.data = b"".join(frames)
    m.n_bytes, m.n_frames = len(m.data), len(frames)
    return m


PERIOD_S = 0.01
"""Default step period [s]."""
DEFAULT_LINK = Px4LinkParams(setpoint_min_rate_hz=1.0 / PERIOD_S)
"""The link logic's defaults in this node: a setpoint at every step, even when the command did
not change (the lockstep plant waits for one stamped with each px4_link tick)."""


@parameters
class Px4LinkNodeParams:
    period_s: float = param(PERIOD_S, "s", (1e-3, 0.1))
    """Step period (100 Hz: the MPC's rate and the telemetry rate requested from PX4)."""
    command_period_s: float = param(0.01, "s", (1e-3, 0.1))
    """The MPC's period (lockstep waits for its previous tick)."""
    command_max_age_s: float = param(0.5, "s", (1e-3, 5.0))
    """The driver hides older commands; the logic's ``command_timeout_s`` decides hover."""
    stamp_setpoints_with_step_time: bool = param(True, UNITLESS)
    """SET_ATTITUDE_TARGET.time_boot_ms = the step's time (else the command's stamp)."""
    calibrate: bool = param(True, UNITLESS, tunable=True)
    """Run the in-flight hover-throttle calibration (see module doc); set live to restart it.
    The thrust px4_link's curve assumes is rarely within 10 % of the motors' (``px4.thrust_error``
    in the sim); the calibration reaches the true hover throttle within 0.3 % in ``indoor``."""
    calibration_duration_s: float = param(5.0, "s", (0.0, 600.0), tunable=True)
    """Length of a calibration run, counted in commanded airborne OFFBOARD flight the estimate
    was updated in (not while paused by a pull)."""
    observer_max_age_s: float = param(0.1, "s", (1e-3, 5.0))
    """An older QUADROTOR_OBSERVER is ignored (the calibration then runs unguarded)."""
    link: Px4LinkParams = DEFAULT_LINK
    """The link logic's parameters (hover throttle, time-outs, retries, telemetry rate)."""


class Px4LinkNode(Node):
    name = "px4_link"
    outputs = (STATE, FAULT_EVENT, MAVLINK_TX)

    def __init__(self, params: Px4LinkNodeParams = Px4LinkNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.inputs = (Input(COMMAND, params.command_max_age_s, period_s=params.command_period_s, lag=True),
                       Input(MAVLINK_RX, params.link.peer_timeout_s, history=True),
                       Input(OBSERVER, params.observer_max_age_s, lag=True))
        self.logic = Px4LinkLogic(params.link)
        self.events = FallbackEvents(self.name)
        link = params.link
        self._codec = mavlink_codec(link.system_id, link.component_id)
        """Packs what this node sends and parses what it receives."""
        self.bad_frames = 0
        """Received frames that did not parse (bad CRC, truncated, garbage) [-]."""
        self.shell_counts: dict[str, int] = {}
        """The shell's own figures (telemetry time-outs, send errors), for STATUS."""
        self.last_output: LinkOutput | None = None
        self.calibrated_s = 0.0
        self._calibration_start_used_s = 0.0
        self._calibration_active = False
        self._t_prev: float | None = None
        self._was_link_ok = False
        self._land_requests_seen = 0
        self._counts: dict[str, int] = {}
        self._landing = False
        if params.calibrate:
            self._start_calibration()

    # ------------------------------------------------------------------ MAVLink
    def _received(self, inbox: Inbox) -> list:
        """The messages of every PX4_MAVLINK_RX since the last step, in arrival order."""
        out: list = []
        for batch in inbox.all(MAVLINK_RX):
            good, bad = parse_frames(self._codec, bytes(batch.data))
            out += good
            self.bad_frames += bad
        return out

    def _pack(self, messages: list) -> list[bytes]:
        return [m.pack(self._codec) for m in messages]

    # ------------------------------------------------------------------ calibration
    def _start_calibration(self) -> None:
        self.logic.request("calibrate_start")
        self._calibration_active = True
        self.calibrated_s = 0.0
        self._calibration_start_used_s = self.logic.calibration_used_s

    def _stop_calibration(self) -> None:
        self.logic.request("calibrate_stop")
        self._calibration_active = False

    def on_params_changed(self) -> None:
        if self.params.calibrate and not self._calibration_active:
            self._start_calibration()
        elif not self.params.calibrate and self._calibration_active:
            self._stop_calibration()

    def _advance_calibration(self, t: float, status: dict) -> None:
        if not self._calibration_active:
            return
        self.calibrated_s = status["calibration_used_s"] - self._calibration_start_used_s
        if self.calibrated_s >= self.params.calibration_duration_s:
            self._stop_calibration()
            self.params = replace(self.params, calibrate=False)

    # ------------------------------------------------------------------ step
    def _apply_request(self, request: int) -> None:
        if request == REQUEST_FLY:
            self.logic.request("arm")
            self.logic.request("offboard")
        elif request == REQUEST_LAND:
            self.logic.request("land")
        elif request == REQUEST_DISARM:
            self.logic.request("disarm")

    def step(self, t: float, inbox: Inbox) -> Outputs:
        inbound = self._received(inbox)
        cmd_msg = inbox.get(COMMAND)
        command = None
        if cmd_msg is not None:
            command = codec.quadrotor_command_from_msg(cmd_msg)
            if t - command.t <= self.params.link.command_timeout_s:
                request, _ = codec.quadrotor_command_meta_from_msg(cmd_msg)
                self._apply_request(request)  # only a live MPC's requests count
        obs = inbox.get(OBSERVER)
        tau_2 = None
        if obs is not None and obs.enabled and obs.valid:
            tau_2 = codec.quadrotor_observer_from_msg(obs).tau_2
        out = self.logic.step(t, inbound, command, tau_2)
        self.last_output = out
        if self.params.stamp_setpoints_with_step_time:
            ms = int(round(t * 1000.0)) & 0xFFFFFFFF
            for m in out.messages:
                if m.get_type() == "SET_ATTITUDE_TARGET":
                    m.time_boot_ms = ms
        sent = self._pack(out.messages)
        st = out.status
        self._advance_calibration(t, st)
        self._t_prev = t

        if st["land_requests"] > self._land_requests_seen:
            self._land_requests_seen, self._landing = st["land_requests"], True
        if st["setpoint_source"] == "command" or not st["armed"]:
            self._landing = False
        fallback, detail = "", ""
        if self._was_link_ok and not st["link_ok"]:
            fallback, detail = "link_lost", f"no autopilot HEARTBEAT for > {self.params.link.peer_timeout_s:g} s"
        elif self._landing:
            fallback, detail = "land_request", (f"command stale > {self.params.link.stale_land_s:g} s: "
                                                "AUTO.LAND requested")
        elif st["setpoint_source"] == "hover":
            fallback, detail = "hover_setpoint", f"command stale > {self.params.link.command_timeout_s:g} s"
        if st["link_ok"]:
            self._was_link_ok = True
        self.fallback = fallback

        result: Outputs = {}
        if sent:
            result[MAVLINK_TX] = frames_msg(sent)
        detected = self._detections(t, st)
        if out.state is not None:
            main, sub = self.logic.mode
            result[STATE] = codec.quadrotor_state_to_msg(out.state, self.logic.specific_force_flu, main, sub)
        events = detected + self.events.update(t, fallback, detail)
        if events:
            result[FAULT_EVENT] = events
        return result

    def _detections(self, t: float, st: dict) -> list:
        """FAULT_EVENT ``detected`` for a denied command (COMMAND_ACK) or a request given up."""
        out = []
        for key, what in (("command_denied", "autopilot denied a command"),
                          ("failed_requests", "request given up after retries")):
            if st[key] > self._counts.get(key, 0):
                acks = ", ".join(f"{cmd}:{res}" for cmd, res in st["last_ack"].items())
                text = f"{what} (COMMAND_ACK command:result {acks}; {st['last_statustext']!r})"
                out.append(event(t, "detected", self.name, text))
            self._counts[key] = st[key]
        return out

    def safe_output(self, t: float, reason: str) -> Outputs:
        """A step failed: send the hover (or idle) setpoint the logic would use without a
        command, and publish no state."""
        self.fallback = "hover_setpoint"
        try:
            out = self.logic.step(t, [], None)
        except Exception:  # noqa: BLE001 - the logic itself is broken: send nothing
            return {}
        ms = int(round(t * 1000.0)) & 0xFFFFFFFF
        for m in out.messages:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                m.time_boot_ms = ms
        result: Outputs = {MAVLINK_TX: frames_msg(self._pack(out.messages))} if out.messages else {}
        events = self.events.update(t, self.fallback, reason)
        if events:
            result[FAULT_EVENT] = events
        return result

    def status_values(self) -> dict[str, float]:
        out = self.last_output
        if out is None:
            return {}
        st = out.status
        keys = ("sent", "received", "rejected", "stale_command_events", "land_requests", "link_lost_events",
                "command_retries", "command_denied", "failed_requests", "calibration_paused")
        values = {k: float(st[k]) for k in keys}
        values.update({
            "link_ok": float(st["link_ok"]), "armed": float(st["armed"]), "offboard": float(st["offboard"]),
            "landed": float(st["landed"]), "hover_throttle": float(st["hover_throttle"]),
            "calibrating": float(st["calibrating"]), "calibrated_s": self.calibrated_s,
            "last_throttle": float(st["last_throttle"]),
            "px4_main_mode": float(self.logic.mode[0]), "px4_sub_mode": float(self.logic.mode[1]),
            "autopilot_time_s": float(self.logic.autopilot_time_s), "bad_frames": float(self.bad_frames),
        })
        values.update({k: float(n) for k, n in self.shell_counts.items()})
        return values
