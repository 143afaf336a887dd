"""quadruped_estimator: base state (IMU + leg kinematics + lidar odometry) and the obstacle map.

Steps with every LOW_STATE (500 Hz). The estimate it publishes carries the feet's ground
reaction forces from the joint torques (:mod:`cabletow.quadruped.contact_forces`, at the fused
state), which the payload observer uses. Each lidar-odometry pose is fused once, on arrival, moved
forward by the estimated velocity over its latency (the pose is stamped with the time it is
valid for). Each point cloud updates the local obstacle map, published on OBSTACLES as the
MPCs' p_o of (9d), (10d). The quadrotor is a cooperating robot, not an obstacle: cloud points
within ``other_robot_radius_m`` of its position (from its predicted trajectory) are removed
before mapping, or each robot's MPC would flee the other's own body.

A tick whose LOW_STATE was lost (or rejected) still gets a BASE_STATE: the last estimate carried
forward at its velocities, for up to ``low_state_max_age_s``; consumers then never see a hole
or a repeated stamp in a 500 Hz stream for one lost packet. Safe behaviour: with LOW_STATE
stale beyond that, nothing is published (downstream nodes see BASE_STATE go stale and take
their own fallbacks).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cabletow import codec, msgs
from cabletow.math import so3
from cabletow.params import param, parameters
from cabletow.quadruped.contact_forces import MomentumContactObserver, MomentumObserverParams
from cabletow.quadruped.estimator import EstimatorParams, QuadrupedEstimator
from cabletow.quadruped.kinematics import configuration
from cabletow.quadruped.obstacle_map import ObstacleMap, ObstacleMapParams
from cabletow.runtime.node import Inbox, Input, Node, Outputs, from_utime
from cabletow.types import BaseState

LOW_STATE, ODOM, CLOUD = "LOW_STATE", "QUADRUPED_ODOM", "QUADRUPED_CLOUD"
BASE_STATE, OBSTACLES = "BASE_STATE", "OBSTACLES"
QUADROTOR_TRAJECTORY, OWN_TRAJECTORY = "QUADROTOR_TRAJECTORY", "QUADRUPED_TRAJECTORY"


def _state_msg(base: BaseState) -> msgs.base_state_t:
    """BASE_STATE of an estimate (with its Z-Y-X Euler angles for lcm-spy)."""
    return codec.base_state_to_msg(base, np.array(so3.quat_to_euler_zyx(base.quat_wxyz)))


@parameters
class QuadrupedEstimatorNodeParams:
    period_s: float = param(0.002, "s", (1e-4, 0.1))
    """Step period = LOW_STATE period."""
    low_state_max_age_s: float = param(0.05, "s", (1e-3, 1.0))
    """Older LOW_STATE is stale: publish nothing; until then lost samples are bridged by
    extrapolating the last estimate, and late ones (a delayed link) are still fused."""
    odom_max_age_s: float = param(0.5, "s", (1e-3, 10.0))
    """Odometry older than this is not fused."""
    cloud_max_age_s: float = param(0.5, "s", (1e-3, 10.0))
    """Point clouds older than this are not mapped."""
    other_robot_radius_m: float = param(0.6, "m", (0.0, 5.0))
    """Cloud points this close to the quadrotor are the quadrotor, not an obstacle."""
    other_robot_max_age_s: float = param(0.5, "s", (1e-3, 10.0))
    """An older quadrotor trajectory is not used to mask the cloud."""
    other_robot_period_s: float = param(0.01, "s", (1e-4, 1.0))
    """The quadrotor MPC's period. Its trajectory is used one period late: in lockstep the
    quadrotor's tick at this very step may still be solving, and a mask that depends on whether
    it finished in time would make two runs differ."""
    prior_max_age_s: float = param(0.2, "s", (1e-3, 10.0))
    """A restarted estimator starts from the quadruped's own predicted CoM trajectory if it is
    at most this old (else from ``estimator.initial_xy_m`` at rest)."""
    own_trajectory_period_s: float = param(0.03, "s", (1e-4, 1.0))
    """The quadruped MPC's period: in lockstep a restarted estimator waits for the MPC's last
    trajectory (which the MPC repeats with the tick) before its first step, instead of starting
    from rest wherever the restart's timing leaves it (free for the running stack: the WBC
    already waits for that MPC step before the plant moves on)."""
    prior_xy_std_m: float = param(0.05, "m", (1e-6, 10.0))
    """Std of that start position: the CoM is a few cm from the trunk origin, and the
    prediction is not the state."""
    estimator: EstimatorParams = EstimatorParams()
    """The base state estimator (IMU + leg kinematics + lidar odometry)."""
    contact_forces: MomentumObserverParams = MomentumObserverParams()
    """The feet's ground reaction forces from the joint torques (generalized-momentum observer)."""
    obstacle_map: ObstacleMapParams = ObstacleMapParams()
    """The obstacle map p_o of (9d), (10d) from the point cloud."""


class QuadrupedEstimatorNode(Node):
    name = "quadruped_estimator"
    outputs = (BASE_STATE, OBSTACLES)

    def __init__(self, params: QuadrupedEstimatorNodeParams = QuadrupedEstimatorNodeParams()):
        super().__init__()
        self.params = params
        self.period_s = params.period_s
        self.inputs = (
            Input(LOW_STATE, params.low_state_max_age_s, period_s=params.period_s),
            Input(ODOM, params.odom_max_age_s, history=True),
            Input(CLOUD, params.cloud_max_age_s, history=True),
            Input(QUADROTOR_TRAJECTORY, params.other_robot_max_age_s, period_s=params.other_robot_period_s,
                  delay_s=params.other_robot_period_s),
            Input(OWN_TRAJECTORY, params.prior_max_age_s, period_s=params.own_trajectory_period_s, lag=True),
        )
        self.estimator = QuadrupedEstimator(params.estimator)
        self.contact_forces = MomentumContactObserver(params.contact_forces, self.estimator.kin)
        self._published: BaseState | None = None
        """The last fused estimate published (with its feet's forces)."""
        self.map = ObstacleMap(params.obstacle_map)
        self.n_odom_fused = 0
        self.n_clouds = 0
        self.n_extrapolated = 0
        self.n_priors = 0
        self._low_state_utime: int | None = None

    def step(self, t: float, inbox: Inbox) -> Outputs:
        ls_msg = inbox.get(LOW_STATE)
        if ls_msg is None:
            self.fallback = "no_low_state"
            return {}
        if ls_msg.utime == self._low_state_utime:  # this tick's sample was lost: bridge it
            return self._extrapolated(t)
        self._low_state_utime = ls_msg.utime
        ls = codec.low_state_from_msg(ls_msg)
        own = inbox.get(OWN_TRAJECTORY)
        if self.estimator.t_prev is None and own is not None and own.n > 0:
            # a restart mid-run: start where the robot's own MPC predicted it to be
            p, v = codec.trajectory_from_msg(own).at(ls.t)
            if self.estimator.set_prior(p[:2], v, self.params.prior_xy_std_m):
                self.n_priors += 1
        base = self.estimator.update_low_state(ls)
        if not self.estimator.last_ok:
            self.fallback = "rejected_low_state"
            return self._extrapolated(t)
        self.fallback = ""
        for odom in inbox.all(ODOM):
            stamp = from_utime(odom.utime)
            p = np.asarray(odom.p, float) + base.v_world * max(0.0, base.t - stamp)
            if self.estimator.update_odometry(base.t, p):
                self.n_odom_fused += 1
        base = self.estimator.estimate
        # the feet's ground reaction forces from the joint torques, at the fused state
        forces = self.contact_forces.update(base.t, *configuration(base), ls.tau_est)
        base = self._published = dataclasses.replace(base, foot_force_world=forces)
        # OBSTACLES goes out before BASE_STATE: a node that waits for this tick's BASE_STATE
        # (and every one downstream of it) then has the map of this tick too
        out: Outputs = {}
        clouds = inbox.all(CLOUD)
        if clouds:
            cloud = clouds[-1]
            pts = np.asarray(cloud.points, float).reshape(-1, 3)
            stamp = from_utime(cloud.utime)
            other = inbox.get(QUADROTOR_TRAJECTORY)
            if other is not None and other.n > 0 and len(pts):
                p_other, _ = codec.trajectory_from_msg(other).at(stamp)
                pts = pts[np.linalg.norm(pts - p_other, axis=1) > self.params.other_robot_radius_m]
            obstacles = self.map.update(stamp, pts, np.asarray(cloud.origin, float))
            self.n_clouds += 1
            out[OBSTACLES] = codec.obstacles_to_msg(stamp, obstacles)
        out[BASE_STATE] = _state_msg(base)
        return out

    def _extrapolated(self, t: float) -> Outputs:
        last = self._published
        if last is None or not 0.0 < t - last.t <= self.params.low_state_max_age_s:
            return {}
        self.n_extrapolated += 1
        base = last.extrapolated(t)
        return {BASE_STATE: _state_msg(base)}

    def safe_output(self, t: float, reason: str) -> Outputs:
        return {}

    def status_values(self) -> dict[str, float]:
        return {"odom_fused": float(self.n_odom_fused), "clouds": float(self.n_clouds),
                "rejected_samples": float(self.estimator.n_rejected),
                "extrapolated_samples": float(self.n_extrapolated),
                "started_from_prediction": float(self.n_priors),
                "ground_z_m": float(self.estimator.ground_z_m)}
