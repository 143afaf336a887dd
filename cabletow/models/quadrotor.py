"""The micro quadrotor's physical constants (paper IV-A: ~1.8 kg, PX4 Mini autopilot).

One source for the sim plant (MuJoCo body, rotor mixer), the PX4 emulator (thrust curve) and
the controllers (mass for the thrust-acceleration map, limits for (10e), (10f)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cabletow.models.physics import GRAVITY_M_S2  # noqa: F401 (re-exported)
"""|g| [m/s^2], the paper's g = [0, 0, 9.81]."""


@dataclass(frozen=True)
class QuadrotorModel:
    mass_kg: float = 1.8
    """Total mass including battery and cable attachment [kg]."""
    inertia_kg_m2: tuple[float, float, float] = (0.015, 0.015, 0.026)
    """Principal inertia about the body FLU axes [kg·m^2]."""
    arm_length_m: float = 0.17
    """Distance from the centre to each rotor axis [m] (X configuration)."""
    rotor_max_thrust_n: float = 11.0
    """Maximum thrust of one rotor [N] (thrust-to-weight ≈ 2.5)."""
    rotor_yaw_moment_m: float = 0.016
    """Reaction yaw torque per newton of thrust [N·m/N]."""
    body_size_m: tuple[float, float, float] = (0.20, 0.20, 0.06)
    """Collision box full extents [m]."""
    max_body_rate_rad_s: tuple[float, float, float] = (3.0, 3.0, 1.5)
    """Body-rate command limits (roll, pitch, yaw) used by (10e), (10f) [rad/s]."""
    min_thrust_accel_m_s2: float = 2.0
    """Lowest commanded thrust acceleration (keeps attitude authority) [m/s^2]."""

    @property
    def max_thrust_accel_m_s2(self) -> float:
        """Thrust acceleration at full throttle [m/s^2]."""
        return 4.0 * self.rotor_max_thrust_n / self.mass_kg

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.diag(self.inertia_kg_m2)


DEFAULT = QuadrotorModel()
