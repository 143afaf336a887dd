"""Run one node as an OS process: the options every node process takes, ``--set`` parsing
and checking, and the plain LCM process. The node is handed in as its factory (a params dict
-> the node); finding it by name is :mod:`cabletow.nodes`' job (``cabletow run NAME``,
``python -m cabletow.nodes NAME``, the systemd units)."""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import os
from typing import Any, Callable

from cabletow.runtime.node import Node, check_bounds, param_paths, replace_dotted
from cabletow.runtime.runner import LcmRunner, lcm_url

Factory = Callable[[dict[str, Any] | None], Node]
"""Builds a node from a params dict (``dataclasses.asdict`` of its params; None: defaults)."""


def parse_set(pairs: list[str]) -> dict[str, str]:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = value.strip()
    return out


def _coerce(current, text: str):
    if isinstance(current, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"not a boolean: {text!r}")
    if isinstance(current, int):
        return int(text)
    if isinstance(current, float):
        return float(text)
    if isinstance(current, tuple):
        return tuple(float(x) for x in text.split(","))
    return text


class ParamError(ValueError):
    """A ``--set`` a node's parameters reject: unknown key (``near``: the nearest valid ones),
    unparsable value, or a value outside the field's declared bounds."""

    def __init__(self, message: str, key: str = "", near: tuple[str, ...] = ()):
        super().__init__(message)
        self.key, self.near = key, near


def apply_sets(params, sets: dict[str, str]):
    """``params`` with each dotted ``key=text`` of ``sets`` applied; :class:`ParamError` if not."""
    for key, text in sets.items():
        obj = params
        for part in key.split("."):
            if not dataclasses.is_dataclass(obj) or not hasattr(obj, part):
                paths = param_paths(params)
                near = difflib.get_close_matches(key, paths, n=3, cutoff=0.5) or \
                    [p for p in paths if p.rsplit(".", 1)[-1] == key.rsplit(".", 1)[-1]]
                hint = f"; did you mean {', '.join(near)}?" if near else f"; valid: {', '.join(paths)}"
                raise ParamError(f"unknown parameter {key!r}{hint}", key, tuple(near))
            obj = getattr(obj, part)
        try:
            params = replace_dotted(params, key, _coerce(obj, text))
        except (TypeError, ValueError) as exc:
            raise ParamError(f"{key} = {text}: {exc}") from None
        try:
            check_bounds(params, key)
        except ValueError as exc:
            raise ParamError(str(exc)) from None
    return params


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
        node = factory(dataclasses.asdict(apply_sets(node.params, sets)))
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
