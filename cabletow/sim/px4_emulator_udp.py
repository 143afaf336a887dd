"""The emulated PX4's I/O shell: the UDP socket of PX4 SITL's onboard link around
:class:`~cabletow.sim.px4_emulator.Px4Logic` (see that module for the per-step use)."""

from __future__ import annotations

import numpy as np

from cabletow.models.quadrotor import DEFAULT as DEFAULT_QUADROTOR
from cabletow.models.quadrotor import QuadrotorModel
from cabletow.quadrotor.px4_protocol import MavlinkConnection
from cabletow.sim.px4_emulator import Px4Logic
from cabletow.sim.px4_emulator_params import STREAM_IDS, Px4EmulatorParams
from cabletow.types import QuadrotorState


class Px4Emulator:
    """I/O shell around :class:`Px4Logic`: one non-blocking UDP socket, pymavlink codec.

    Binds ``bind`` (default 127.0.0.1:14580) and sends everything to ``remote`` (default
    127.0.0.1:14540), as PX4 SITL's onboard link does. Never blocks except in
    :meth:`wait_for_input`.
    """

    def __init__(self, params: Px4EmulatorParams | None = None, model: QuadrotorModel = DEFAULT_QUADROTOR,
                 *, bind: tuple[str, int] = ("127.0.0.1", 14580),
                 remote: tuple[str, int] = ("127.0.0.1", 14540)) -> None:
        self.logic = Px4Logic(params, model)
        p = self.logic.params
        self.conn = MavlinkConnection(bind[0], bind[1], remote=remote, follow_sender=False,
                                      system_id=p.system_id, component_id=p.component_id)
        self._last_streams: list = []
        """The telemetry streams of the latest poll that sent any."""

    @property
    def last_setpoint_time_boot_ms(self) -> int:
        """``time_boot_ms`` of the latest accepted SET_ATTITUDE_TARGET (-1 if none yet)."""
        return self.logic.last_setpoint_time_boot_ms

    def wait_for_input(self, timeout_s: float) -> bool:
        """Sleep in select() until a datagram is readable or ``timeout_s`` [s] passes."""
        return self.conn.wait(timeout_s)

    def observe(self, t: float, state: QuadrotorState, specific_force_body: np.ndarray | None = None) -> None:
        self.logic.observe(t, state, specific_force_body)

    def poll(self, t: float) -> int:
        """Read all pending MAVLink, send the replies and the streams due at ``t``; returns #sent."""
        out: list = []
        for m in self.conn.receive():
            out += self.logic.handle_message(t, m)
        due = self.logic.due_messages(t)
        streams = [m for m in due if m.get_type() in STREAM_IDS]
        if streams:
            self._last_streams = streams
        return self.conn.send(out + due)

    def repeat_streams(self) -> int:
        """Send the latest telemetry streams again, behind a HEARTBEAT; returns #sent. The sim
        plant does this when it repeats a tick it waits long for px4_link's setpoint at: a
        px4_link started since (a restart) needs the autopilot's heartbeat and this tick's
        telemetry to step the tick, as every other restarted process gets its inputs again."""
        return self.conn.send([self.logic.heartbeat(), *self._last_streams])

    def update(self, t: float, state: QuadrotorState | None = None,
               specific_force_body: np.ndarray | None = None) -> tuple[float, np.ndarray]:
        return self.logic.update(t, state, specific_force_body)

    def step(self, t: float, state: QuadrotorState, specific_force_body: np.ndarray | None = None
             ) -> tuple[float, np.ndarray]:
        """observe + poll + update (no lockstep waiting)."""
        self.observe(t, state, specific_force_body)
        self.poll(t)
        return self.update(t)

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Px4Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
