"""quadruped_mpc: problem (9) by real-time-iteration SQP, the mission reference, the exchange.

Every ``mpc.dt_s`` (one MPC knot) it reads the base estimate, the observer's tau_1-hat,
tau_2-hat (held over the horizon), the local obstacles (9d), the quadrotor's latest predicted
trajectory (9c) and the mission goal; advances the tow mission (:mod:`cabletow.quadruped.mission`)
to get the reference CoM position and velocity; solves one SQP iteration; publishes the plan
(for the WBC, with the mission's reference point ``p_ref``) and the predicted CoM trajectory
(QUADRUPED_TRAJECTORY, for the quadrotor's (10a), (10c)).

The quadrotor's trajectory arrives lagged by one of its ticks; older than
``traj_max_age_s`` it is ignored (the separation term (9c) then uses nothing: the quadrotor
keeps the distance from its side). Declared safe behaviours: a failed solve -> the previous
plan shifted to now (``source`` 1), and after ``max_shift_failures`` consecutive failures (or
once the last plan no longer covers now) a stand plan (``source`` 2). A step without a base
state counts as a failure: shifted plan first, then stand.
"""

from __future__ import annotations

import time

import numpy as np

from cabletow import codec
from cabletow.models import a1
from cabletow.nodes.events import FAULT_EVENT, FallbackEvents
from cabletow.params import UNITLESS, param, parameters
from cabletow.quadruped.mission import TowMission, TowMissionParams
from cabletow.quadruped.mpc import MpcCommand, QuadrupedMpc, QuadrupedMpcParams, predicted_com, stand_plan
from cabletow.quadruped.centroidal import base_from_state
from cabletow.runtime.node import Inbox, Input, Node, Outputs

BASE_STATE, OBSERVER, OBSTACLES, GOAL = "BASE_STATE", "QUADRUPED_OBSERVER", "OBSTACLES", "MISSION_GOAL"
QUADROTOR_TRAJECTORY, PLAN, TRAJECTORY = "QUADROTOR_TRAJECTORY", "QUADRUPED_PLAN", "QUADRUPED_TRAJECTORY"
SOURCE_SOLVED, SOURCE_SHIFTED, SOURCE_STAND = 0, 1, 2


@parameters
class QuadrupedMpcNodeParams:
    mpc: QuadrupedMpcParams = QuadrupedMpcParams()
    """The MPC (9); its knot spacing ``mpc.dt_s`` is the solve period."""
    mission: TowMissionParams = TowMissionParams()
    """The tow mission: formation wait, the tether and the reference CoM path."""
    state_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older base state: shifted plan, then stand. A younger one that is late is carried
    forward to the solve time at its velocities (latency compensation)."""
    state_period_s: float = param(0.002, "s", (1e-4, 0.1))
    """The estimator's period (lockstep waits for this tick's estimate)."""
    observer_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older observer estimate: tau-hat taken as zero."""
    traj_max_age_s: float = param(0.3, "s", (0.0, 10.0))
    """Older quadrotor trajectory: not used for (9c)."""
    quadrotor_period_s: float = param(0.01, "s", (1e-4, 1.0))
    """The quadrotor MPC's period (its trajectory is used lagged by one of its ticks)."""
    obstacles_max_age_s: float = param(1.0, "s", (1e-3, 60.0))
    """Older obstacle list: no obstacles."""
    position_gain_1_s: float = param(0.8, "1/s", (0.0, 5.0), tunable=True)
    """Velocity command = v_ref + this x (p_ref - p) (keeps the CoM on the path)."""
    stand_deadband_m: float = param(0.04, "m", (0.0, 1.0))
    """With the reference at rest, position errors below this do not start the trot."""
    tau_1_rate_limit_rad_s3: float = param(100.0, "rad/s^3", (0.0, 1e4))
    """Largest change of the tau_1-hat the MPC uses, per second: a restarted observer (or a
    noise burst) must not jump the plan."""
    tau_2_rate_limit_m_s3: float = param(20.0, "m/s^3", (0.0, 1e4))
    """Largest change of the tau_2-hat the MPC uses, per second."""
    gait: str = param("auto", UNITLESS, choices=("auto", "trot"))
    """"auto": trot while the CoM must move, stand otherwise; "trot": trot also at rest."""


class QuadrupedMpcNode(Node):
    name = "quadruped_mpc"
    outputs = (PLAN, TRAJECTORY, FAULT_EVENT)

    def __init__(self, params: QuadrupedMpcNodeParams = QuadrupedMpcNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.mpc.dt_s
        self.inputs = (
            Input(BASE_STATE, params.state_max_age_s, period_s=params.state_period_s),
            Input(OBSERVER, params.observer_max_age_s, period_s=params.state_period_s),
            Input(QUADROTOR_TRAJECTORY, params.traj_max_age_s, period_s=params.quadrotor_period_s, lag=True),
            # the estimator's map, from before this tick: whether this tick's had arrived
            # when the step ran would differ between two lockstep runs
            Input(OBSTACLES, params.obstacles_max_age_s, lag=True),
            Input(GOAL, 1e9),
        )
        self.mpc = QuadrupedMpc(params.mpc)
        # the standoff's geometry: the tow site seen from the CoM of the stand posture, which the
        # MPC holds at com_height_m above the ground
        stand_com_b = self.mpc.model.kinematics(a1.STAND_JOINT_POSITIONS_RAD).com_b
        self.mission = TowMission(params.mission, np.asarray(a1.TOW_SITE_TRUNK_M) - stand_com_b,
                                  params.mpc.com_height_m)
        self.events = FallbackEvents(self.name)
        self.last_status = ""
        self.solve_ms = 0.0
        self.iterations = 0
        self.n_failures = 0
        self.mission_state = "wait"
        self.p_ref = np.zeros(3)
        self.tau_used = (np.zeros(3), np.zeros(3))
        """tau_1-hat, tau_2-hat of the last solve (rate-limited) [rad/s^2, m/s^2]."""
        self._tau_t: float | None = None

    def on_params_changed(self) -> None:
        self.mission.params = self.params.mission
        self.mpc.retune(self.params.mpc)

    def _observed_tau(self, t: float, obs) -> tuple[np.ndarray, np.ndarray]:
        """tau_1-hat, tau_2-hat for this solve: the observer's valid estimate (the last valid
        one while it flags its samples), approached at a bounded rate."""
        if obs is not None and obs.valid:
            target_1, target_2 = np.asarray(obs.tau_1, float), np.asarray(obs.tau_2, float)
        elif obs is None:
            target_1, target_2 = np.zeros(3), np.zeros(3)  # no observer: the nominal model
        else:
            target_1, target_2 = self.tau_used  # flagged: hold
        dt = self.period_s if self._tau_t is None else max(0.0, t - self._tau_t)
        self._tau_t = t
        lim_1, lim_2 = self.params.tau_1_rate_limit_rad_s3 * dt, self.params.tau_2_rate_limit_m_s3 * dt
        tau_1 = self.tau_used[0] + np.clip(target_1 - self.tau_used[0], -lim_1, lim_1)
        tau_2 = self.tau_used[1] + np.clip(target_2 - self.tau_used[1], -lim_2, lim_2)
        self.tau_used = (tau_1, tau_2)
        return tau_1, tau_2

    def step(self, t: float, inbox: Inbox) -> Outputs:
        base_msg = inbox.get(BASE_STATE)
        if base_msg is None:
            return self.safe_output(t, "no base state")
        base = codec.base_state_from_msg(base_msg)
        if t - base.t > 0.5 * self.params.state_period_s:
            base = base.extrapolated(t)  # late state: predict it to the solve time
        obs = inbox.get(OBSERVER)
        tau_1, tau_2 = self._observed_tau(t, obs)
        traj_msg = inbox.get(QUADROTOR_TRAJECTORY)
        traj = codec.trajectory_from_msg(traj_msg) if traj_msg is not None and traj_msg.n > 0 else None
        obs_msg = inbox.get(OBSTACLES)
        obstacles = codec.obstacles_from_msg(obs_msg) if obs_msg is not None else []
        goal = inbox.get(GOAL)

        x0 = self.mpc.model.state_from_base(base)
        com = x0[3:6]
        if self.mpc.last_plan is None:
            # First plan of this process: if it was restarted mid-trot, join the gait in progress
            # (from the estimated contacts) rather than planning all feet down mid-swing.
            self.mpc.gait.resume(t, base.contact)
        p_d = np.asarray(goal.formation_offset, float) if goal is not None else None
        ref = self.mission.update(t, com[:2], goal, traj, p_d, float(com[2]), obstacles,
                                  v_com_xy=np.asarray(base.v_world[:2], float))
        self.mission_state = ref.state
        self.p_ref = np.array([ref.p_xy[0], ref.p_xy[1], self.params.mpc.com_height_m])  # z: above flat ground
        err = ref.p_xy - com[:2]
        v_cmd = ref.v_xy + self.params.position_gain_1_s * err
        resting = float(np.linalg.norm(ref.v_xy)) < 1e-6
        if resting and float(np.linalg.norm(err)) < self.params.stand_deadband_m:
            command = MpcCommand((0.0, 0.0), 0.0, None, "trot" if self.params.gait == "trot" else "stand",
                                 p_ref_xy=tuple(ref.p_xy))
        else:
            command = MpcCommand((float(v_cmd[0]), float(v_cmd[1])), 0.0, None, self.params.gait,
                                 p_ref_xy=tuple(ref.p_xy))

        start = time.perf_counter()
        res = self.mpc.solve(t, base, tau_1, tau_2, command, traj, obstacles)
        self.solve_ms = (time.perf_counter() - start) * 1e3
        self.iterations, self.last_status = res.iterations, res.status
        if res.ok:
            plan, source, pred = res.plan, SOURCE_SOLVED, res.predicted_com
            self.fallback = ""
        else:
            self.n_failures += 1
            shifted = self.mpc.can_shift(t)
            plan = self.mpc.fallback_plan(t, base)
            source = SOURCE_SHIFTED if shifted else SOURCE_STAND
            self.fallback = "shifted_plan" if shifted else "stand_plan"
            pred = predicted_com(plan)
        return self._outputs(t, plan, source, pred, res.status if not res.ok else "")

    def _outputs(self, t: float, plan, source: int, pred, detail: str) -> Outputs:
        msg = codec.plan_to_msg(plan, source)
        msg.p_ref = [float(x) for x in self.p_ref]
        out: Outputs = {PLAN: msg, TRAJECTORY: codec.trajectory_to_msg(pred, robot=0)}
        events = self.events.update(t, self.fallback, detail)
        if events:
            out[FAULT_EVENT] = events
        return out

    def safe_output(self, t: float, reason: str) -> Outputs:
        """No state (or a step that raised): like a failed solve, the last plan shifted to now
        while it covers t and failures are few (a stand plan mid-trot would put the swing feet
        down in the air), then a stand plan on the last planned pose."""
        last = self.mpc.last_plan
        if last is None:
            self.fallback = "stand_plan"
            return {}  # never had a state: nothing sensible to stand on
        self.mpc.consecutive_failures += 1
        self.n_failures += 1
        base = base_from_state(self.mpc.model, last.x[0], np.zeros(12), t)
        shifted = self.mpc.can_shift(t)
        plan = self.mpc.fallback_plan(t, base)
        self.fallback = "shifted_plan" if shifted else "stand_plan"
        return self._outputs(t, plan, SOURCE_SHIFTED if shifted else SOURCE_STAND, predicted_com(plan), reason)

    def status_values(self) -> dict[str, float]:
        return {"solve_ms": self.solve_ms, "iterations": float(self.iterations),
                "failures": float(self.n_failures),
                "mission_state": float(("wait", "form_up", "tow", "arrived").index(self.mission_state)),
                "p_ref_x_m": float(self.p_ref[0]), "p_ref_y_m": float(self.p_ref[1])}
