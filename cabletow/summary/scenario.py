"""The run's configuration as its log records it: the run record, the scenario (rebuilt from
the ``cabletow.scenario`` metadata, else the named scenario's defaults), the obstacles it placed
and the quadrotor's true mass. Metadata values are strings; this module parses them back."""

from __future__ import annotations

import ast
import json
import math
from typing import Any

from cabletow import params
from cabletow.summary.values import finite

PARAMS_METADATA = "cabletow.params"
RUN_METADATA = "cabletow.run"
SCENARIO_METADATA = "cabletow.scenario"


def parse_bool(text: Any, default: bool | None = None) -> bool | None:
    """A flag as a log's metadata holds it (a bool, or its text); ``default`` if absent or not
    a flag ("" reads as false)."""
    if isinstance(text, bool):
        return text
    if text is None:
        return default
    if str(text).strip() == "":
        return False
    try:
        return params.parse_bool(str(text))
    except ValueError:
        return default


def run_node_params(metadata: dict[str, dict[str, str]], node: str) -> dict[str, Any] | None:
    """``node``'s parameters as the run had them (the log's cabletow.params, the launcher's
    checked groups), or None when the log does not record them."""
    params = json_or_text((metadata.get(PARAMS_METADATA) or {}).get(node, ""))
    return params if isinstance(params, dict) else None


def json_or_text(text: str) -> Any:
    """JSON value of ``text``; else a Python literal (a dict or list stringified with ``str``
    by the writer); else the text itself."""
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        pass
    if isinstance(text, str) and text[:1] in "[{(":
        try:
            return ast.literal_eval(text)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            pass
    return text


def _unflatten(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            nxt = node.get(p)
            if not isinstance(nxt, dict):
                nxt = {}
                node[p] = nxt
            node = nxt
        node[parts[-1]] = value
    return out


def run_record(meta: dict[str, dict[str, str]]) -> dict[str, Any]:
    """The ``cabletow.run`` record: scenario name, duration, seed, lockstep, interrupted, faults."""
    rec = meta.get(RUN_METADATA, {})
    run: dict[str, Any] = {
        "scenario": rec.get("scenario") or None,
        "duration_s": finite(rec.get("duration_s")),
        "seed": None,
        "lockstep": parse_bool(rec.get("lockstep"), None),
        "interrupted": parse_bool(rec.get("interrupted"), False),
        "faults": [],
        "present": RUN_METADATA in meta,
    }
    try:
        run["seed"] = int(rec["seed"]) if rec.get("seed") not in (None, "") else None
    except ValueError:
        run["seed"] = None
    faults = json_or_text(rec.get("faults", "[]"))
    if isinstance(faults, str):
        faults = [s for s in faults.split(",") if s.strip()]
    run["faults"] = [str(s) for s in faults] if isinstance(faults, list) else []
    return run


def scenario_from_metadata(record: dict[str, str] | None) -> dict[str, Any] | None:
    """The scenario dict (``scenarios.to_dict`` form) from a ``cabletow.scenario`` record.

    Accepts the encodings a string-valued MCAP metadata record can carry: one key holding the
    whole JSON object, one key per top-level field with JSON values, or flattened dotted keys.
    """
    if not record:
        return None
    if len(record) == 1:
        only = json_or_text(next(iter(record.values())))
        if isinstance(only, dict):
            return only
    values = {k: json_or_text(v) for k, v in record.items()}
    return _unflatten(values) if any("." in k for k in values) else values


def scenario_defaults(name: str | None) -> dict[str, Any] | None:
    """The named scenario's dict as the code defines it now (for a log without the record)."""
    if not name:
        return None
    try:
        from cabletow.sim import scenarios as S
        return S.to_dict(S.scenario(name))
    except Exception:  # noqa: BLE001 - unknown name, or the sim stack missing
        return None


def obstacles_from_scenario(sc: dict[str, Any] | None) -> list[dict[str, Any]]:
    """True obstacles as boxes standing on the floor: {"center": [x, y], "size": [sx, sy, sz]}.

    Reads the scenario's ``obstacle`` (the wall: enabled, x, y, size) and, if present, a list
    ``obstacles`` of dicts with x, y (or center) and size.
    """
    out: list[dict[str, Any]] = []
    if not isinstance(sc, dict):
        return out

    def add(o: dict[str, Any]) -> None:
        try:
            if "center" in o:
                cx, cy = float(o["center"][0]), float(o["center"][1])
            else:
                cx, cy = float(o["x"]), float(o["y"])
            size = [float(s) for s in o.get("size", (0.2, 1.0, 2.0))]
            if len(size) == 2:
                size.append(math.inf)
            out.append({"center": [cx, cy], "size": size[:3]})
        except (KeyError, TypeError, ValueError, IndexError):
            pass

    ob = sc.get("obstacle")
    if isinstance(ob, dict) and parse_bool(ob.get("enabled"), False):
        add(ob)
    for o in sc.get("obstacles") or []:
        if isinstance(o, dict) and parse_bool(o.get("enabled", True), True):
            add(o)
    return out


def _find_mass(obj: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], float]]:
    found = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == "mass_kg" and finite(v) is not None:
                found.append((path + (k,), float(v)))
            else:
                found.extend(_find_mass(v, path + (str(k),)))
    return found


def quadrotor_mass(params: dict[str, str] | None) -> tuple[float, str]:
    """The quadrotor's mass [kg] and where it came from: the sim plant's params (the true
    mass), else a quadrotor node's model, else :class:`QuadrotorModel`'s default."""
    parsed = {k: json_or_text(v) for k, v in (params or {}).items()}
    for node in ("sim_plant", "sim"):
        for path, m in _find_mass(parsed.get(node)):
            if "quadrotor" in path:
                return m, f"{PARAMS_METADATA}:{node}." + ".".join(path)
    for node in sorted(parsed):
        if node.startswith("quadrotor") or node.startswith("px4"):
            for path, m in _find_mass(parsed[node]):
                return m, f"{PARAMS_METADATA}:{node}." + ".".join(path)
    from cabletow.models.quadrotor import QuadrotorModel
    return QuadrotorModel().mass_kg, "default:QuadrotorModel.mass_kg"
