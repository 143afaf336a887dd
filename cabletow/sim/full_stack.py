"""Both robots' seven nodes and the sim plant in one process: the whole system, deterministic.

The same nodes, parameters and input selection as ``cabletow sim`` (which runs them as separate
processes over LCM); here they step synchronously on ``memq://`` (:class:`ClosedLoop`) with
px4_link's MAVLink on real loopback UDP to the plant's PX4 emulator (private ports). Used by the
integration tests, the studies and anything that needs a quick full run.
"""

from __future__ import annotations

import json
from typing import Iterable

from cabletow import nodes
from cabletow.quadrotor.px4_link import MavlinkConnection
from cabletow.sim import scenarios as S
from cabletow.sim.closed_loop import ClosedLoop

ORDER = ("quadruped_estimator", "quadruped_observer", "quadruped_mpc", "quadruped_wbc",
         "px4_link", "quadrotor_observer", "quadrotor_mpc")
"""Step order within a tick: each node sees what the ones before it published at that tick
(as lockstep's input waits arrange between processes)."""


class FullStack(ClosedLoop):
    """``FullStack("payload", sets=["observer.enabled=false"])``: the run ``cabletow sim payload
    --set observer.enabled=false`` makes, in one process (same routing of ``--set`` keys to the
    scenario and to node parameters)."""

    def __init__(self, scenario: str = "indoor", sets: Iterable[str] = (), record: str | None = None,
                 keep: Iterable[str] = (), duration_s: float | None = None):
        from cabletow.launcher.settings import build_config
        from processes.px4_link import MavlinkShell  # the px4_link process's own MAVLink shell

        cfg = build_config(scenario, duration_s=duration_s, log_path=record or "unused.mcap", sets=tuple(sets))
        sc = S.apply_overrides(S.scenario(scenario), cfg.scenario_sets) if cfg.scenario_sets else S.scenario(scenario)
        built = [nodes.build(name, json.loads(cfg.node_params[name])) if name in cfg.node_params
                 else nodes.build(name) for name in ORDER]
        self.nodes = {n.name: n for n in built}
        self.conn = MavlinkConnection("127.0.0.1", 0)
        self.shell = MavlinkShell(self.nodes["px4_link"], self.conn, lockstep=True, wait_timeout_s=0.5,
                                  log=lambda s: None)
        super().__init__(sc, built, hooks={"px4_link": (self.shell.pre_step, self.shell.post_step)},
                         keep=keep, record=record, px4_remote=self.conn.local_address)

    def close(self) -> None:
        super().close()
        self.conn.close()
