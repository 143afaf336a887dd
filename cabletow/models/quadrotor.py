"""The micro quadrotor's physical constants (paper IV-A: ~1.8 kg, PX4 Mini autopilot).

One source for the sim plant (MuJoCo body, rotor mixer), the PX4 emulator (thrust curve) and
the controllers (mass for the thrust-acceleration map, limits for (10e), (10f)).
"""

from __future__ import annotations

import numpy as np

from cabletow.models.physics import GRAVITY_M_S2  # noqa: F401 (re-exported)
"""|g| [m/s^2], the paper's g = [0, 0, 9.81]."""
from cabletow.params import param, parameters


@parameters
class QuadrotorModel:
    mass_kg: float = param(1.8, "kg", (0.1, 20.0))
    """Total mass including battery and cable attachment."""
    inertia_kg_m2: tuple[float, float, float] = param((0.015, 0.015, 0.026), "kg m^2", (1e-5, 1.0))
    """Principal inertia about the body FLU axes."""
    arm_length_m: float = param(0.17, "m", (0.02, 1.0))
    """Distance from the centre to each rotor axis (X configuration)."""
    rotor_max_thrust_n: float = param(11.0, "N", (0.1, 200.0))
    """Maximum thrust of one rotor (thrust-to-weight ≈ 2.5)."""
    rotor_yaw_moment_m: float = param(0.016, "m", (0.0, 0.2))
    """Reaction yaw torque per newton of thrust (N m per N)."""
    body_size_m: tuple[float, float, float] = param((0.20, 0.20, 0.06), "m", (0.01, 2.0))
    """Collision box full extents."""
    max_body_rate_rad_s: tuple[float, float, float] = param((3.0, 3.0, 1.5), "rad/s", (0.01, 20.0))
    """Body-rate command limits (roll, pitch, yaw) used by (10e), (10f)."""
    min_thrust_accel_m_s2: float = param(2.0, "m/s^2", (0.0, 20.0))
    """Lowest commanded thrust acceleration (keeps attitude authority)."""

    @property
    def max_thrust_accel_m_s2(self) -> float:
        """Thrust acceleration at full throttle [m/s^2]."""
        return 4.0 * self.rotor_max_thrust_n / self.mass_kg

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.diag(self.inertia_kg_m2)


DEFAULT = QuadrotorModel()
