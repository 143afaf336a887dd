"""The registry of every node: name -> factory building it from a params dict.

``cabletow run``, replay (which rebuilds nodes from the parameters stored in a log) and the
registry smoke test all go through :data:`REGISTRY`; this is the one place a node is found by
its name (the runtime below is handed the node or its factory).

Test fixtures are not in the product: a test suite registers its own nodes by naming their
modules in ``$CABLETOW_EXTRA_NODES`` (imported when this package loads, in every process the
tests start) with ``fixture=True`` entries, which no listing offers to users.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import os
from typing import Any, Callable

from cabletow import params
from cabletow.runtime.node import Node

EXTRA_NODES_ENV = "CABLETOW_EXTRA_NODES"
"""Comma-separated modules that register more nodes (test fixtures) when this package loads."""


@dataclasses.dataclass(frozen=True)
class NodeEntry:
    module: str
    node_class: str
    params_class: str
    fixture: bool = False
    """A test fixture (the toy pipeline of the runtime tests): runnable, never listed to users."""
    side: str = ""
    """A fixture's robot computer under ``--split`` (the product's sides are the tuples below)."""

    def params_type(self) -> type:
        """The node's parameter group."""
        return getattr(importlib.import_module(self.module), self.params_class)

    def build(self, values: dict[str, Any] | None = None) -> Node:
        """The node with its parameters from ``values`` (:func:`cabletow.params.to_dict` form;
        missing keys: defaults)."""
        p = params.from_dict(self.params_type(), values or {})
        return getattr(importlib.import_module(self.module), self.node_class)(p)


REGISTRY: dict[str, NodeEntry] = {
    # The seven control processes of the two robots (DESIGN.md, issues 4 and 5).
    "quadruped_estimator": NodeEntry("cabletow.nodes.quadruped_estimator", "QuadrupedEstimatorNode",
                                     "QuadrupedEstimatorNodeParams"),
    "quadruped_observer": NodeEntry("cabletow.nodes.quadruped_observer", "QuadrupedObserverNode",
                                    "QuadrupedObserverNodeParams"),
    "quadruped_mpc": NodeEntry("cabletow.nodes.quadruped_mpc", "QuadrupedMpcNode", "QuadrupedMpcNodeParams"),
    "quadruped_wbc": NodeEntry("cabletow.nodes.quadruped_wbc", "QuadrupedWbcNode", "QuadrupedWbcNodeParams"),
    "quadrotor_observer": NodeEntry("cabletow.nodes.quadrotor_observer", "QuadrotorObserverNode",
                                    "QuadrotorObserverNodeParams"),
    "quadrotor_mpc": NodeEntry("cabletow.nodes.quadrotor_mpc", "QuadrotorMpcNode", "QuadrotorMpcNodeParams"),
    "px4_link": NodeEntry("cabletow.nodes.px4_link", "Px4LinkNode", "Px4LinkNodeParams"),
    # The A1's own low-level protocol (``quadruped.interface=unitree_udp``; on the robot always).
    "unitree_link": NodeEntry("cabletow.nodes.unitree_link", "UnitreeLinkNode", "UnitreeLinkNodeParams"),
    # Each computer's end of the robot-to-robot link (DESIGN.md "Between the robots").
    "quadruped_link": NodeEntry("cabletow.nodes.robot_link", "RobotLinkNode", "QuadrupedLinkParams"),
    "quadrotor_link": NodeEntry("cabletow.nodes.robot_link", "RobotLinkNode", "QuadrotorLinkParams"),
}

QUADRUPED_PROCESSES = ("quadruped_estimator", "quadruped_observer", "quadruped_mpc", "quadruped_wbc")
"""The quadruped computer's control processes (the recorder runs beside them)."""
QUADROTOR_PROCESSES = ("quadrotor_observer", "quadrotor_mpc", "px4_link")
"""The quadrotor computer's control processes (the recorder runs beside them)."""
CONTROL_PROCESSES = QUADRUPED_PROCESSES + QUADROTOR_PROCESSES
INTERFACE_PROCESSES = {"unitree_udp": "unitree_link"}
"""``quadruped.interface`` -> the process between the WBC and the A1's motors (none for "lcm",
where the sim plant reads LOW_CMD itself)."""
LINK_PROCESSES = {"quadruped": "quadruped_link", "quadrotor": "quadrotor_link"}
"""Each computer's robot link (started on the robots, and by ``sim --split``)."""


def product_nodes() -> list[str]:
    """The registered nodes a user runs (test fixtures left out)."""
    return [n for n, e in REGISTRY.items() if not e.fixture]


def build(name: str, params: dict[str, Any] | None = None) -> Node:
    if name not in REGISTRY:
        raise KeyError(f"unknown node {name!r}; known: {', '.join(sorted(REGISTRY))}")
    return REGISTRY[name].build(params)


def register(name: str, entry: NodeEntry) -> None:
    REGISTRY[name] = entry


Factory = Callable[[dict[str, Any] | None], Node]


def factory(name: str) -> Factory:
    """The function building node ``name`` from a params dict (KeyError if unknown)."""
    if name not in REGISTRY:
        raise KeyError(f"unknown node {name!r}; known: {', '.join(sorted(product_nodes()))}")
    return functools.partial(build, name)


def build_node(name: str, params_json: str | None, sets: dict[str, str]) -> Node:
    """Node ``name`` from ``--params-json`` and ``--set`` overrides (:class:`ParamError` if rejected)."""
    from cabletow.runtime import process  # the LCM runner, only where a process is made
    return process.build_node(factory(name), params_json, sets)


def run(name: str, argv: list[str] | None = None) -> int:
    """Run node ``name`` over LCM as this OS process (``cabletow run NAME``; ``python -m cabletow.nodes NAME``)."""
    from cabletow.runtime import process
    return process.main(factory(name), name, argv)


for _module in filter(None, (m.strip() for m in os.environ.get(EXTRA_NODES_ENV, "").split(","))):
    importlib.import_module(_module)
