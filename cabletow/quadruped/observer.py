"""The quadruped's payload observers (6b)/(7b) for tau_1 and (6c)/(7c) for tau_2.

Nominal model (paper (1c), (1d)), body frame:
    omega_dot = I^-1 (-omega x I omega + sum_i r_i(q) x f_i) + tau_1          (1c)
    v_dot     = g(theta) + (1/m) sum_i f_i + tau_2                              (1d)
with omega the trunk angular velocity [rad/s], v the CoM velocity in body axes [m/s], f_i the
ground reaction forces on the feet in body axes [N], r_i the foot positions relative to the CoM
in body axes [m], I the composite inertia about the CoM in body axes [kg m^2] (pinocchio),
m the total mass [kg], g(theta) = R^T [0, 0, -9.81]. As in the paper, (1d) omits the
-omega x v transport term; tau_2 absorbs it (small at walking rates).

Inputs per step: a :class:`BaseState` (estimator output) and the GRFs applied over the last
interval (the WBC's commanded contact forces of the previous tick), body frame, (4, 3).
Output: :class:`QuadrupedObserverEstimate`, including the estimated external force on the
robot in world axes, m R tau_2 [N], which the run summary compares with the true cable force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cabletow.observers.disturbance import HighGainObserver, HighGainParams
from cabletow.quadruped.kinematics import GRAVITY_M_S2, A1Kinematics, configuration, cross
from cabletow.types import BaseState


@dataclass(frozen=True)
class QuadrupedObserverParams:
    """Gains of (6b), (6c), (7b), (7c)."""

    beta_1: float = 1.0
    """(6b) gain on omega - omega_hat [-], > 0."""
    beta_2: float = 2.0
    """(7b) gain on omega - omega_hat [-], > 0."""
    gamma_1: float = 1.0
    """(6c) gain on v - v_hat [-], > 0."""
    gamma_2: float = 2.0
    """(7c) gain on v - v_hat [-], > 0."""
    epsilon: float = 0.05
    """High-gain time scale [s], > 0 (CLI: observer.epsilon)."""
    enabled: bool = True
    """False: both estimates held at zero (CLI: observer.enabled)."""
    dt_min_s: float = 1e-4
    """Lower clamp of the sample interval [s]."""
    dt_max_s: float = 0.05
    """Upper clamp of the sample interval [s]."""
    max_tau_1_rad_s2: float = 200.0
    """Sanity bound on |tau_1| components [rad/s^2]; beyond it the estimate is flagged."""
    max_tau_2_m_s2: float = 50.0
    """Sanity bound on |tau_2| components [m/s^2]; beyond it the estimate is flagged."""


@dataclass(frozen=True)
class QuadrupedObserverEstimate:
    """Output of :class:`QuadrupedObserver` at one sample."""

    t: float
    """Sample time [s]."""
    tau_1: np.ndarray
    """Angular disturbance (1c), body axes [rad/s^2] (3,)."""
    tau_2: np.ndarray
    """Linear disturbance (1d), body axes [m/s^2] (3,)."""
    force_world_n: np.ndarray
    """Estimated external force on the robot m R tau_2, world axes [N] (3,)."""
    omega_hat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """(7b) state: trunk angular velocity estimate, body [rad/s] (3,)."""
    v_hat: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """(7c) state: CoM velocity estimate, body [m/s] (3,)."""
    ok: bool = True
    """False when this sample was rejected (estimate held) or is out of bounds."""
    enabled: bool = True


class QuadrupedObserver:
    """tau_1, tau_2 observers of the A1; one :meth:`step` per estimator sample."""

    def __init__(self, params: QuadrupedObserverParams = QuadrupedObserverParams(),
                 kinematics: A1Kinematics | None = None) -> None:
        self.params = params
        self.kin = A1Kinematics() if kinematics is None else kinematics
        common = dict(epsilon=params.epsilon, dim=3, enabled=params.enabled,
                      dt_min_s=params.dt_min_s, dt_max_s=params.dt_max_s)
        self.obs_1 = HighGainObserver(HighGainParams(k1=params.beta_1, k2=params.beta_2, **common))
        self.obs_2 = HighGainObserver(HighGainParams(k1=params.gamma_1, k2=params.gamma_2, **common))

    def reset(self) -> None:
        self.obs_1.reset()
        self.obs_2.reset()

    def nominal(self, base: BaseState, forces_body: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(omega, v_com_body, f_nominal_1c, f_nominal_1d, R) of the nominal model."""
        q, v = configuration(base)
        kin = self.kin
        inertia = kin.centroidal_inertia_body(q)   # ccrba: also places joints, CoM, A_g
        d = kin.data
        com = d.com[0].copy()
        vcom = (d.Ag[:3] @ v) / kin.mass_kg         # linear centroidal momentum / m
        rot = d.oMi[1].rotation.copy()
        pin.updateFramePlacements(kin.model, kin.data)
        feet = kin.foot_positions_world()
        r_body = (feet - com) @ rot                 # r_i(q): foot relative to CoM, body axes
        omega = np.asarray(base.omega_body, dtype=float)
        f = np.asarray(forces_body, dtype=float).reshape(4, 3)
        moment = cross(r_body, f).sum(axis=0)
        f1 = np.linalg.solve(inertia, moment - cross(omega, inertia @ omega))       # (1c)
        g_body = rot.T @ np.array([0.0, 0.0, -GRAVITY_M_S2])
        f2 = g_body + f.sum(axis=0) / kin.mass_kg                                    # (1d)
        return omega, rot.T @ vcom, f1, f2, rot

    def step(self, base: BaseState, forces_body: np.ndarray,
             phi_hat_1: np.ndarray | None = None, phi_hat_2: np.ndarray | None = None
             ) -> QuadrupedObserverEstimate:
        """Advance both observers to ``base.t`` [s]. ``forces_body``: (4, 3) GRFs on the feet
        [N], body axes, Unitree order, applied since the previous sample. ``phi_hat_*``: the
        Remark 2 priors for d/dt tau (default 0)."""
        p = self.params
        check = (np.sum(forces_body) + np.sum(base.q) + np.sum(base.dq) + np.sum(base.v_world)
                 + np.sum(base.p_world) + np.sum(base.omega_body))
        qn = float(np.dot(base.quat_wxyz, base.quat_wxyz))
        finite = math.isfinite(float(check)) and math.isfinite(qn) and qn > 1e-12
        if finite:
            omega, v_body, f1, f2, rot = self.nominal(base, forces_body)
            tau_1, omega_hat, ok1 = self.obs_1.update(base.t, omega, f1, phi_hat_1)   # (6b),(7b)
            tau_2, v_hat, ok2 = self.obs_2.update(base.t, v_body, f2, phi_hat_2)      # (6c),(7c)
            ok = ok1 and ok2
        else:
            rot = np.eye(3)
            tau_1, omega_hat = self.obs_1.tau_hat.copy(), self.obs_1.y_hat.copy()
            tau_2, v_hat = self.obs_2.tau_hat.copy(), self.obs_2.y_hat.copy()
            ok = False
        ok = ok and bool(np.all(np.abs(tau_1) <= p.max_tau_1_rad_s2)
                         and np.all(np.abs(tau_2) <= p.max_tau_2_m_s2))
        return QuadrupedObserverEstimate(
            t=float(base.t), tau_1=tau_1, tau_2=tau_2,
            force_world_n=self.kin.mass_kg * rot @ tau_2,
            omega_hat=omega_hat, v_hat=v_hat, ok=ok, enabled=p.enabled)


def bench_quadruped_observer(n: int = 2000) -> dict:
    """Timing of :meth:`QuadrupedObserver.step` (pinocchio nominal model + both observers)."""
    import time

    from cabletow.models import a1

    dut = QuadrupedObserver()
    rng = np.random.default_rng(0)
    times = []
    for k in range(n):
        base = BaseState(t=k * 0.002, quat_wxyz=np.array([1.0, 0, 0, 0]),
                         p_world=np.array([0, 0, 0.3]), v_world=rng.normal(0, 0.1, 3),
                         omega_body=rng.normal(0, 0.1, 3),
                         q=a1.STAND_JOINT_POSITIONS_RAD + rng.normal(0, 0.01, 12),
                         dq=rng.normal(0, 0.1, 12), contact=np.ones(4, bool))
        forces = np.tile([0.0, 0.0, 33.7], (4, 1))
        t0 = time.perf_counter()
        dut.step(base, forces)
        times.append(time.perf_counter() - t0)
    us = np.array(times[100:]) * 1e6
    return {"quadruped_observer.step": {"p50": float(np.percentile(us, 50)),
                                        "p99": float(np.percentile(us, 99)), "unit": "us",
                                        "samples": len(us), "rate_hz": 500}}
