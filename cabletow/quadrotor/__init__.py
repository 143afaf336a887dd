"""Quadrotor-side nodes: MPC, observer and the PX4 offboard link."""
