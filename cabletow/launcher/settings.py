"""A run's configuration: what ``cabletow sim`` was asked to do, validated, routed, serialisable.

:func:`build_config` turns the command line (scenario, ``--set``, ``--fault``, ``--seed``, the
process list) into one frozen :class:`RunConfig` or raises :class:`ConfigError` with a message
for the user. It is built once, outside the network namespace, and handed to the launcher
core as JSON (:meth:`RunConfig.to_json` / :func:`from_json`).

Routing of ``--set KEY=VALUE`` (first rule that applies):

1. ``link.delay_ms``, ``link.jitter_ms``, ``link.loss``, ``link.backend`` — the emulated Wi-Fi
   link of ``--split`` (:class:`LinkSettings`).
2. A key the scenario knows (``payload.mass``, ``goal.x``, ``observer.enabled``, …,
   :func:`cabletow.sim.scenarios.override_keys`) — the sim plant's scenario; if the key is also
   in :data:`SCENARIO_TO_NODE_PARAMS`, the matching parameter of each launched node as well.
3. ``NODE.PARAM`` with NODE a registered node (``quadruped_mpc.horizon_n=12``) — ``--set
   PARAM=VALUE`` of that node's process.
Anything else is an error naming the forms.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import json
import math
import sys
from dataclasses import dataclass, field
from typing import Any

from cabletow import nodes
from cabletow.runtime import faults as F

DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
"""Bus of a single-namespace run (traffic stays on loopback)."""
SPLIT_LCM_URL = "udpm://239.255.76.67:7667?ttl=1"
"""Bus of a ``--split`` run: ttl=1 so multicast leaves each namespace onto the link."""

SCENARIO_TO_NODE_PARAMS: dict[str, tuple[tuple[str, tuple[str, ...]], ...]] = {
    # scenario key -> ((node, candidate parameter paths, first existing one wins), ...)
    "observer.enabled": (("quadruped_observer", ("enabled", "observer.enabled")),
                         ("quadrotor_observer", ("enabled", "observer.enabled"))),
    "observer.epsilon": (("quadruped_observer", ("epsilon", "observer.epsilon")),
                         ("quadrotor_observer", ("epsilon", "observer.epsilon"))),
}
"""Scenario-level keys that are also node parameters (the one table of such mappings)."""



class ConfigError(ValueError):
    """A bad command line: the message is for the user (``cabletow sim`` exits 2)."""


@dataclass(frozen=True)
class LinkSettings:
    """The emulated Wi-Fi link between the two robots' namespaces (``--split``)."""

    delay_ms: float = 5.0
    """One-way delay [ms]."""
    jitter_ms: float = 2.0
    """Delay jitter: uniform in [delay - jitter, delay + jitter] [ms]."""
    loss: float = 0.01
    """Fraction of datagrams lost [-]."""
    backend: str = "auto"
    """"netem" (kernel tc netem), "relay" (user-space relay) or "auto" (netem if the kernel has it)."""


@dataclass(frozen=True)
class RunConfig:
    scenario: str
    duration_s: float
    lockstep: bool
    seed: int
    log_path: str
    summary_path: str
    processes: tuple[str, ...]
    """Control processes to launch (the sim plant and the recorder always run)."""
    sides: dict[str, str] = field(default_factory=dict)
    """process -> "quadruped" | "quadrotor" (which robot computer it runs on)."""
    scenario_sets: dict[str, str] = field(default_factory=dict)
    """Flat scenario overrides for the sim plant (``--set`` keys, plus ``seed``)."""
    scenario_dict: dict[str, Any] = field(default_factory=dict)
    """:func:`cabletow.sim.scenarios.to_dict` of the final scenario (for the log)."""
    node_sets: dict[str, dict[str, str]] = field(default_factory=dict)
    """process -> {param path: value} passed as ``--set`` to that process."""
    node_params: dict[str, str] = field(default_factory=dict)
    """process -> JSON of its params dataclass after the overrides (``cabletow.params``)."""
    faults: tuple[str, ...] = ()
    split: bool = False
    link: LinkSettings = field(default_factory=LinkSettings)
    viewer: bool = False
    lcm_url: str = DEFAULT_LCM_URL
    user_sets: tuple[str, ...] = ()
    """The ``--set`` pairs as given (for the log)."""
    warnings: tuple[str, ...] = ()

    def parsed_faults(self) -> list[F.Fault]:
        return [F.parse(s) for s in self.faults]

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self))


def from_json(text: str) -> RunConfig:
    d = json.loads(text)
    d["link"] = LinkSettings(**d["link"])
    for key in ("processes", "faults", "user_sets", "warnings"):
        d[key] = tuple(d[key])
    return RunConfig(**d)


# ------------------------------------------------------------------------------- sides
SIDES: dict[str, str] = {
    **{p: "quadruped" for p in nodes.QUADRUPED_PROCESSES},
    **{p: "quadrotor" for p in nodes.QUADROTOR_PROCESSES},
    **{p: "quadruped" for p in nodes.INTERFACE_PROCESSES.values()},
    **{p: e.side for p, e in nodes.REGISTRY.items() if e.fixture and e.side},  # a test suite's own nodes
}
"""Which robot computer a process runs on (``--split``); ``--processes NAME@SIDE`` overrides."""
ROBOTS = ("quadruped", "quadrotor")


def parse_processes(text: str | None) -> tuple[tuple[str, ...], dict[str, str]]:
    """``a,b@quadrotor,c`` -> (names, sides). Default: the seven control processes."""
    if not text:
        names = list(nodes.CONTROL_PROCESSES)
        return tuple(names), {n: SIDES[n] for n in names}
    names, sides = [], {}
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        name, _, side = item.partition("@")
        if name not in nodes.REGISTRY:
            raise ConfigError(f"--processes: unknown process {name!r}; known: {', '.join(sorted(nodes.REGISTRY))}")
        side = side or SIDES.get(name, "")
        if side and side not in ROBOTS:
            raise ConfigError(f"--processes: side of {name!r} must be one of {ROBOTS}, got {side!r}")
        if name in names:
            raise ConfigError(f"--processes: {name!r} given twice")
        names.append(name)
        sides[name] = side
    if not names:
        raise ConfigError("--processes: empty list")
    return tuple(names), sides


# ------------------------------------------------------------------------------- params
def params_class(name: str) -> type:
    entry = nodes.REGISTRY[name]
    try:
        mod = importlib.import_module(entry.module)
    except ModuleNotFoundError as exc:
        raise ConfigError(f"process {name!r}: its node module {entry.module} is not available ({exc})") from None
    return getattr(mod, entry.params_class)


def has_param(cls: type, path: str) -> bool:
    obj: Any = cls
    for part in path.split("."):
        if not dataclasses.is_dataclass(obj):
            return False
        fields = {f.name: f for f in dataclasses.fields(obj)}
        if part not in fields:
            return False
        f = fields[part]
        if f.default is not dataclasses.MISSING:
            obj = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            obj = f.default_factory()  # type: ignore[misc]
        else:
            obj = None
    return True


def node_params_json(name: str, sets: dict[str, str]) -> str:
    """JSON of ``name``'s params after ``sets`` (what replay rebuilds the node from)."""
    from cabletow.runtime.process import ParamError, apply_sets
    cls = params_class(name)
    try:
        params = apply_sets(cls(), sets)
    except ParamError as exc:
        if exc.key:  # an unknown key: name it and its nearest valid ones by their full path
            near = f"; did you mean {', '.join(f'{name}.{n}' for n in exc.near)}?" if exc.near else ""
            raise ConfigError(f"unknown --set key '{name}.{exc.key}'{near}") from None
        raise ConfigError(f"--set {name}.{exc}") from None
    return json.dumps(dataclasses.asdict(params), default=_json_default)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    return str(obj)


# ------------------------------------------------------------------------------- build
def parse_pairs(pairs: list[str] | tuple[str, ...]) -> dict[str, str]:
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = value.strip()
    return out


def _link_settings(sets: dict[str, str]) -> LinkSettings:
    link = LinkSettings()
    kw: dict[str, Any] = {}
    for key, value in sets.items():
        name = key.split(".", 1)[1]
        if name not in {f.name for f in dataclasses.fields(LinkSettings)}:
            raise ConfigError(f"unknown link key {key!r}; valid: link.delay_ms, link.jitter_ms, link.loss, link.backend")
        if name == "backend":
            if value not in ("auto", "netem", "relay"):
                raise ConfigError(f"link.backend must be auto, netem or relay, got {value!r}")
            kw[name] = value
            continue
        try:
            x = float(value)
        except ValueError:
            raise ConfigError(f"{key}: not a number: {value!r}") from None
        if not math.isfinite(x) or x < 0 or (name == "loss" and x > 1):
            raise ConfigError(f"{key}: out of range: {value!r}")
        kw[name] = x
    link = dataclasses.replace(link, **kw)
    if link.jitter_ms > link.delay_ms:
        raise ConfigError(f"link.jitter_ms ({link.jitter_ms:g}) must not exceed link.delay_ms ({link.delay_ms:g})")
    return link


def _with_links(names: tuple[str, ...], sides: dict[str, str]) -> tuple[tuple[str, ...], dict[str, str], str]:
    """The process list of a ``--split`` run with each robot's link added, and the channels the
    links carry besides the exchange table: a test fixture's outputs (the product's crossing is
    the table)."""
    names, sides = tuple(names), dict(sides)
    extra = sorted({c for n in names if nodes.REGISTRY.get(n) is not None and nodes.REGISTRY[n].fixture
                    for c in _class_outputs(n)})
    for side, link in nodes.LINK_PROCESSES.items():
        if link not in names:
            names += (link,)
        sides[link] = side
    return names, sides, ",".join(extra)


def _with_interface(names: tuple[str, ...], sides: dict[str, str],
                    interface: str) -> tuple[tuple[str, ...], dict[str, str]]:
    """The process list with the one between the WBC and the A1's motors added (unitree_link for
    ``quadruped.interface=unitree_udp``), when the WBC runs."""
    process = nodes.INTERFACE_PROCESSES.get(interface.strip())
    if process is None or "quadruped_wbc" not in names or process in names:
        return tuple(names), sides
    return tuple(names) + (process,), {**sides, process: SIDES[process]}


def _class_outputs(name: str) -> tuple[str, ...]:
    entry = nodes.REGISTRY[name]
    return tuple(getattr(getattr(importlib.import_module(entry.module), entry.node_class), "outputs", ()) or ())


def build_config(scenario: str = "indoor", *, duration_s: float | None = None, lockstep: bool = True,
                 log_path: str, summary_path: str | None = None, sets: list[str] | tuple[str, ...] = (),
                 faults: list[str] | tuple[str, ...] = (), split: bool = False, viewer: bool = False,
                 seed: int | None = None, processes: str | None = None) -> RunConfig:
    """Validate and route a ``cabletow sim`` command line (see the module docstring)."""
    from cabletow.sim import scenarios as S
    if scenario not in S.SCENARIO_NAMES:
        raise ConfigError(f"unknown scenario {scenario!r}; valid: {', '.join(S.SCENARIO_NAMES)}")
    names, sides = parse_processes(processes)
    link_extra = ""
    if split:
        for n in names:
            if not sides.get(n):
                raise ConfigError(f"--split: no robot side for {n!r}; give it as {n}@quadruped or {n}@quadrotor")
        names, sides, link_extra = _with_links(names, sides)
    warnings: list[str] = []
    pairs = parse_pairs(sets)
    names, sides = _with_interface(names, sides, pairs.get("quadruped.interface", "lcm"))

    # faults: all parsed before anything starts
    parsed: list[F.Fault] = []
    for spec in faults:
        try:
            parsed.append(F.parse(spec))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    for f in parsed:
        if f.kind in ("kill", "stop") and f.target not in names:
            raise ConfigError(f"fault {f.spec!r}: {f.target!r} is not a launched process "
                              f"(launched: {', '.join(names)})")

    link_sets = {k: v for k, v in pairs.items() if k.startswith("link.")}
    link = _link_settings(link_sets)
    if link_sets and not split:
        warnings.append("link.* settings only apply with --split")

    sc = S.scenario(scenario)
    scenario_keys = set(S.override_keys(sc))
    scenario_sets: dict[str, str] = {}
    node_sets: dict[str, dict[str, str]] = {n: {} for n in names}
    if link_extra:
        for link_process in nodes.LINK_PROCESSES.values():
            node_sets[link_process]["extra_channels"] = link_extra
    for key, value in pairs.items():
        if key.startswith("link."):
            continue
        if key in scenario_keys:
            scenario_sets[key] = value
            for node, candidates in SCENARIO_TO_NODE_PARAMS.get(key, ()):
                if node not in names:
                    continue
                cls = params_class(node)
                path = next((c for c in candidates if has_param(cls, c)), None)
                if path is None:
                    warnings.append(f"{key}: {node} has none of the parameters {candidates}; "
                                    "only the scenario gets it")
                else:
                    node_sets[node][path] = value
            continue
        node, dot, rest = key.partition(".")
        if dot and node in nodes.REGISTRY:
            if node not in names:
                warnings.append(f"--set {key}: {node} is not launched; ignored")
                continue
            node_sets[node][rest] = value
            continue
        near = difflib.get_close_matches(key, valid_keys(sc, names), n=3, cutoff=0.6)
        raise ConfigError(f"unknown --set key {key!r}" + (f"; did you mean {', '.join(near)}?" if near else "")
                          + " (keys: a scenario key such as payload.mass, NODE.PARAM such as "
                          "quadruped_mpc.mpc.horizon_n, or link.delay_ms/jitter_ms/loss/backend; "
                          "`cabletow sim --help` names them)")
    if seed is not None:
        scenario_sets["seed"] = str(int(seed))
    try:
        sc = S.apply_overrides(sc, scenario_sets)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    final_seed = int(sc.seed)
    duration = float(duration_s) if duration_s is not None else float(sc.duration_s)
    if not duration > 0:
        raise ConfigError(f"--duration must be positive, got {duration:g}")

    for f in parsed:
        if f.kind in F.WIFI_KINDS:
            from cabletow.robot_link.exchange import EXCHANGE
            if not split:
                raise ConfigError(f"fault {f.spec!r} acts on the Wi-Fi between the robots: it needs --split")
            exchanged = [e.channel for e in EXCHANGE]
            if f.target not in exchanged:
                raise ConfigError(f"fault {f.spec!r}: {f.target} does not cross the robot link; "
                                  f"it carries {', '.join(exchanged)}")

    node_params = {n: node_params_json(n, node_sets[n]) for n in names}
    return RunConfig(
        scenario=scenario, duration_s=duration, lockstep=lockstep, seed=final_seed,
        log_path=log_path, summary_path=summary_path or f"{log_path}.summary.json",
        processes=names, sides=sides, scenario_sets=scenario_sets, scenario_dict=S.to_dict(sc),
        node_sets={n: s for n, s in node_sets.items() if s}, node_params=node_params,
        faults=tuple(f.spec for f in parsed), split=split, link=link, viewer=viewer,
        lcm_url=SPLIT_LCM_URL if split else DEFAULT_LCM_URL, user_sets=tuple(sets),
        warnings=tuple(warnings))


def preflight(cfg: RunConfig) -> None:
    """Build what the run will build, in this process, before anything starts: every control
    process's node from its parameters, and the sim plant's world from the scenario. A value
    they reject is a :class:`ConfigError` naming it, not a process that dies after launch."""
    from cabletow.sim import scenarios as S
    from cabletow.sim.plant import Plant
    for name in cfg.processes:
        try:
            nodes.build(name, json.loads(cfg.node_params[name]))
        except Exception as exc:  # noqa: BLE001 - whatever the constructor rejects
            sets = ", ".join(f"{name}.{k}={v}" for k, v in cfg.node_sets.get(name, {}).items())
            raise ConfigError(f"{name} cannot start with {sets or 'its default parameters'}: "
                              f"{type(exc).__name__}: {exc}") from None
    sc = S.apply_overrides(S.scenario(cfg.scenario), cfg.scenario_sets)
    try:
        Plant(S.plant_params(sc), seed=cfg.seed)
    except Exception as exc:  # noqa: BLE001 - MuJoCo's compiler names the element
        sets = ", ".join(f"{k}={v}" for k, v in cfg.scenario_sets.items() if k != "seed")
        raise ConfigError(f"the sim plant rejects scenario {cfg.scenario!r}"
                          f"{' with ' + sets if sets else ''}: {' '.join(str(exc).split())}") from None


def valid_keys(sc: Any = None, processes: tuple[str, ...] | None = None) -> list[str]:
    """Every ``--set`` key of a run: the scenario's, every parameter of each product node by its
    full path (``quadruped_mpc.mpc.horizon_n``), and the link's; test fixtures are not listed."""
    from cabletow.runtime.node import param_paths
    from cabletow.sim import scenarios as S
    keys = list(S.override_keys(sc))
    for name in processes or nodes.product_nodes():
        if name in nodes.product_nodes():
            keys += [f"{name}.{p}" for p in param_paths(params_class(name)())]
    keys += [f"link.{f.name}" for f in dataclasses.fields(LinkSettings)]
    return keys


def warn(text: str) -> None:
    print(f"cabletow sim: warning: {text}", file=sys.stderr, flush=True)
