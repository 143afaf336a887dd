"""Timing of px4_link's logic on its own (no sockets, no encoding)."""

from __future__ import annotations

import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from cabletow.bench_timing import summarise
from cabletow.models.quadrotor import GRAVITY_M_S2
from cabletow.quadrotor.px4_link import Px4LinkLogic
from cabletow.quadrotor.px4_protocol import MODE_OFFBOARD, encode_custom_mode
from cabletow.types import QuadrotorCommand


def bench_px4_link_step(n: int = 5000) -> dict:
    """p50/p99 of :meth:`Px4LinkLogic.step` [µs] on a 100 Hz tick with typical inbound traffic
    (per tick: ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HIGHRES_IMU; a HEARTBEAT each 100) and
    a new command each tick, airborne in OFFBOARD. No sockets; encode/decode not included."""
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def stamped(m):
        m.pack(enc)
        return m

    hb = stamped(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
        encode_custom_mode(*MODE_OFFBOARD), mavlink.MAV_STATE_ACTIVE, 3))
    ext = stamped(mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_IN_AIR))
    logic = Px4LinkLogic()
    logic.request("calibrate_start")
    samples = np.empty(n)
    for k in range(n):
        t = k * 0.01
        ms = int(t * 1000)
        inbound = [
            stamped(mavlink.MAVLink_attitude_quaternion_message(ms, 1.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0)),
            stamped(mavlink.MAVLink_local_position_ned_message(ms, 0.0, 0.0, -1.5, 0.0, 0.0, 0.0)),
            stamped(mavlink.MAVLink_highres_imu_message(ms * 1000, 0.0, 0.0, -GRAVITY_M_S2, 0.01, 0.0, 0.0,
                                                        0, 0, 0, 0, 0, 0, 0, 63)),
        ]
        if k % 100 == 0:
            inbound += [hb, ext]
        cmd = QuadrotorCommand(t=t, thrust_accel=GRAVITY_M_S2, body_rates=np.array([0.0, 0.01, 0.0]))
        t0 = time.perf_counter()
        logic.step(t, inbound, cmd)
        samples[k] = time.perf_counter() - t0
    return summarise(samples, inbound_per_step=3, tick_hz=100)
