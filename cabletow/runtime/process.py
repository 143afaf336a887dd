"""Run one node as an OS process: the options every node process takes, ``--set`` parsing
and checking, and the plain LCM process. The node is handed in as its factory (a params dict
-> the node); finding it by name is :mod:`cabletow.nodes`' job (``cabletow run NAME``,
``python -m cabletow.nodes NAME``, the systemd units)."""

from __future__ import annotations

import argparse
import json
import os
from typing import Any, Callable

from cabletow import params
from cabletow.params import ParamError, apply_sets
from cabletow.runtime.node import Node
from cabletow.runtime.runner import LcmRunner, lcm_url

Factory = Callable[[dict[str, Any] | None], Node]
"""Builds a node from a params dict (``dataclasses.asdict`` of its params; None: defaults)."""


def parse_set(pairs: list[str]) -> dict[str, str]:
    """``--set`` pairs as a dict (SystemExit naming a pair without ``=``)."""
    try:
        return params.parse_pairs(pairs)
    except params.ParamError as exc:
        raise SystemExit(str(exc)) from None


def address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` of a process's UDP endpoint (``--bind``, ``--peer``, ``--robot``)."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def node_parser(name: str, description: str | None = None) -> argparse.ArgumentParser:
    """The options every node process takes (a process with its own link adds to them)."""
    ap = argparse.ArgumentParser(prog=f"cabletow run {name}", description=description or f"Run the {name} node over LCM.")
    ap.add_argument("--lcm-url", default=lcm_url(), help="LCM provider URL")
    ap.add_argument("--clock", choices=["sim", "host"], default=os.environ.get("CABLETOW_CLOCK", "sim"),
                    help="step on SIM_CLOCK ticks (simulation) or the host monotonic clock (robot)")
    ap.add_argument("--no-lockstep", action="store_true", help="do not wait for inputs each tick")
    ap.add_argument("--params-json", default=None, help="node parameters as JSON (from a log)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    return ap


def build_node(factory: Factory, params_json: str | None, sets: dict[str, str]) -> Node:
    """The node from ``--params-json`` and ``--set`` overrides (:class:`ParamError` if rejected)."""
    node = factory(json.loads(params_json) if params_json else None)
    if sets:
        node = factory(params.to_dict(apply_sets(node.params, sets)))
    return node


def main(factory: Factory, name: str, argv: list[str] | None = None) -> int:
    """Node ``name`` (built by ``factory``) over LCM, until SIGINT/SIGTERM."""
    args = node_parser(name).parse_args(argv)
    try:
        node = build_node(factory, args.params_json, parse_set(args.sets))
    except ParamError as exc:
        raise SystemExit(f"cabletow run {name}: {exc}") from None
    runner = LcmRunner(node, args.lcm_url, clock=args.clock, lockstep=not args.no_lockstep)
    runner.install_signal_handlers()
    runner.run()
    return 0
