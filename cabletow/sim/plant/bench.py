"""Measurements of the sim plant itself: the wall time of a physics step of the full world
(:func:`bench_sim_step`, run by ``cabletow bench`` as ``sim.step``) and the agreement of the
A1's mass and inertia between MuJoCo and pinocchio, both loading the same URDF
(:func:`mass_inertia_agreement`)."""

from __future__ import annotations

import time as _wallclock

import mujoco
import numpy as np

from cabletow.bench_timing import percentiles, summarise
from cabletow.models import a1
from cabletow.models.physics import GRAVITY_M_S2
from cabletow.sim import world as W
from cabletow.sim.plant.actuators import stand_hold_command
from cabletow.sim.plant.plant import Plant


def bench_sim_step(n_steps: int = 2000, seed: int = 0) -> dict:
    """Wall time of one 1 ms physics step of the full world (A1 PD-holding its stance, the
    quadrotor at m·g thrust, payload on the floor, wall + blocks terrain) [µs] (p50/p99; also
    the thread's CPU time cpu_p50/cpu_p99, which ignores preemption by other processes), and
    the real-time factor (sim time / wall time) of that loop."""
    wp = W.WorldParams(terrain="blocks", walls=(W.Wall(),))
    plant = Plant(wp, seed)
    qm = wp.quadrotor
    plant.apply_quadrotor_wrench(qm.mass_kg * GRAVITY_M_S2, np.zeros(3))
    times = np.zeros(n_steps)
    cpu = np.zeros(n_steps)
    for i in range(n_steps):
        if i % 2 == 0:
            plant.apply_low_command(stand_hold_command(plant.time))
        c0 = _wallclock.thread_time()
        t0 = _wallclock.perf_counter()
        plant.step(1)
        times[i] = _wallclock.perf_counter() - t0
        cpu[i] = _wallclock.thread_time() - c0
    total_s = times.sum()
    cpu_p50, cpu_p99 = percentiles(cpu * 1e6)
    return {
        **summarise(times), "timestep_s": plant.timestep_s, "n_steps": n_steps,
        "cpu_p50": cpu_p50, "cpu_p99": cpu_p99,
        "realtime_factor": float(n_steps * plant.timestep_s / total_s),
        "world": "A1 + quadrotor + payload + 2 cables + wall + blocks",
        "nv": int(plant.model.nv), "ngeom": int(plant.model.ngeom),
    }


def mass_inertia_agreement() -> dict:
    """A1 total mass [kg] and the floating-base composite inertia (the 6x6 top-left block of
    the joint-space mass matrix at the stand posture, base at identity) in MuJoCo vs
    pinocchio (same URDF); also the max abs difference over the whole 18x18 mass matrix."""
    import pinocchio as pin

    wp = W.WorldParams()
    m, idx = W.build_model(wp)
    d = mujoco.MjData(m)
    d.qpos[:] = W.initial_qpos(m, idx)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    dofs = np.concatenate([np.arange(idx.dof_root, idx.dof_root + 6), idx.joint_dof])
    M_mj = M[np.ix_(dofs, dofs)]
    mass_mj = float(m.body_subtreemass[idx.root_body])

    pm = a1.pinocchio_model()
    pd = pm.createData()
    q = pin.neutral(pm)
    q[2] = W.stand_trunk_height_m()
    q[7:] = a1.unitree_to_pin(a1.STAND_JOINT_POSITIONS_RAD)
    M_pin = pin.crba(pm, pd, q)
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    order = np.concatenate([np.arange(6), 6 + a1.UNITREE_TO_PIN])  # pin dofs in Unitree order
    M_pin_u = M_pin[np.ix_(order, order)]
    mass_pin = float(sum(inert.mass for inert in pm.inertias))
    return {
        "mass_mujoco_kg": mass_mj,
        "mass_pinocchio_kg": mass_pin,
        "base_inertia_mujoco": M_mj[:6, :6].tolist(),
        "base_inertia_pinocchio": M_pin_u[:6, :6].tolist(),
        "base_block_max_abs_diff": float(np.max(np.abs(M_mj[:6, :6] - M_pin_u[:6, :6]))),
        "full_mass_matrix_max_abs_diff": float(np.max(np.abs(M_mj - M_pin_u))),
    }
