"""The rolling-radius calibration's runs: the quadruped stack towing alone in the sim plant.

For each candidate ``rolling_radius_m``, one in-process lockstep closed loop
(:class:`~cabletow.sim.closed_loop.ClosedLoop`: deterministic, the same numbers every time) of
quadruped_estimator, quadruped_observer, quadruped_mpc and quadruped_wbc on a scenario
(``indoor``), the mission's formation time-out short so the quadruped tows without waiting for a
quadrotor, at the mission goal's transport speed. The estimator's BASE_STATE velocity is
compared with the plant's GROUND_TRUTH trunk velocity at the same stamps (100 Hz) over the
steady walking window; :mod:`cabletow.quadruped.rolling_calibration` turns the biases into the
radius. ``cabletow calibrate rolling-radius`` runs it.

By default the estimator's creep state c is frozen at zero (``creep_std_m_s = 0``): c exists to
take up what the rolling model misses (it removes most of the bias, whatever the radius, once
the lidar odometry has pinned it), so the calibration of the model itself runs without it.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, NamedTuple, Sequence

import numpy as np

from cabletow import nodes
from cabletow.quadruped.rolling_calibration import Bias, forward_bias, zero_crossing
from cabletow.runtime.node import Node
from cabletow.sim import scenarios as S
from cabletow.sim.closed_loop import ClosedLoop

DEFAULT_CANDIDATES_M: tuple[float, ...] = (0.0, 0.005, 0.01, 0.015, 0.02)
"""From the foot centre (0) to pure rolling (the foot sphere's radius, 0.02 m) [m]."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """One calibration run, apart from the radius."""

    scenario: str = "indoor"
    """The scenario (its payload, cable and floor)."""
    seconds: float = 14.0
    """Sim time of each run [s]; the window ends here."""
    settle_s: float = 4.0
    """The window starts here [s]: after the start-up, the acceleration to speed and the cable
    going taut."""
    speed_m_s: float = 0.3
    """Transport speed of the mission goal [m/s]."""
    formation_timeout_s: float = 0.3
    """The mission's wait for the quadrotor [s]: there is none."""
    freeze_creep: bool = True
    """Run the estimator with its creep state c frozen at zero (module docstring)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.settle_s < self.seconds:
            raise ValueError(f"the window {self.settle_s:g}-{self.seconds:g} s is empty")


class RunResult(NamedTuple):
    radius_m: float
    """The candidate [m]."""
    bias: Bias
    """Its forward-velocity error over the window."""
    wall_s: float
    """Wall-clock time of the run [s]."""


class Calibration(NamedTuple):
    runs: tuple[RunResult, ...]
    """Every run, in the order run (the candidates, then the refinements)."""
    grid_radius_m: float
    """The zero crossing from the candidates alone [m]."""
    radius_m: float
    """The zero crossing from every run, refinements included [m]."""
    config: RunConfig


def build_stack(radius_m: float, config: RunConfig) -> list[Node]:
    """The quadruped's four nodes for one run."""
    estimator = {"rolling_radius_m": float(radius_m)}
    if config.freeze_creep:
        estimator["creep_std_m_s"] = 0.0
    return [nodes.build("quadruped_estimator", {"estimator": estimator}),
            nodes.build("quadruped_observer"),
            nodes.build("quadruped_mpc", {"mission": {"formation_timeout_s": config.formation_timeout_s}}),
            nodes.build("quadruped_wbc")]


def velocity_samples(log: dict[str, list]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t [s] (N,), BASE_STATE v (N, 3), GROUND_TRUTH trunk v (N, 3)) at the stamps both have,
    from a closed loop's decoded ``log``; world [m/s]."""
    est = {m.utime: m.v for m in log["BASE_STATE"]}
    t, v_est, v_true = [], [], []
    for g in log["GROUND_TRUTH"]:
        if g.utime in est:
            trunk = next(b for b in g.bodies if b.name == "quadruped")
            t.append(g.utime * 1e-6)
            v_est.append(est[g.utime])
            v_true.append(trunk.v)
    return np.array(t), np.array(v_est, float).reshape(-1, 3), np.array(v_true, float).reshape(-1, 3)


def measure(radius_m: float, config: RunConfig = RunConfig()) -> RunResult:
    """One closed loop with this radius; its bias over [settle_s, seconds]."""
    start = time.monotonic()
    cl = ClosedLoop(S.scenario(config.scenario), build_stack(radius_m, config),
                    keep=("BASE_STATE", "GROUND_TRUTH"))
    # The goal's speed is the plant service's parameter (ClosedLoop keeps its defaults).
    cl.service.params = dataclasses.replace(cl.service.params, transport_speed_m_s=config.speed_m_s)
    try:
        cl.run(config.seconds)
    finally:
        cl.close()
    if any(g.quadruped_fell for g in cl.log["GROUND_TRUTH"]):
        raise RuntimeError(f"the quadruped fell with rolling_radius_m={radius_m:g}")
    bias = forward_bias(*velocity_samples(cl.log), (config.settle_s, config.seconds))
    return RunResult(float(radius_m), bias, time.monotonic() - start)


def calibrate(candidates_m: Sequence[float] = DEFAULT_CANDIDATES_M, config: RunConfig = RunConfig(),
              refine: int = 1, progress: Callable[[RunResult], None] | None = None) -> Calibration:
    """Run every candidate (one closed loop at a time), fit the zero crossing, then ``refine``
    more runs, each at the latest fit, and fit again with them (the bracket shrinks to the fit
    and its neighbour). NoSignChange if the candidates' biases do not bracket zero."""
    runs: list[RunResult] = []

    def run(r: float) -> None:
        runs.append(measure(r, config))
        if progress is not None:
            progress(runs[-1])

    def fit() -> float:
        return zero_crossing([x.radius_m for x in runs], [x.bias.mean_m_s for x in runs])

    for r in candidates_m:
        run(r)
    grid = radius = fit()
    for _ in range(refine):
        if min(abs(radius - x.radius_m) for x in runs) < 1e-5:
            break  # already measured there
        run(radius)
        radius = fit()
    return Calibration(tuple(runs), grid, radius, config)


def to_dict(c: Calibration) -> dict:
    """The result as JSON-ready numbers (SI units in the keys)."""
    return {
        "radius_m": c.radius_m,
        "grid_radius_m": c.grid_radius_m,
        "runs": [{"radius_m": r.radius_m, "bias_m_s": r.bias.mean_m_s, "rms_m_s": r.bias.rms_m_s,
                  "samples": r.bias.samples, "true_speed_m_s": r.bias.true_speed_m_s,
                  "wall_s": r.wall_s} for r in c.runs],
        "config": dataclasses.asdict(c.config),
    }
