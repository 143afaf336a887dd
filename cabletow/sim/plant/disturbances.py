"""Disturbances of the sim plant, applied before every physics step:

* pushes: constant forces on the A1 trunk's centre of mass over given intervals, scheduled at
  the start or injected at run time;
* wind on the quadrotor: a mean plus Ornstein-Uhlenbeck gusts, exactly discretised per step
  (``g <- a g + σ sqrt(1 - a²) n``, ``a = exp(-dt / τ)``), acting through quadratic drag
  ``F = c |v_rel| v_rel``;
* a mass put rigidly on top of the payload at a given time (the payload body's mass, CoM and
  inertia become those of the composite).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from cabletow.sim import world as W
from cabletow.sim.plant.params import DisturbanceParams, Push


class Disturbances:
    """The disturbances of ``params`` on a world built with payload ``payload``; the gusts draw
    from ``rng``."""

    def __init__(self, params: DisturbanceParams, payload: W.PayloadParams,
                 rng: np.random.Generator):
        self.params = params
        self._payload = payload
        self._rng = rng
        self._gust = np.zeros(2)
        self._pushes: list[Push] = list(params.pushes)
        self.added_mass_present = False
        """The added mass sits on the payload."""
        self.push_now_n = np.zeros(3)
        """Push acting on the trunk during the last step, world [N] (3,)."""
        self.wind_now_m_s = np.zeros(3)
        """Wind velocity during the last step, world [m/s] (3,)."""
        self.wind_force_now_n = np.zeros(3)
        """Drag force on the quadrotor during the last step, world [N] (3,)."""

    def add_push(self, push: Push) -> None:
        """Schedule another push on the A1 trunk (e.g. a fault injected at run time)."""
        self._pushes.append(push)

    def push_force(self, t: float) -> np.ndarray:
        """Total push force on the trunk at time ``t`` [s], world [N] (3,)."""
        f = np.zeros(3)
        for p in self._pushes:
            if p.start_s <= t < p.start_s + p.duration_s:
                f += np.asarray(p.force_world_n, dtype=float)
        return f

    def wind_velocity(self) -> np.ndarray:
        """Current wind velocity (mean + gust), world [m/s] (3,)."""
        w = self.params.wind
        mean = w.mean_speed_m_s * np.array([math.cos(w.direction_rad), math.sin(w.direction_rad)])
        return np.array([*(mean + self._gust), 0.0])

    def advance_gust(self, dt: float) -> None:
        """Advance the gusts by one physics step of ``dt`` [s]."""
        w = self.params.wind
        if w.gust_std_m_s <= 0.0:
            return
        a = math.exp(-dt / w.gust_time_constant_s)
        self._gust = a * self._gust + w.gust_std_m_s * math.sqrt(1 - a * a) * \
            self._rng.normal(0.0, 1.0, 2)

    def apply(self, m: mujoco.MjModel, d: mujoco.MjData, idx: W.WorldIndex, t: float) -> None:
        """Set the disturbances acting during the step starting at ``t`` [s]: add the mass once
        its time has come, the push on the trunk and the drag on the quadrotor
        (``d.xfrc_applied``)."""
        dp = self.params
        if not self.added_mass_present and dp.added_mass_kg > 0.0 and t >= dp.added_at_s:
            self._add_mass(m, idx, dp.added_mass_kg)
        self.push_now_n = self.push_force(t)
        d.xfrc_applied[idx.trunk_body] = [*self.push_now_n, 0.0, 0.0, 0.0]
        self.wind_now_m_s = self.wind_velocity()
        v = d.qvel[idx.dof_quadrotor:idx.dof_quadrotor + 3]
        v_rel = self.wind_now_m_s - v
        self.wind_force_now_n = dp.wind.drag_coeff_n_s2_m2 * np.linalg.norm(v_rel) * v_rel
        d.xfrc_applied[idx.quadrotor_body] = [*self.wind_force_now_n, 0.0, 0.0, 0.0]

    def _add_mass(self, m: mujoco.MjModel, idx: W.WorldIndex, mass_kg: float) -> None:
        """Rigidly attach ``mass_kg`` on top of the payload: the payload body's mass, CoM and
        inertia become those of the composite; model constants are recomputed."""
        b = idx.payload_body
        mass, ipos, inertia = W.payload_inertial(self._payload, mass_kg)
        m.body_mass[b] = mass
        m.body_ipos[b] = ipos
        m.body_inertia[b] = inertia
        scratch = mujoco.MjData(m)
        mujoco.mj_setConst(m, scratch)
        m.geom_rgba[idx.added_mass_geom, 3] = 1.0
        self.added_mass_present = True
