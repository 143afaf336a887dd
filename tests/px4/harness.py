"""Test harnesses: emulator + rigid body stepped in simulated time, with MAVLink over loopback UDP.

Loopback UDP delivers a datagram into the receiver's queue inside ``sendto``, so a message sent
in one simulated step is readable in the next: the runs are deterministic.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from cabletow.quadrotor.px4_link import Px4LinkLogic  # noqa: E402
from cabletow.quadrotor.px4_link_params import Px4LinkParams  # noqa: E402
from cabletow.quadrotor.px4_protocol import MavlinkConnection  # noqa: E402
from cabletow.sim.px4_emulator_params import Px4EmulatorParams  # noqa: E402
from cabletow.sim.px4_emulator_udp import Px4Emulator  # noqa: E402

from .rigid_body import RigidBody  # noqa: E402

DT_S = 0.001


class EmulatorRig:
    """Px4Emulator on an ephemeral port, talking to a plain pymavlink (mavutil) client."""

    def __init__(self, params: Px4EmulatorParams | None = None, body: RigidBody | None = None) -> None:
        self.client = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common",
                                                 source_system=1, source_component=191)
        client_port = self.client.port.getsockname()[1]
        self.emu = Px4Emulator(params, bind=("127.0.0.1", 0), remote=("127.0.0.1", client_port))
        self.body = body or RigidBody()
        self.k = 0
        self.received: list = []

    @property
    def t(self) -> float:
        return self.k * DT_S

    def run(self, duration_s: float, each_ms=None) -> None:
        """Step physics for ``duration_s``; ``each_ms(rig)`` is called every ms before the step."""
        for _ in range(int(round(duration_s / DT_S))):
            t = self.t
            self.emu.observe(t, self.body.state(t), self.body.specific_force)
            self.emu.poll(t)
            self.drain()
            if each_ms is not None:
                each_ms(self)
            thrust, torque = self.emu.update(t)
            self.body.step(DT_S, thrust, torque)
            self.k += 1
        self.emu.poll(self.t)
        self.drain()

    def drain(self) -> list:
        new = []
        while (m := self.client.recv_match(blocking=False)) is not None:
            if m.get_type() != "BAD_DATA":
                new.append((self.t, m))
        self.received += new
        return new

    def of_type(self, name: str, since_s: float = -1.0) -> list:
        return [m for (t, m) in self.received if m.get_type() == name and t >= since_s]

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.client.mav.command_long_send(1, 1, command, 0, *p)

    def setpoint(self, thrust: float, rates_frd=(0.0, 0.0, 0.0), type_mask: int = 128) -> None:
        self.client.mav.set_attitude_target_send(int(round(self.t * 1000)), 1, 1, type_mask,
                                                 [1.0, 0.0, 0.0, 0.0], *rates_frd, thrust)

    def close(self) -> None:
        self.emu.close()
        self.client.close()


class LinkRig:
    """Px4Emulator + Px4LinkLogic/MavlinkConnection + rigid body, link stepped every 10 ms."""

    def __init__(self, emu_params: Px4EmulatorParams | None = None,
                 link_params: Px4LinkParams | None = None, body: RigidBody | None = None,
                 link_period_ms: int = 10) -> None:
        self.conn = MavlinkConnection("127.0.0.1", 0)
        self.emu = Px4Emulator(emu_params, bind=("127.0.0.1", 0), remote=self.conn.local_address)
        self.link = Px4LinkLogic(link_params)
        self.body = body or RigidBody()
        self.k = 0
        self.period = link_period_ms
        self.state = None
        self.out = None
        self.autopilot_alive = True
        self.log: list = []  # (t, inbound, command) for replay
        self.thrust_n = 0.0
        """The emulator's latest collective thrust [N]."""

    @property
    def t(self) -> float:
        return self.k * DT_S

    def run(self, duration_s: float, controller=None, until=None, disturbance=None) -> bool:
        """Step for ``duration_s``; ``controller(rig) -> QuadrotorCommand | None`` at link ticks.
        Stops early (returning True) when ``until(rig)`` holds after a link tick.
        ``disturbance(rig) -> tau_2 [m/s^2] | None``: what the quadrotor observer would tell
        the link at its ticks."""
        for _ in range(int(round(duration_s / DT_S))):
            t = self.t
            self.emu.observe(t, self.body.state(t), self.body.specific_force)
            if self.autopilot_alive:  # False: the autopilot keeps flying but sends nothing
                self.emu.poll(t)
            if self.k % self.period == 0:
                inbound = self.conn.receive()
                cmd = controller(self) if controller is not None else None
                self.log.append((t, inbound, cmd))
                tau = disturbance(self) if disturbance is not None else None
                self.out = self.link.step(t, inbound, cmd, tau)
                self.conn.send(self.out.messages)
                if self.out.state is not None:
                    self.state = self.out.state
                if until is not None and until(self):
                    self.k += 1
                    return True
            thrust, torque = self.emu.update(t)
            self.thrust_n = thrust
            self.body.step(DT_S, thrust, torque)
            self.k += 1
        return False

    @property
    def status(self) -> dict:
        return self.out.status

    def close(self) -> None:
        self.emu.close()
        self.conn.close()
