"""Both robots' seven nodes and the sim plant in one process: the whole system, deterministic.

The same nodes, parameters and input selection as ``cabletow sim`` (which runs them as separate
processes over LCM); here they step synchronously on ``memq://`` (:class:`ClosedLoop`) with
px4_link's MAVLink on real loopback UDP to the plant's PX4 emulator (private ports), through
the px4_link process's own shell. Used by the integration tests, the studies and anything that
needs a quick full run.
"""

from __future__ import annotations

from typing import Iterable, Mapping

from cabletow import nodes
from cabletow.nodes.px4_link import MAVLINK_TX, Px4LinkNode
from cabletow.shells.px4_link import MavlinkShell
from cabletow.quadrotor.px4_protocol import MavlinkConnection
from cabletow.sim import scenarios as S
from cabletow.sim.closed_loop import ClosedLoop

ORDER = ("quadruped_estimator", "quadruped_observer", "quadruped_mpc", "quadruped_wbc",
         "px4_link", "quadrotor_observer", "quadrotor_mpc")
"""Step order within a tick: each node sees what the ones before it published at that tick
(as lockstep's input waits arrange between processes)."""


def attach_mavlink(loop: ClosedLoop, node: Px4LinkNode, conn: MavlinkConnection) -> MavlinkShell:
    """px4_link's own MAVLink shell on ``loop``'s bus, as in its process: before the node's step
    the frames ``conn`` read go out on PX4_MAVLINK_RX (dispatched at once: the node's inbox, the
    log), and each PX4_MAVLINK_TX published is sent on ``conn``."""
    def deliver(channel: str, data: bytes) -> None:
        loop.lc.publish(channel, data)
        loop._drain()

    shell = MavlinkShell(node, conn, deliver, lockstep=True, wait_timeout_s=0.5, log=lambda s: None)
    loop.hooks[node.name] = (shell.pre_step, None)
    loop.lc.subscribe(MAVLINK_TX, lambda channel, data: shell.transmit(data)).set_queue_capacity(1000)
    return shell


class FullStack(ClosedLoop):
    """``FullStack("indoor")``: the run ``cabletow sim indoor`` makes, in one process.

    scenario: a scenario name or a built :class:`~cabletow.sim.scenarios.Scenario`.
    node_params: node name -> its params dict (``dataclasses.asdict`` form; missing: defaults).
    The run of a ``cabletow sim`` command line with ``--set``: its validated
    :class:`~cabletow.launcher.settings.RunConfig` ``cfg`` gives both,
    ``FullStack(S.apply_overrides(S.scenario(cfg.scenario), cfg.scenario_sets),
    {n: json.loads(p) for n, p in cfg.node_params.items()})``.
    """

    def __init__(self, scenario: str | S.Scenario = "indoor", node_params: Mapping[str, dict] | None = None,
                 record: str | None = None, keep: Iterable[str] = ()):
        sc = S.scenario(scenario) if isinstance(scenario, str) else scenario
        node_params = node_params or {}
        built = [nodes.build(name, node_params.get(name)) for name in ORDER]
        self.nodes = {n.name: n for n in built}
        self.conn = MavlinkConnection("127.0.0.1", 0)
        super().__init__(sc, built, keep=keep, record=record, px4_remote=self.conn.local_address)
        self.shell = attach_mavlink(self, self.nodes["px4_link"], self.conn)

    def close(self) -> None:
        super().close()
        self.conn.close()
