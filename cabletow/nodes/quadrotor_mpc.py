"""quadrotor_mpc: problem (10) with the observer's tau-hats, the quadrotor's mission, the exchange.

Inputs (all on the lockstep clock; the observer steps before the MPC in a tick):
  QUADROTOR_STATE (px4_link, 100 Hz) and QUADROTOR_OBSERVER (tau_1^q-hat for (4a), tau_2^q-hat
  for (4b) and the reference's thrust, if ``mpc.use_tau_1`` / ``mpc.use_tau_2``);
  QUADRUPED_TRAJECTORY (quadruped_mpc, ``lag``: its previous 30 ms tick): the predicted CoM
  trajectory for the soft formation (10a) and the separation (10c);
  OBSTACLES (event input) for (10d), minus the quadrotor itself (the quadruped's lidar sees
  it and its map remembers it: obstacles on the quadrotor's own recent path are dropped);
  MISSION_GOAL (event input): phase, p^d, flight height.
Outputs:
  QUADROTOR_COMMAND: a^q [m/s^2], omega^q FLU [rad/s], ``request`` (1 arm + offboard while the
  mission flies, 2 land once it is over, 0 otherwise) and ``source`` (0 solved, 1 previous
  solution shifted, 2 hover command or the ground command).
  QUADROTOR_TRAJECTORY (robot 1): the predicted p^q, v^q over the horizon (for (9c) and the
  quadruped's form-up check; its t0 is where the (delay-compensated) prediction starts).
  FAULT_EVENT on every fallback transition. Every output of a step is stamped with the step's
  time (in lockstep the state's time), so a log replays step for step.

Timing. px4_link steps before the MPC, so the command computed from the state at t reaches the
autopilot at its next tick (t + 10 ms) and acts over [t + 10 ms, t + 20 ms]. With
``delay_compensation_s`` > 0 the MPC solves from the state predicted that far ahead with (2)
(the previous command's thrust, the measured body rate, the held tau-hats), and its reference
starts there.

Mission (:class:`cabletow.quadrotor.mission.MissionStateMachine`, driven by MISSION_GOAL):
  IDLE (on the ground; phase 1 "go" requests arm + offboard) -> TAKEOFF (climb over the take-off
  point to the goal's ``quadrotor_height``) -> FOLLOW: form up and follow the soft formation
  p^q = p - p^d around the quadruped's predicted CoM p(t). Forming up is a ramp: the reference
  starts at the quadrotor's position and slides to the formation point at ``form_up_speed_m_s``
  (re-armed whenever the formation is re-entered, e.g. after a lost trajectory). -> LAND when
  MISSION_GOAL says phase 2, or (``land_when_stopped``) when the quadruped's predicted
  trajectory has stayed slower than ``stop_speed_m_s`` for ``stop_hold_s`` after it moved at
  least ``min_travel_m`` during FOLLOW (the pair stopped at the goal) -> LANDED (request land:
  PX4's AUTO.LAND settles and disarms it). Losing armed/OFFBOARD in the air (PX4 failsafe)
  goes to LANDED at once; the node never re-arms by itself.

Declared safe behaviours (``self.fallback``, several joined by "+"):
  ``shifted_solution`` / ``hover_command``: the solve failed (checked status, finiteness) or
      the state is stale: the previous solution's input at this time, else the hover command;
  ``extrapolate_trajectory``: the quadruped's trajectory is older than ``traj_fresh_s`` (it is
      extrapolated at its final velocity);
  ``hold_formation_point`` (a trajectory was seen, now older than ``traj_max_age_s``) /
  ``no_quadruped_trajectory`` (none ever): hover at the last formation point (or the take-off
      target) while keeping (10c) away from the quadruped's last known position;
  ``no_observer``: no valid estimate: zero disturbance (the nominal model).
"""

from __future__ import annotations

import collections
import time
from dataclasses import replace

import numpy as np

from cabletow import channels, codec
from cabletow.math.so3 import Exp, project_to_so3, quat_to_rot, rot_to_quat
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.nodes.events import FAULT_EVENT, FallbackEvents
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadrotor.mission import MissionParams, MissionStateMachine, Phase, ReferenceMode, build_reference
from cabletow.quadrotor.mpc import QuadrotorMpc, QuadrotorMpcParams
from cabletow.quadrotor.observer import ObserverEstimate
from cabletow.quadrotor.reference import ReferenceParams, formation_reference, hover_reference
from cabletow.runtime.node import Inbox, Input, Node, Outputs, to_utime
from cabletow.types import MissionGoal, Obstacle, PredictedTrajectory, QuadrotorCommand, QuadrotorState

STATE, OBSERVER, QUADRUPED_TRAJECTORY = "QUADROTOR_STATE", "QUADROTOR_OBSERVER", "QUADRUPED_TRAJECTORY"
OBSTACLES, GOAL = "OBSTACLES", "MISSION_GOAL"
COMMAND, TRAJECTORY = "QUADROTOR_COMMAND", "QUADROTOR_TRAJECTORY"
assert all(c in channels.CHANNELS for c in (STATE, OBSERVER, QUADRUPED_TRAJECTORY, OBSTACLES, GOAL, COMMAND,
                                             TRAJECTORY))

SOURCE_SOLVED, SOURCE_SHIFTED, SOURCE_HOVER = 0, 1, 2
REQUEST_NONE, REQUEST_FLY, REQUEST_LAND = 0, 1, 2
PHASES = tuple(Phase)
_E3 = np.array([0.0, 0.0, 1.0])


@parameters
class QuadrotorMpcNodeParams:
    mpc: QuadrotorMpcParams = QuadrotorMpcParams()
    """The MPC (10): horizon, weights, constraints, solver."""
    mission: MissionParams = MissionParams()
    """The mission state machine: take-off, landing, heading."""
    reference: ReferenceParams = ReferenceParams()
    """The desired trajectory x^qd, u^qd by differential flatness."""
    period_s: float = param(0.01, "s", (1e-3, 0.1))
    """Solve period (100 Hz)."""
    state_period_s: float = param(0.01, "s", (1e-3, 0.1))
    """px4_link's and the observer's period (lockstep waits for this tick's state)."""
    state_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older quadrotor state: no solve, fallback command."""
    observer_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older observer estimate: zero disturbance."""
    quadruped_period_s: float = param(0.03, "s", (1e-3, 0.2))
    """The quadruped MPC's period (its trajectory is used lagged by one of its ticks)."""
    traj_fresh_s: float = param(0.1, "s", (0.0, 5.0), tunable=True)
    """A quadruped trajectory whose t0 is older than this is being extrapolated."""
    traj_max_age_s: float = param(0.5, "s", (0.0, 5.0), tunable=True)
    """Older than this: not used; hover at the last formation point, keep the distance."""
    obstacles_max_age_s: float = param(1.0, "s", (0.01, 10.0))
    """Older obstacle list: no obstacles."""
    delay_compensation_s: float = param(0.01, "s", (0.0, 0.1), tunable=True)
    """Solve from the state predicted this far ahead (px4_link's one-tick lag)."""
    form_up_speed_m_s: float = param(0.4, "m/s", (0.05, 2.0), tunable=True)
    """Speed of the form-up ramp onto the formation point."""
    land_when_stopped: bool = param(True, UNITLESS)
    """Land when the quadruped's trajectory shows the pair stopped at the goal."""
    stop_speed_m_s: float = param(0.05, "m/s", (0.0, 1.0))
    """The quadruped counts as stopped below this predicted speed ..."""
    stop_hold_s: float = param(3.0, "s", (0.0, 60.0))
    """... for this long ..."""
    min_travel_m: float = param(1.0, "m", (0.0, 100.0))
    """... after having moved at least this far (x-y) during FOLLOW."""
    self_filter_radius_m: float = param(0.3, "m", (0.0, 2.0))
    """An obstacle whose circle came within this (x-y) of where the quadrotor itself was in the
    last ``self_filter_memory_s`` ..."""
    self_filter_height_m: float = param(0.6, "m", (0.0, 5.0))
    """... at a height within this of the obstacle's mean height, is the quadrotor itself (the
    quadruped's lidar sees it, and its map remembers it for a while): dropped."""
    self_filter_memory_s: float = param(1.5, "s", (0.0, 10.0))
    """How much of its own past path the quadrotor compares obstacles with."""
    min_takeoff_height_m: float = param(0.5, "m", (0.0, 10.0))
    """The take-off target is at least this far above the take-off point."""
    ground_thrust_accel_m_s2: float = param(0.0, "m/s^2", (0.0, 10.0))
    """Thrust acceleration sent on the ground (IDLE, LANDED)."""


class QuadrotorMpcNode(Node):
    name = "quadrotor_mpc"
    outputs = (COMMAND, TRAJECTORY, FAULT_EVENT)

    def __init__(self, params: QuadrotorMpcNodeParams = QuadrotorMpcNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.inputs = (
            Input(STATE, params.state_max_age_s, period_s=params.state_period_s),
            Input(OBSERVER, params.observer_max_age_s, period_s=params.state_period_s),
            Input(QUADRUPED_TRAJECTORY, max(params.traj_max_age_s, 1.0), period_s=params.quadruped_period_s,
                  lag=True),
            # the estimator's map, from before this tick: whether this tick's had arrived
            # when the step ran would differ between two lockstep runs
            Input(OBSTACLES, params.obstacles_max_age_s, lag=True),
            Input(GOAL, 1e9),
        )
        self.mpc = QuadrotorMpc(params.mpc)
        self.mission = MissionStateMachine(params.mission)
        self.events = FallbackEvents(self.name)
        self._ref_params = self._reference_params()
        # kept inputs
        self.goal: MissionGoal | None = None
        self.quadruped_traj: PredictedTrajectory | None = None
        self.obstacles: list[Obstacle] = []
        self.estimate: ObserverEstimate | None = None
        self.last_state: QuadrotorState | None = None
        self._own_path: collections.deque[tuple[float, np.ndarray]] = collections.deque()
        self.self_filtered = 0
        self.last_command: QuadrotorCommand | None = None
        # mission internals
        self.phase = Phase.IDLE
        self._formation_active = False
        self._form_up_t0 = 0.0
        self._form_up_offset = np.zeros(3)
        self._hold_point: np.ndarray | None = None
        self._follow_origin: np.ndarray | None = None
        self._stopped_since: float | None = None
        self.arrived = False
        # status
        self.solve_ms = 0.0
        self.iterations = 0
        self.solve_failures = 0
        self.source = SOURCE_HOVER
        self.formation_error_m = float("nan")
        self.traj_age_s = float("inf")
        self.last_status = ""

    def _reference_params(self) -> ReferenceParams:
        return replace(self.params.reference,
                       max_traj_age_s=self.params.traj_max_age_s + self.params.delay_compensation_s + 1e-6)

    def on_params_changed(self) -> None:
        self._ref_params = self._reference_params()

    # ------------------------------------------------------------------ inputs
    def _take_inputs(self, t: float, inbox: Inbox) -> None:
        goal = inbox.get(GOAL)
        if goal is not None:
            self.goal = codec.mission_goal_from_msg(goal)
        traj = inbox.get(QUADRUPED_TRAJECTORY)
        if traj is not None and traj.n > 0:
            tr = codec.trajectory_from_msg(traj)
            if np.all(np.isfinite(tr.p_world)) and np.all(np.isfinite(tr.v_world)) and tr.dt > 0:
                if self.quadruped_traj is None or tr.t0 >= self.quadruped_traj.t0:
                    self.quadruped_traj = tr
        obs = inbox.get(OBSTACLES)
        self.obstacles = self._not_self(codec.obstacles_from_msg(obs)) if obs is not None else []
        est = inbox.get(OBSERVER)
        self.estimate = codec.quadrotor_observer_from_msg(est) if est is not None else None
        self.traj_age_s = t - self.quadruped_traj.t0 if self.quadruped_traj is not None else float("inf")

    def _remember_path(self, state: QuadrotorState) -> None:
        path = self._own_path
        p = np.asarray(state.p_world, float)
        if not path or state.t > path[-1][0]:
            path.append((state.t, p.copy()))
        while path and path[0][0] < state.t - self.params.self_filter_memory_s:
            path.popleft()

    def _not_self(self, obstacles: list[Obstacle]) -> list[Obstacle]:
        """The obstacles minus those that are the quadrotor itself (see ``self_filter_*``)."""
        if not obstacles or not self._own_path:
            return obstacles
        prm = self.params
        P = np.array([p for _, p in self._own_path])
        keep = []
        for o in obstacles:
            c = np.asarray(o.center_world, float)
            d_xy = np.linalg.norm(P[:, :2] - c[:2], axis=1) - float(o.radius_m)
            near = (d_xy < prm.self_filter_radius_m) & (np.abs(P[:, 2] - c[2]) < prm.self_filter_height_m)
            if not np.any(near):
                keep.append(o)
        self.self_filtered = len(obstacles) - len(keep)
        return keep

    def _usable_estimate(self) -> ObserverEstimate | None:
        e = self.estimate
        if e is None or not e.valid or not (np.all(np.isfinite(e.tau_1)) and np.all(np.isfinite(e.tau_2))):
            return None
        return e

    # ------------------------------------------------------------------ prediction
    def predict(self, state: QuadrotorState, horizon_s: float, estimate: ObserverEstimate | None) -> QuadrotorState:
        """The state ``horizon_s`` [s] ahead by (2) under the last command's thrust, the measured
        body rate and the held tau-hats (the delay compensation)."""
        cmd = self.last_command
        if horizon_s <= 0.0 or cmd is None:
            return state
        prm = self.params.mpc
        a = float(np.clip(cmd.thrust_accel, prm.model.min_thrust_accel_m_s2, prm.model.max_thrust_accel_m_s2))
        tau_1 = np.zeros(3)
        tau_2 = np.zeros(3)
        if estimate is not None:
            tau_1 = np.asarray(estimate.tau_1, float) if prm.use_tau_1 else tau_1
            tau_2 = np.asarray(estimate.tau_2, float) if prm.use_tau_2 else tau_2
        p = np.asarray(state.p_world, float).copy()
        v = np.asarray(state.v_world, float).copy()
        R = quat_to_rot(state.quat_wxyz)
        w = np.asarray(state.omega_body, float)
        n = 2
        h = horizon_s / n
        for _ in range(n):
            R_mid = R @ Exp(w * h / 2)
            acc = -GRAVITY_M_S2 * _E3 + a * (R_mid @ _E3) + tau_2
            p = p + (v + tau_1 + 0.5 * acc * h) * h
            v = v + acc * h
            R = project_to_so3(R @ Exp(w * h))
        return QuadrotorState(state.t + horizon_s, p, v, rot_to_quat(R), np.asarray(state.omega_body, float).copy(),
                              state.armed, state.offboard, state.landed)

    # ------------------------------------------------------------------ mission helpers
    def _p_d(self) -> np.ndarray:
        return np.asarray(self.goal.formation_offset_world, float) if self.goal is not None else np.zeros(3)

    def _traj_usable(self) -> bool:
        return self.quadruped_traj is not None and self.traj_age_s <= self.params.traj_max_age_s

    def _check_arrived(self, t: float) -> bool:
        """The quadruped's trajectory shows the pair stopped after moving (see module doc)."""
        prm = self.params
        if not (prm.land_when_stopped and self.phase == Phase.FOLLOW and self._traj_usable()):
            self._stopped_since = None
            return self.arrived
        tr = self.quadruped_traj
        pos = tr.at(t)[0]
        if self._follow_origin is None:
            self._follow_origin = pos.copy()
        moved = float(np.linalg.norm((pos - self._follow_origin)[:2]))
        speed = float(np.max(np.linalg.norm(tr.v_world, axis=1)))
        if speed < prm.stop_speed_m_s and moved >= prm.min_travel_m:
            if self._stopped_since is None:
                self._stopped_since = t
            if t - self._stopped_since >= prm.stop_hold_s:
                self.arrived = True
        else:
            self._stopped_since = None
        return self.arrived

    def _set_takeoff_height(self, state: QuadrotorState) -> None:
        """Before take-off: climb to the goal's flight height (absolute z) over the take-off point."""
        if self.goal is None or not np.isfinite(self.goal.quadrotor_height_m):
            return
        rise = max(self.goal.quadrotor_height_m - float(state.p_world[2]), self.params.min_takeoff_height_m)
        self.mission.params = replace(self.mission.params, takeoff_height_m=float(rise))

    # ------------------------------------------------------------------ step
    def step(self, t: float, inbox: Inbox) -> Outputs:
        state_msg = inbox.get(STATE)
        state = codec.quadrotor_state_from_msg(state_msg) if state_msg is not None else None
        if state is not None and np.all(np.isfinite(state.p_world)) and np.all(np.isfinite(state.v_world)):
            self._remember_path(state)
        self._take_inputs(t, inbox)
        if state is None:
            return self._without_state(t, "no fresh quadrotor state")
        if not (np.all(np.isfinite(state.p_world)) and np.all(np.isfinite(state.v_world))):
            return self._without_state(t, "non-finite quadrotor state")
        self.last_state = state
        goal = self.goal
        if goal is None and self.mission.phase == Phase.IDLE and self._airborne(state):
            return self._hover_until_goal(t, state)
        start = goal is not None and goal.phase == 1
        done = (goal is not None and goal.phase == 2) or self._check_arrived(t)
        if self.mission.phase == Phase.IDLE and start:
            self._set_takeoff_height(state)
        out = self.mission.step(t, state, start, done)
        if out.phase != self.phase:
            self._on_phase_change(self.phase, out.phase)
        self.phase = out.phase
        request = REQUEST_FLY if (out.request_arm or out.request_offboard) else (
            REQUEST_LAND if out.request_land else REQUEST_NONE)
        if out.reference == ReferenceMode.NONE:
            return self._ground(t, state, request)
        return self._fly(t, state, out, request)

    def _airborne(self, state: QuadrotorState) -> bool:
        return bool(state.armed and state.offboard and not state.landed
                    and state.p_world[2] - self.mission.params.ground_z_m > self.mission.params.resume_min_height_m)

    def _hover_until_goal(self, t: float, state: QuadrotorState) -> Outputs:
        """A (re)started MPC in the air before the first mission goal (sent at 1 Hz): hold
        altitude, carrying the observed pull, until the mission says what to do."""
        cmd = self.mpc.hover_command(t, state)
        est = self._usable_estimate()
        if est is not None:
            cmd = QuadrotorCommand(t, float(np.clip(cmd.thrust_accel - est.tau_2[2], self.mpc.u_min[0], self.mpc.u_max[0])),
                                   cmd.body_rates)
        self.source = SOURCE_HOVER
        self.fallback = "hover_until_goal"
        pred = _constant_velocity(t, self.params.mpc.dt_s, self.params.mpc.horizon_n, state.p_world, np.zeros(3))
        return self._outputs(t, cmd, REQUEST_FLY, pred, "in flight without a mission goal yet")

    def _on_phase_change(self, old: Phase, new: Phase) -> None:
        if new == Phase.FOLLOW:
            self._formation_active = False
            self._follow_origin = None
            self._stopped_since = None
        if new in (Phase.LANDED, Phase.IDLE):
            self.mpc.reset()

    def _ground(self, t: float, state: QuadrotorState, request: int) -> Outputs:
        cmd = QuadrotorCommand(t, self.params.ground_thrust_accel_m_s2, np.zeros(3))
        self.source = SOURCE_HOVER
        self.formation_error_m = float("nan")
        self.fallback = ""
        pred = _constant_velocity(state.t, self.params.mpc.dt_s, self.params.mpc.horizon_n,
                                  state.p_world, np.zeros(3))
        return self._outputs(t, cmd, request, pred, "")

    def _fly(self, t: float, state: QuadrotorState, out, request: int) -> Outputs:
        prm = self.params
        dt, N = prm.mpc.dt_s, prm.mpc.horizon_n
        fallbacks: list[str] = []
        estimate = self._usable_estimate()
        if estimate is None and (prm.mpc.use_tau_1 or prm.mpc.use_tau_2):
            fallbacks.append("no_observer")
        lead = max(0.0, t - state.t) + prm.delay_compensation_s
        x0 = self.predict(state, lead, estimate)
        t0 = x0.t
        tau_ref = np.asarray(estimate.tau_2, float) if (estimate is not None and prm.mpc.use_tau_2) else None
        p_d = self._p_d()
        quad_traj: PredictedTrajectory | None = None
        formation = False
        p_d_solve = p_d
        if out.reference == ReferenceMode.GOTO:
            ref, _ = build_reference(out, t0, x0, dt, N, None, p_d, tau_ref, yaw_rad=prm.mission.yaw_rad,
                                     params=self._ref_params)
            quad_traj = self._keep_distance_traj()
            self._hold_point = np.asarray(out.target_position, float).copy()
        elif self._traj_usable():
            if self.traj_age_s > prm.traj_fresh_s:
                fallbacks.append("extrapolate_trajectory")
            tr = self.quadruped_traj
            spot_now = tr.at(t0)[0] - p_d
            if not self._formation_active:
                self._formation_active = True
                self._form_up_t0 = t0
                self._form_up_offset = np.asarray(x0.p_world, float) - spot_now
            off = self._form_up_offset_at(t0)
            p_d_solve = p_d - off
            ref, used = formation_reference(tr, p_d_solve, t0, dt, N, x0, prm.mission.yaw_rad, tau_ref,
                                            fallback_position=self._hold_point, params=self._ref_params)
            quad_traj, formation = tr, used
            self._hold_point = spot_now
            self.formation_error_m = float(np.linalg.norm(tr.at(t)[0] - np.asarray(state.p_world, float) - p_d))
        else:
            fallbacks.append("hold_formation_point" if self.quadruped_traj is not None else "no_quadruped_trajectory")
            self._formation_active = False
            hold = self._hold_point if self._hold_point is not None else np.asarray(out.target_position, float)
            self._hold_point = hold
            ref = hover_reference(t0, dt, N, hold, prm.mission.yaw_rad, tau_ref, self._ref_params)
            quad_traj = self._keep_distance_traj()
            self.formation_error_m = float("nan")
        started = time.perf_counter()
        res = self.mpc.solve(t0, x0, ref, estimate, quad_traj, p_d_solve, self.obstacles, formation=formation)
        self.solve_ms = (time.perf_counter() - started) * 1e3
        self.iterations, self.last_status = res.iterations, res.status
        detail = ""
        if res.ok:
            u, source, pred = res.u0, SOURCE_SOLVED, res.predicted
        else:
            self.solve_failures += 1
            u, kind = self.mpc.fallback(t0, x0)
            source = SOURCE_SHIFTED if kind == "shifted" else SOURCE_HOVER
            fallbacks.insert(0, "shifted_solution" if kind == "shifted" else "hover_command")
            detail = f"solve failed: {res.status}"
            pred = _constant_velocity(t0, dt, N, x0.p_world, x0.v_world)
        cmd = QuadrotorCommand(t, float(u.thrust_accel), np.asarray(u.body_rates, float).copy())
        self.source = source
        self.fallback = "+".join(fallbacks)
        return self._outputs(t, cmd, request, pred, detail)

    def _form_up_offset_at(self, t: float) -> np.ndarray:
        off0 = self._form_up_offset
        dist = float(np.linalg.norm(off0))
        if dist < 1e-6:
            return np.zeros(3)
        scale = max(0.0, 1.0 - (t - self._form_up_t0) * self.params.form_up_speed_m_s / dist)
        return off0 * scale

    def _keep_distance_traj(self) -> PredictedTrajectory | None:
        """The quadruped for (10c) outside the formation: the usable trajectory, else its last
        known planned position, held still (None if it was never seen)."""
        tr = self.quadruped_traj
        if tr is None:
            return None
        if self._traj_usable():
            return tr
        return PredictedTrajectory(tr.t0, tr.dt, tr.p_world[-1:].copy(), np.zeros((1, 3)))

    def _without_state(self, t: float, reason: str) -> Outputs:
        """No usable state: in the air the previous solution shifted, else the hover command
        (levelled with the last attitude); on the ground nothing but the held request."""
        state = self.last_state
        if self.phase in (Phase.TAKEOFF, Phase.FOLLOW, Phase.LAND):
            u, kind = self.mpc.fallback(t + self.params.delay_compensation_s, state)
            self.source = SOURCE_SHIFTED if kind == "shifted" else SOURCE_HOVER
            self.fallback = "shifted_solution" if kind == "shifted" else "hover_command"
            cmd = QuadrotorCommand(t, float(u.thrust_accel), np.asarray(u.body_rates, float).copy())
            if state is not None:
                pred = _constant_velocity(t, self.params.mpc.dt_s, self.params.mpc.horizon_n, state.p_world,
                                          state.v_world)
            else:
                pred = None
            return self._outputs(t, cmd, REQUEST_FLY, pred, reason)
        self.fallback = "hover_command" if state is None else ""
        events = self.events.update(t, self.fallback, reason)
        return {FAULT_EVENT: events} if events else {}

    def _outputs(self, t: float, cmd: QuadrotorCommand, request: int, pred: PredictedTrajectory | None,
                 detail: str) -> Outputs:
        self.last_command = cmd
        out: Outputs = {COMMAND: codec.quadrotor_command_to_msg(cmd, request, self.source)}
        if pred is not None:
            traj = codec.trajectory_to_msg(pred, robot=1)
            traj.utime = to_utime(t)  # every output of a step carries the step's time (replay)
            out[TRAJECTORY] = traj
        events = self.events.update(t, self.fallback, detail)
        if events:
            out[FAULT_EVENT] = events
        return out

    def safe_output(self, t: float, reason: str) -> Outputs:
        self.fallback = ""
        return self._without_state(t, f"step failed: {reason}") if self.phase in (
            Phase.TAKEOFF, Phase.FOLLOW, Phase.LAND) else self._safe_ground(t, reason)

    def _safe_ground(self, t: float, reason: str) -> Outputs:
        self.fallback = "ground_command"
        state = self.last_state
        if state is None:
            events = self.events.update(t, self.fallback, reason)
            return {FAULT_EVENT: events} if events else {}
        cmd = QuadrotorCommand(t, self.params.ground_thrust_accel_m_s2, np.zeros(3))
        self.source = SOURCE_HOVER
        return self._outputs(t, cmd, REQUEST_NONE, None, reason)

    def status_values(self) -> dict[str, float]:
        """Solve time and iterations, mission phase (index in Phase: idle, takeoff, follow, land,
        landed), formation error |p - p^q - p^d| (only while in formation), trajectory age."""
        values = {
            "solve_ms": self.solve_ms, "iterations": float(self.iterations),
            "solve_failures": float(self.solve_failures), "source": float(self.source),
            "mission_phase": float(PHASES.index(self.phase)),
            "formation_error_m": self.formation_error_m,
            "quadruped_traj_age_s": self.traj_age_s,
            "arrived": float(self.arrived), "obstacles": float(len(self.obstacles)),
            "obstacles_self_filtered": float(self.self_filtered),
        }
        return {k: v for k, v in values.items() if np.isfinite(v)}


def _constant_velocity(t0: float, dt: float, N: int, p: np.ndarray, v: np.ndarray) -> PredictedTrajectory:
    ks = dt * np.arange(N + 1)
    p = np.asarray(p, float)
    v = np.asarray(v, float)
    return PredictedTrajectory(t0, dt, p + np.outer(ks, v), np.tile(v, (N + 1, 1)))
