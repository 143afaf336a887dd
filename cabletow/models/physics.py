"""Physical constants shared by the models, the controllers and the plant (one source)."""

GRAVITY_M_S2 = 9.81
"""Standard gravity [m/s^2] (pinocchio's and MuJoCo's models use the same 9.81)."""
