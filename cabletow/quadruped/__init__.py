"""The Unitree A1 side of the stack: estimation, observer, MPC, whole-body control."""
