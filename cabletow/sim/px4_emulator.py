"""A PX4 stand-in for the sim plant: MAVLink like PX4 SITL on the onboard link, plus the inner loops.

Two parts:

* :class:`Px4Logic` — pure: the commander state machine (arming, modes, offboard-loss failsafe,
  land detector, auto-disarm), the MAVLink command/setpoint handling, the telemetry streams and
  the controllers (body-rate PID at every physics call; a cascaded position controller for
  HOLD/POSCTL and AUTO.LAND). Time is the simulation time ``t`` [s] passed in; PX4's
  ``time_boot_ms``/``time_usec`` are derived from it (boot at t = 0).
* :class:`~cabletow.sim.px4_emulator_udp.Px4Emulator` — the I/O shell: a non-blocking UDP socket bound to 127.0.0.1:14580 that
  sends to 127.0.0.1:14540 (PX4 SITL's onboard ports, ``mavlink start -u 14580 -o 14540 -m
  onboard``), using the pymavlink codec.

Sim-plant use per physics step (1 kHz) at time t, true state x, specific force f_body::

    emu.observe(t, x, f_body)        # telemetry is sampled from this
    emu.poll(t)                      # read MAVLink, answer commands, send due streams
    if lockstep and control tick:    # wait for the setpoint computed from this tick's state
        while emu.last_setpoint_time_boot_ms < tick_ms and emu.wait_for_input(timeout):
            emu.poll(t)
    thrust_n, torque_body_nm = emu.update(t)     # apply along body +z / about body FLU axes

Thrust curve (PX4's THR_MDL_FAC family, the one px4_link assumes):
``curve(u) = 4 rotor_max_thrust_n (k u^2 + (1 - k) u)`` for throttle u in [0, 1], with k chosen
so that ``u = hover_throttle`` (MPC_THR_HOVER) hovers ``model.mass_kg`` on it:
k = (h - r) / (h - h^2), r = m g / (4 rotor_max). Defaults: h = 0.5, r = 0.401, k = 0.395.
The motors deliver less (``thrust_error``, ``battery_sag_per_min``)::

    thrust_n = (1 - thrust_error) battery(t) curve(u),  battery(t) = max(1 - battery_sag_per_min t / 60, 0.5)

so the throttle that really hovers (:meth:`Px4Logic.true_hover_throttle`) is above h, and rises
as the battery sags: what px4_link's hover-throttle calibration has to find.

Telemetry: ATTITUDE_QUATERNION, ATTITUDE and LOCAL_POSITION_NED carry EKF2's estimate, the truth
with the noise, drift and latency of ``params.estimator``
(:mod:`cabletow.sim.px4_emulator_estimator`); HIGHRES_IMU the true specific force (the sim plant
passes it to ``observe``) and the true body rates. The position controller (HOLD, LAND) flies
on the estimate, as PX4's does.

Default stream rates are PX4's for an onboard-mode link (``mavlink_main.cpp``,
MAVLINK_MODE_ONBOARD): HIGHRES_IMU 50 Hz, ATTITUDE_QUATERNION 50 Hz, ATTITUDE 100 Hz,
LOCAL_POSITION_NED 30 Hz, EXTENDED_SYS_STATE 5 Hz, HEARTBEAT 1 Hz. MAV_CMD_SET_MESSAGE_INTERVAL
(param1 message id, param2 interval [us], -1 disables, 0 restores the default) changes them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from cabletow import frames
from cabletow.math import so3
from cabletow.models.quadrotor import DEFAULT as DEFAULT_QUADROTOR
from cabletow.models.quadrotor import GRAVITY_M_S2, QuadrotorModel
from cabletow.quadrotor import px4_protocol as proto
from cabletow.quadrotor.px4_protocol import MODE_LAND, MODE_LOITER, MODE_OFFBOARD, MODE_POSCTL
from cabletow.sim.px4_emulator_params import (
    REQUIRED_PARAMS,
    STREAM_IDS,
    SUPPORTED_MODES,
    Px4EmulatorParams,
    thrust_factor,
    true_hover_throttle,
)
from cabletow.sim.px4_emulator_estimator import TelemetryErrors
from cabletow.types import QuadrotorState

@dataclass
class _Setpoint:
    rates_flu: np.ndarray
    throttle: float
    time_boot_ms: int
    received_s: float


class Px4Logic:
    """The emulated PX4 (pure). See the module doc for the call sequence.

    ``observe(t, state, specific_force_body)`` stores the true state (world ENU, body FLU) and
    the specific force [m/s^2] (body FLU, +9.81 on z at rest); ``handle_message(t, msg)`` digests
    one MAVLink message and returns the replies; ``due_messages(t)`` returns the telemetry due at
    ``t``; ``update(t)`` runs commander and controllers and returns
    ``(thrust_n, torque_body_nm)``: collective thrust along body +z [N] and body torque FLU [N·m].
    """

    def __init__(self, params: Px4EmulatorParams | None = None,
                 model: QuadrotorModel = DEFAULT_QUADROTOR) -> None:
        self.params = p = params or Px4EmulatorParams()
        self.model = model
        self.weight_n = model.mass_kg * GRAVITY_M_S2
        self.max_thrust_n = 4.0 * model.rotor_max_thrust_n
        self.thrust_model_factor = proto.thrust_model_factor_for_hover(
            p.hover_throttle, self.weight_n / self.max_thrust_n)
        if p.offboard_loss_action not in ("hold", "land"):
            raise ValueError("offboard_loss_action must be 'hold' or 'land'")
        self._inertia = np.asarray(model.inertia_kg_m2, dtype=float)
        # commander
        self.armed = False
        self.mode: tuple[int, int] = MODE_POSCTL
        self.landed = True
        self.failsafe = False
        self._takeoff_seen = False
        self._arm_time_s = 0.0
        self._landed_since_s = 0.0
        self._low_thrust_time_s = 0.0
        self._hold_target: np.ndarray | None = None
        self._hold_yaw = 0.0
        # setpoints
        self._setpoint: _Setpoint | None = None
        self._sp_rx_times: deque[float] = deque()
        # vehicle
        self._state: QuadrotorState | None = None
        self._specific_force = np.array([0.0, 0.0, GRAVITY_M_S2])
        self.telemetry = TelemetryErrors(p.estimator, np.random.default_rng(p.seed))
        """The estimate the telemetry reports (EKF2's errors on the observed truth)."""
        # controllers
        self._t_prev: float | None = None
        self._rate_int = np.zeros(3)
        self._vel_int = np.zeros(3)
        self._omega_prev: np.ndarray | None = None
        self._last_rate_run_s = -math.inf
        self._torque = np.zeros(3)
        self._thrust_n = 0.0
        # streams
        self._default_interval = {n: 1.0 / hz for n, hz in p.stream_rates_hz if hz > 0}
        self._interval = dict(self._default_interval)
        self._next_due = {n: 0.0 for n in STREAM_IDS}
        self._outbox: list = []
        self.counters = {"setpoints": 0, "rejected": 0, "commands": 0, "failsafes": 0}

    # ----------------------------------------------------------------- thrust curve
    def throttle_to_thrust_n(self, throttle: float) -> float:
        """Collective thrust [N] at throttle u [0..1]: 4 rotor_max (k u^2 + (1 - k) u)."""
        return self.max_thrust_n * proto.normalized_thrust(throttle, self.thrust_model_factor)

    def thrust_n_to_throttle(self, thrust_n: float) -> float:
        """Throttle [0..1] giving ``thrust_n`` [N] on the curve (clipped to the achievable range)."""
        return proto.normalized_thrust_inverse(thrust_n / self.max_thrust_n, self.thrust_model_factor)

    def thrust_factor(self, t: float) -> float:
        """Delivered thrust / the curve's at time ``t`` [s]: (1 - thrust_error) battery(t) [-]."""
        return thrust_factor(t, self.params.thrust_error, self.params.battery_sag_per_min)

    def motor_thrust_n(self, throttle: float, t: float) -> float:
        """Collective thrust the motors deliver [N] at throttle u [0..1] and time ``t`` [s]."""
        return self.thrust_factor(t) * self.throttle_to_thrust_n(throttle)

    def true_hover_throttle(self, t: float) -> float:
        """Throttle [0..1] whose delivered thrust holds ``model.mass_kg`` up at ``t`` [s]."""
        p = self.params
        return true_hover_throttle(t, p.thrust_error, p.battery_sag_per_min, p.hover_throttle,
                                   self.thrust_model_factor)

    # ----------------------------------------------------------------- public state
    @property
    def mode_name(self) -> str:
        return proto.mode_name(*self.mode)

    @property
    def last_setpoint_time_boot_ms(self) -> int:
        """``time_boot_ms`` of the latest accepted SET_ATTITUDE_TARGET (-1 if none yet)."""
        return self._setpoint.time_boot_ms if self._setpoint is not None else -1

    def setpoint_rate_hz(self, t: float) -> float:
        """Accepted setpoints per second over the last ``offboard_signal_window_s``."""
        w = self.params.offboard_signal_window_s
        while self._sp_rx_times and self._sp_rx_times[0] < t - w:
            self._sp_rx_times.popleft()
        return len(self._sp_rx_times) / w

    def stream_interval_s(self, name: str) -> float | None:
        """Current interval of stream ``name`` [s], None when disabled."""
        return self._interval.get(name)

    # ----------------------------------------------------------------- plant side
    def observe(self, t: float, state: QuadrotorState, specific_force_body: np.ndarray | None = None) -> None:
        """Store the true state and body specific force [m/s^2] sampled at ``t`` [s]."""
        self._state = state
        self.telemetry.observe(t, state)
        if specific_force_body is not None:
            f = np.asarray(specific_force_body, dtype=float)
            if f.shape == (3,) and np.all(np.isfinite(f)):
                self._specific_force = f.copy()

    def update(self, t: float, state: QuadrotorState | None = None,
               specific_force_body: np.ndarray | None = None) -> tuple[float, np.ndarray]:
        """Commander + controllers at ``t`` [s] -> (thrust_n [N], torque_body_nm FLU [N·m])."""
        if state is not None:
            self.observe(t, state, specific_force_body)
        p = self.params
        dt = 0.0 if self._t_prev is None else min(max(t - self._t_prev, 0.0), p.max_dt_s)
        self._t_prev = t
        x = self._state
        if x is None:
            return 0.0, np.zeros(3)
        self._check_offboard_loss(t)
        if not self.armed:
            self._rate_int[:] = 0.0
            self._vel_int[:] = 0.0
            self._thrust_n, self._torque = 0.0, np.zeros(3)
            return 0.0, np.zeros(3)

        if self.mode == MODE_OFFBOARD and self._setpoint is not None:
            throttle, rate_sp = self._setpoint.throttle, self._setpoint.rates_flu
        elif self.landed:
            throttle, rate_sp = p.idle_throttle, np.zeros(3)
        else:
            est = self.telemetry.estimate(t) or x  # PX4 flies on its estimate
            throttle, rate_sp = self._position_control(est, dt, descend=self.mode == MODE_LAND)
        thrust_n = self.throttle_to_thrust_n(throttle)
        self._land_detector(t, x, thrust_n, dt)
        self._auto_disarm(t)
        if not self.armed:
            self._thrust_n, self._torque = 0.0, np.zeros(3)
            return 0.0, np.zeros(3)
        if t - self._last_rate_run_s >= p.rate_control_period_s - 1e-9:
            self._torque = self._rate_control(x.omega_body, rate_sp, t - self._last_rate_run_s
                                              if math.isfinite(self._last_rate_run_s) else dt)
            self._last_rate_run_s = t
        self._thrust_n = self.motor_thrust_n(throttle, t)
        return self._thrust_n, self._torque.copy()

    # ----------------------------------------------------------------- controllers
    def _rate_control(self, omega: np.ndarray, rate_sp: np.ndarray, dt: float) -> np.ndarray:
        """Body-rate PID (FLU): torque = J (P e + I ∫e - D d(omega)/dt), clamped."""
        p = self.params
        dt = min(max(dt, 0.0), p.max_dt_s)
        omega = np.asarray(omega, dtype=float)
        err = np.asarray(rate_sp, dtype=float) - omega
        if not self.landed and dt > 0.0:
            lim = np.asarray(p.rate_integrator_limit_rad_s2)
            self._rate_int = np.clip(self._rate_int + np.asarray(p.rate_i_1_s2) * err * dt, -lim, lim)
        elif self.landed:
            self._rate_int[:] = 0.0
        domega = np.zeros(3) if (self._omega_prev is None or dt <= 0.0) else (omega - self._omega_prev) / dt
        self._omega_prev = omega.copy()
        acc = np.asarray(p.rate_p_1_s) * err + self._rate_int - np.asarray(p.rate_d) * domega
        lim_t = np.asarray(p.max_torque_nm)
        return np.clip(self._inertia * acc, -lim_t, lim_t)

    def _position_control(self, x: QuadrotorState, dt: float, descend: bool) -> tuple[float, np.ndarray]:
        """Cascaded position -> velocity -> thrust vector -> attitude controller (ENU).

        Returns (throttle [0..1], body-rate setpoint FLU [rad/s]).
        """
        p = self.params
        if self._hold_target is None:
            self._capture_hold(x)
        pos = np.asarray(x.p_world, dtype=float)
        vel = np.asarray(x.v_world, dtype=float)
        e_p = self._hold_target - pos
        v_sp = np.array([p.pos_p_xy_1_s * e_p[0], p.pos_p_xy_1_s * e_p[1], p.pos_p_z_1_s * e_p[2]])
        n_xy = float(np.hypot(v_sp[0], v_sp[1]))
        if n_xy > p.vel_max_xy_m_s:
            v_sp[:2] *= p.vel_max_xy_m_s / n_xy
        v_sp[2] = -p.land_speed_m_s if descend else float(np.clip(v_sp[2], -p.vel_max_down_m_s, p.vel_max_up_m_s))
        e_v = v_sp - vel
        gains_i = np.array([p.vel_i_xy_1_s2, p.vel_i_xy_1_s2, p.vel_i_z_1_s2])
        lim = p.vel_integrator_limit_m_s2
        self._vel_int = np.clip(self._vel_int + gains_i * e_v * dt, -lim, lim)
        acc = np.array([p.vel_p_xy_1_s, p.vel_p_xy_1_s, p.vel_p_z_1_s]) * e_v + self._vel_int
        f = self.model.mass_kg * (acc + np.array([0.0, 0.0, GRAVITY_M_S2]))
        f[2] = max(f[2], 0.1 * self.weight_n)
        f_xy_max = f[2] * math.tan(p.max_tilt_rad)
        n_fxy = float(np.hypot(f[0], f[1]))
        if n_fxy > f_xy_max:
            f[:2] *= f_xy_max / n_fxy
        z_des = f / np.linalg.norm(f)
        x_c = np.array([math.cos(self._hold_yaw), math.sin(self._hold_yaw), 0.0])
        y_b = np.cross(z_des, x_c)
        y_b /= np.linalg.norm(y_b)
        r_des = np.column_stack([np.cross(y_b, z_des), y_b, z_des])
        q = so3.quat_normalize(x.quat_wxyz)
        r = so3.quat_to_rot(q)
        thrust_n = max(float(f @ r[:, 2]), 0.0)
        # attitude error (body): rate_sp = P * vee(R^T R_des - R_des^T R) / 2 (small-angle axis)
        e_r = r.T @ r_des
        err = 0.5 * np.array([e_r[2, 1] - e_r[1, 2], e_r[0, 2] - e_r[2, 0], e_r[1, 0] - e_r[0, 1]])
        rmax = np.asarray(self.model.max_body_rate_rad_s)
        rate_sp = np.clip(np.asarray(p.att_p_1_s) * err, -rmax, rmax)
        return self.thrust_n_to_throttle(thrust_n), rate_sp

    def _capture_hold(self, x: QuadrotorState) -> None:
        self._hold_target = np.asarray(x.p_world, dtype=float).copy()
        self._hold_yaw = so3.quat_to_euler_zyx(so3.quat_normalize(x.quat_wxyz))[2]
        self._vel_int[:] = 0.0

    # ----------------------------------------------------------------- commander
    def _set_mode(self, mode: tuple[int, int]) -> None:
        if mode != self.mode and mode != MODE_OFFBOARD and self._state is not None:
            self._capture_hold(self._state)
        self.mode = mode

    def _check_offboard_loss(self, t: float) -> None:
        if self.mode != MODE_OFFBOARD or not self.armed:
            return
        last = self._setpoint.received_s if self._setpoint is not None else -math.inf
        if t - last > self.params.offboard_loss_timeout_s:
            self.failsafe = True
            self.counters["failsafes"] += 1
            action = self.params.offboard_loss_action
            self._set_mode(MODE_LAND if action == "land" else MODE_LOITER)
            self._say(mavlink.MAV_SEVERITY_WARNING, f"Failsafe: offboard lost, {action}")

    def _land_detector(self, t: float, x: QuadrotorState, thrust_n: float, dt: float) -> None:
        p = self.params
        vz = float(x.v_world[2])
        if self.landed:
            if thrust_n > p.takeoff_thrust_ratio * self.weight_n:
                self.landed = False
                self._takeoff_seen = True
                self._low_thrust_time_s = 0.0
            return
        if thrust_n < p.landed_max_thrust_ratio * self.weight_n and abs(vz) < p.landed_max_vz_m_s:
            self._low_thrust_time_s += dt
            if self._low_thrust_time_s >= p.landed_time_s:
                self.landed = True
                self._landed_since_s = t
                self._rate_int[:] = 0.0
                self._vel_int[:] = 0.0
        else:
            self._low_thrust_time_s = 0.0

    def _auto_disarm(self, t: float) -> None:
        p = self.params
        if not (self.armed and self.landed):
            return
        if (self._takeoff_seen and t - self._landed_since_s >= p.disarm_land_s) or (
            not self._takeoff_seen and t - self._arm_time_s >= p.disarm_preflight_s
        ):
            self._disarm()
            self._say(mavlink.MAV_SEVERITY_INFO, "Disarmed by auto disarm on land")

    def _disarm(self) -> None:
        self.armed = False
        self.failsafe = False
        self._rate_int[:] = 0.0
        self._vel_int[:] = 0.0

    def _say(self, severity: int, text: str) -> None:
        self._outbox.append(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    # ----------------------------------------------------------------- MAVLink in
    def handle_message(self, t: float, msg) -> list:
        """Digest one received message at ``t`` [s]; returns the replies (COMMAND_ACK, ...)."""
        try:
            mtype = msg.get_type()
            if mtype == "SET_ATTITUDE_TARGET":
                self._on_setpoint(t, msg)
                return []
            if mtype == "COMMAND_LONG":
                if msg.target_system not in (0, self.params.system_id):
                    return []
                return self._on_command(t, msg)
        except (AttributeError, TypeError, ValueError):
            self.counters["rejected"] += 1
        return []

    def _on_setpoint(self, t: float, msg) -> None:
        if msg.target_system not in (0, self.params.system_id):
            return
        vals = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust)
        if not all(math.isfinite(v) for v in vals) or not proto.is_rates_thrust_setpoint(msg):
            self.counters["rejected"] += 1  # only rates + thrust setpoints are supported
            return
        rates_flu = frames.frd_to_flu(np.array(vals[:3], dtype=float))
        self._setpoint = _Setpoint(rates_flu, min(max(float(msg.thrust), 0.0), 1.0),
                                   int(msg.time_boot_ms), t)
        self._sp_rx_times.append(t)
        self.counters["setpoints"] += 1

    def _ack(self, msg, result: int, reason: str = "") -> list:
        out = [mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())]
        if reason:
            out.append(mavlink.MAVLink_statustext_message(
                mavlink.MAV_SEVERITY_CRITICAL, reason.encode()[:50]))
        return out

    def _on_command(self, t: float, msg) -> list:
        self.counters["commands"] += 1
        required = REQUIRED_PARAMS.get(msg.command, 0)
        used = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)[:required]
        bad = [i + 1 for i, v in enumerate(used) if not math.isfinite(v)]
        if bad:
            return self._ack(msg, mavlink.MAV_RESULT_DENIED, f"Command rejected: param{bad[0]} not finite")
        # MAVLink: an unused parameter may be NaN ("not set"); PX4 reads it as its default, 0
        for i in range(required + 1, 8):
            if not math.isfinite(getattr(msg, f"param{i}")):
                setattr(msg, f"param{i}", 0.0)
        if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._on_arm(t, msg)
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            return self._on_set_mode(t, msg)
        if msg.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._on_message_interval(t, msg)
        return self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)

    def _on_arm(self, t: float, msg) -> list:
        force = proto.is_forced(msg)
        if msg.param1 > 0.5:
            if self.armed:
                return self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            x = self._state
            if x is None:
                return self._ack(msg, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: no state")
            if not force:
                tilt = math.acos(min(1.0, so3.quat_to_rot(so3.quat_normalize(x.quat_wxyz))[2, 2]))
                if tilt > self.params.arm_max_tilt_rad:
                    return self._ack(msg, mavlink.MAV_RESULT_DENIED, "Arming denied: vehicle tilted")
                if not self.landed:
                    return self._ack(msg, mavlink.MAV_RESULT_DENIED, "Arming denied: not landed")
                if self.mode == MODE_OFFBOARD and self.setpoint_rate_hz(t) <= self.params.offboard_min_rate_hz:
                    return self._ack(msg, mavlink.MAV_RESULT_DENIED, "Arming denied: no offboard signal")
            self.armed = True
            self.failsafe = False
            self._takeoff_seen = False
            self._arm_time_s = t
            self._rate_int[:] = 0.0
            self._vel_int[:] = 0.0
            self._capture_hold(x)
            return self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        if not self.armed:
            return self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
        if not self.landed and not force:
            return self._ack(msg, mavlink.MAV_RESULT_DENIED, "Disarming denied: not landed")
        self._disarm()
        return self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)

    def _on_set_mode(self, t: float, msg) -> list:
        mode = proto.requested_mode(msg)
        if mode is None:
            return self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED, "Only custom modes supported")
        if mode not in SUPPORTED_MODES:
            return self._ack(msg, mavlink.MAV_RESULT_DENIED, f"Mode {proto.mode_name(*mode)} unsupported")
        if mode == MODE_OFFBOARD and self.setpoint_rate_hz(t) <= self.params.offboard_min_rate_hz:
            return self._ack(msg, mavlink.MAV_RESULT_DENIED, "Switching to Offboard denied: no signal")
        if mode != self.mode:
            self.failsafe = False
        self._set_mode(mode)
        return self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)

    def _on_message_interval(self, t: float, msg) -> list:
        names = {v: k for k, v in STREAM_IDS.items()}
        name = names.get(int(msg.param1))
        if name is None:
            return self._ack(msg, mavlink.MAV_RESULT_DENIED)
        us = float(msg.param2)
        if us < 0:
            self._interval.pop(name, None)
        elif us == 0:
            if name in self._default_interval:
                self._interval[name] = self._default_interval[name]
            else:
                self._interval.pop(name, None)
        else:
            self._interval[name] = max(us * 1e-6, 1e-3)
        iv = self._interval.get(name)
        # next sample on the interval's grid (multiples of it in sim time): lockstep-friendly
        self._next_due[name] = t if iv is None else math.ceil(t / iv - 1e-9) * iv
        return self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)

    # ----------------------------------------------------------------- MAVLink out
    def due_messages(self, t: float) -> list:
        """Status texts and the telemetry streams due at ``t`` [s], ready to send."""
        out, self._outbox = self._outbox, []
        for name in STREAM_IDS:
            interval = self._interval.get(name)
            if interval is None:
                continue
            if self._next_due[name] > t + 1e-9:
                continue
            nxt = self._next_due[name] + interval
            self._next_due[name] = nxt if nxt > t else t + interval
            m = self._build(name, t)
            if m is not None:
                out.append(m)
        return out

    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        """HEARTBEAT as PX4 sends it (PX4 autopilot, quadrotor, custom mode main/sub)."""
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode == MODE_POSCTL:
            base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = (mavlink.MAV_STATE_CRITICAL if self.failsafe
                  else mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY)
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
            proto.encode_custom_mode(*self.mode), status, 3)

    def _build(self, name: str, t: float):
        if name == "HEARTBEAT":
            return self.heartbeat()
        x = self.telemetry.estimate(t)
        if x is None:
            return None
        ms = int(round(t * 1e3)) & 0xFFFFFFFF
        if name == "EXTENDED_SYS_STATE":
            landed_state = (mavlink.MAV_LANDED_STATE_ON_GROUND if self.landed
                            else mavlink.MAV_LANDED_STATE_LANDING if self.mode == MODE_LAND and self.armed
                            else mavlink.MAV_LANDED_STATE_IN_AIR)
            return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed_state)
        q_ned = frames.quat_enu_flu_to_ned_frd(so3.quat_normalize(x.quat_wxyz))
        w_frd = frames.flu_to_frd(x.omega_body)
        if name == "ATTITUDE_QUATERNION":
            return mavlink.MAVLink_attitude_quaternion_message(ms, *map(float, q_ned), *map(float, w_frd))
        if name == "ATTITUDE":
            roll, pitch, yaw = so3.quat_to_euler_zyx(q_ned)
            return mavlink.MAVLink_attitude_message(ms, roll, pitch, yaw, *map(float, w_frd))
        if name == "LOCAL_POSITION_NED":
            pn, vn = frames.enu_to_ned(x.p_world), frames.enu_to_ned(x.v_world)
            return mavlink.MAVLink_local_position_ned_message(ms, *map(float, pn), *map(float, vn))
        if name == "HIGHRES_IMU":
            a = frames.flu_to_frd(self._specific_force)
            w_true = frames.flu_to_frd(self._state.omega_body)
            return mavlink.MAVLink_highres_imu_message(
                int(round(t * 1e6)), *map(float, a), *map(float, w_true),
                0.0, 0.0, 0.0, 1013.25, 0.0, 0.0, 20.0, 0b111111)
        return None
