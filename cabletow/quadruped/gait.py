"""Gait scheduler for the A1: stand and trot, phase from time, with smooth start and stop.

A trot has one period ``T`` and a duty factor ``d`` (stance fraction). Leg i's phase is
``phi_i = ((t - t_start) / T + offset_i) mod 1``; it is in stance for ``phi_i < d`` and swings
for ``phi_i >= d``, with swing progress ``s = (phi_i - d) / (1 - d)`` in [0, 1). Diagonal pairs
(FR, RL) and (FL, RR) are half a period apart. With ``d > 0.5`` both pairs stand together at
the cycle boundary, so the trot starts (``start``) and stops (``stop``: at the end of the cycle
in progress) with all four feet on the ground. ``walk_factor`` ramps from 0 to 1 over the first
trot cycles, so the robot trots in place before it walks.

Time is always an argument [s]; the scheduler's only state is its explicit fields.
"""

from __future__ import annotations

import math

import numpy as np

from cabletow.params import UNITLESS, param, parameters


@parameters
class GaitParams:
    """Trot timing."""

    period_s: float = param(0.4, "s", (0.25, 0.8))
    """Trot cycle period T."""
    duty: float = param(0.6, UNITLESS, (0.5, 0.75))
    """Stance fraction d of the cycle."""
    phase_offsets: tuple[float, float, float, float] = param((0.0, 0.5, 0.5, 0.0), UNITLESS, (0.0, 1.0))
    """Phase offset per leg, in cycles, Unitree order FR, FL, RR, RL."""
    in_place_cycles: float = param(1.0, UNITLESS, (0.0, 5.0))
    """Trot cycles in place before walking starts."""
    ramp_cycles: float = param(1.0, UNITLESS, (0.0, 5.0))
    """Cycles over which the walking speed ramps up to the command."""

    @property
    def swing_s(self) -> float:
        """Swing duration [s]."""
        return (1.0 - self.duty) * self.period_s

    @property
    def stance_s(self) -> float:
        """Stance duration [s]."""
        return self.duty * self.period_s


class GaitScheduler:
    """Contact schedule of the A1 (the set C of (9e), (9f))."""

    def __init__(self, params: GaitParams = GaitParams()) -> None:
        self.params = params
        self.trot_start_s: float | None = None
        """Time the current trot started [s]; None while standing."""
        self.trot_stop_s: float | None = None
        """Time the current trot ends (a cycle boundary) [s]; None = trot on."""

    # ------------------------------------------------------------------ mode changes
    def is_trotting(self, t: float) -> bool:
        """True while a trot is scheduled at time t [s]."""
        if self.trot_start_s is None or t < self.trot_start_s:
            return False
        return self.trot_stop_s is None or t < self.trot_stop_s

    def start(self, t: float) -> None:
        """Begin trotting at t [s] (no-op if already trotting; cancels a pending stop)."""
        if self.trot_start_s is not None and self.trot_stop_s is not None and t < self.trot_stop_s:
            self.trot_stop_s = None  # resume the trot in progress
            return
        if not self.is_trotting(t):
            self.trot_start_s = float(t)
            self.trot_stop_s = None

    def stop(self, t: float) -> None:
        """Stop at the end of the cycle in progress at t [s] (all feet down there)."""
        if not self.is_trotting(t) or self.trot_stop_s is not None:
            return
        assert self.trot_start_s is not None
        period = self.params.period_s
        cycles = math.ceil((t - self.trot_start_s) / period - 1e-9)
        self.trot_stop_s = self.trot_start_s + max(cycles, 1) * period

    def resume(self, t: float, contact: np.ndarray) -> bool:
        """Join a trot already under way (a restarted MPC): from the measured contact set at t
        [s], put the legs that are off the ground at mid-swing, walking at full speed. Returns
        False (nothing changed) when all feet are down or the pattern is not a trot's."""
        contact = np.asarray(contact, dtype=bool)
        if contact.all():
            return False
        p = self.params
        offsets = np.asarray(p.phase_offsets)
        mid_swing = p.duty + 0.5 * (1.0 - p.duty)
        for group in np.unique(offsets):
            swinging = np.isclose(offsets, group)
            if np.array_equal(~contact, swinging):
                base = (mid_swing - group) % 1.0
                cycles = math.ceil(p.in_place_cycles + p.ramp_cycles)
                self.trot_start_s = float(t) - (base + cycles) * p.period_s
                self.trot_stop_s = None
                return True
        return False

    def walk_factor(self, t: float) -> float:
        """Fraction [0, 1] of the commanded walking speed allowed at t (trot in place first)."""
        if not self.is_trotting(t):
            return 0.0
        assert self.trot_start_s is not None
        cycles = (t - self.trot_start_s) / self.params.period_s - self.params.in_place_cycles
        return float(np.clip(cycles / max(self.params.ramp_cycles, 1e-9), 0.0, 1.0))

    # ------------------------------------------------------------------ queries
    def leg_phase(self, t: float) -> np.ndarray:
        """(4,) cycle phase per leg in [0, 1) at t; NaN where the robot stands."""
        if not self.is_trotting(t):
            return np.full(4, np.nan)
        assert self.trot_start_s is not None
        base = (t - self.trot_start_s) / self.params.period_s
        phase = np.mod(base + np.asarray(self.params.phase_offsets), 1.0)
        return np.where(phase > 1.0 - 1e-9, 0.0, phase)  # round-off at the cycle boundary

    def contact(self, t: float) -> np.ndarray:
        """(4,) bool: leg in stance at t [s]."""
        phase = self.leg_phase(t)
        return ~(phase >= self.params.duty)  # NaN (standing) -> stance

    def swing_phase(self, t: float) -> np.ndarray:
        """(4,) swing progress s in [0, 1) for swinging legs, NaN for stance legs."""
        phase = self.leg_phase(t)
        d = self.params.duty
        with np.errstate(invalid="ignore"):
            s = (phase - d) / (1.0 - d)
        return np.where(phase >= d, s, np.nan)

    def contact_schedule(self, t0: float, dt: float, n: int) -> np.ndarray:
        """(n, 4) bool contact set at the knots t0 + k dt, k = 0..n-1."""
        return np.array([self.contact(t0 + k * dt) for k in range(n)], dtype=bool).reshape(n, 4)

    def swing_schedule(self, t0: float, dt: float, n: int) -> np.ndarray:
        """(n, 4) swing progress at the knots (NaN = stance)."""
        return np.array([self.swing_phase(t0 + k * dt) for k in range(n)]).reshape(n, 4)

    def swing_window(self, t: float, leg: int) -> tuple[float, float]:
        """(lift-off, touch-down) times [s] of the swing leg ``leg`` is in at t, or of its next
        swing if it is in stance; (inf, inf) if none is scheduled."""
        if self.trot_start_s is None or (self.trot_stop_s is not None and t >= self.trot_stop_s):
            return math.inf, math.inf
        p = self.params
        start = self.trot_start_s
        t_eff = max(t, start)
        base = (t_eff - start) / p.period_s + p.phase_offsets[leg]
        # lift-off when base crosses n + duty; the swing containing t or the next one
        n = math.floor(base - p.duty)
        lift = start + (n + p.duty - p.phase_offsets[leg]) * p.period_s
        if lift + p.swing_s <= t_eff + 1e-12:
            lift += p.period_s
        while lift < start - 1e-12:
            lift += p.period_s
        if self.trot_stop_s is not None and lift >= self.trot_stop_s - 1e-12:
            return math.inf, math.inf
        return lift, lift + p.swing_s
