"""A run's configuration: what ``cabletow sim`` was asked to do, validated, routed, serialisable.

:func:`build_config` turns the command line (scenario, ``--set``, ``--fault``, ``--seed``, the
process list) into one frozen :class:`RunConfig` or raises :class:`ConfigError` with a message
for the user. It is built once, outside the network namespace, and handed to the launcher
core as JSON (:meth:`RunConfig.to_json` / :func:`from_json`).

Routing of ``--set KEY=VALUE`` (first rule that applies):

1. ``link.delay_ms``, ``link.jitter_ms``, ``link.loss``, ``link.backend`` — the emulated Wi-Fi
   link of ``--split`` (:class:`LinkSettings`).
2. An alias (``observer.epsilon``, ``observer.enabled``, ``cable.quadruped.length``;
   :data:`cabletow.params.aliases.ALIASES`) — each key it stands for, by rules 3 and 4 (a key
   that is no alias stands for itself); a key given explicitly wins over an alias's, whatever
   their order.
3. A key the scenario knows (``payload.mass``, ``goal.x``, …,
   :func:`cabletow.sim.scenarios.override_keys`) — the sim plant's scenario.
4. ``NODE.PATH`` with NODE a registered node (``quadruped_mpc.mpc.horizon_n=12``) — parameter
   PATH of that node, if it is launched.
Anything else is an error naming the forms. Every process is handed its parameters checked and
complete (``--params-json``), exactly as the log records them.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import json
import sys
from dataclasses import dataclass, field
from typing import Any

from cabletow import nodes, params
from cabletow.params import UNITLESS, param, parameters
from cabletow.params.aliases import ALIASES, expand
from cabletow.runtime import faults as F

DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
"""Bus of a single-namespace run (traffic stays on loopback)."""
SPLIT_LCM_URL = "udpm://239.255.76.67:7667?ttl=1"
"""Bus of a ``--split`` run: ttl=1 so multicast leaves each namespace onto the link."""

class ConfigError(ValueError):
    """A bad command line: the message is for the user (``cabletow sim`` exits 2)."""


@parameters
class LinkSettings:
    """The emulated Wi-Fi link between the two robots' namespaces (``--split``)."""

    delay_ms: float = param(5.0, "ms", (0.0, 10_000.0))
    """One-way delay."""
    jitter_ms: float = param(2.0, "ms", (0.0, 10_000.0))
    """Delay jitter: uniform in [delay - jitter, delay + jitter]."""
    loss: float = param(0.01, UNITLESS, (0.0, 1.0))
    """Fraction of datagrams lost."""
    backend: str = param("auto", UNITLESS, choices=("auto", "netem", "relay"))
    """"netem" (kernel tc netem), "relay" (user-space relay) or "auto" (netem if the kernel has it)."""

    def __post_init__(self) -> None:
        if self.jitter_ms > self.delay_ms:
            raise ValueError(f"link.jitter_ms ({self.jitter_ms:g}) must not exceed link.delay_ms ({self.delay_ms:g})")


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
    """process -> {param path: value} the command line set (for messages and the log)."""
    node_params: dict[str, str] = field(default_factory=dict)
    """process -> JSON of its checked parameters after the overrides: what the process is
    started with and what the log records (``cabletow.params``)."""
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
def node_params_json(name: str, sets: dict[str, str]) -> str:
    """JSON of ``name``'s parameters after ``sets`` (what the process starts with and replay
    rebuilds the node from); ConfigError naming a refused key by its full ``NODE.PATH``."""
    try:
        group = params.apply_sets(nodes.REGISTRY[name].params_type()(), sets)
    except params.ParamError as exc:
        if exc.key:  # an unknown key: name it and its nearest valid ones by their full path
            near = f"; did you mean {', '.join(f'{name}.{n}' for n in exc.near)}?" if exc.near else ""
            raise ConfigError(f"unknown --set key '{name}.{exc.key}'{near}") from None
        raise ConfigError(f"--set {name}.{exc}") from None
    except ModuleNotFoundError as exc:
        raise ConfigError(f"process {name!r}: its node module is not available ({exc})") from None
    return json.dumps(params.to_dict(group), default=_json_default)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    return str(obj)


# ------------------------------------------------------------------------------- build
def parse_pairs(pairs: list[str] | tuple[str, ...]) -> dict[str, str]:
    try:
        return params.parse_pairs(pairs)
    except params.ParamError as exc:
        raise ConfigError(str(exc)) from None


def _link_settings(sets: dict[str, str]) -> LinkSettings:
    try:
        return params.apply_sets(LinkSettings(), {k.split(".", 1)[1]: v for k, v in sets.items()})
    except params.ParamError as exc:
        raise ConfigError(f"link.{exc}" if not exc.key else
                          f"unknown link key 'link.{exc.key}'; valid: "
                          + ", ".join(f"link.{p}" for p in params.paths(LinkSettings()))) from None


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
    pairs = parse_pairs(sets)
    names, sides, link_extra = _launched(processes, split, pairs.get("quadruped.interface", "lcm"))
    parsed = _parsed_faults(faults, names, split)
    warnings: list[str] = []
    link_sets = {k: v for k, v in pairs.items() if k.startswith("link.")}
    link = _link_settings(link_sets)
    if link_sets and not split:
        warnings.append("link.* settings only apply with --split")
    scenario_sets, node_sets = _route(pairs, S.scenario(scenario), names, warnings)
    if link_extra:
        for link_process in nodes.LINK_PROCESSES.values():
            node_sets[link_process]["extra_channels"] = link_extra
    if seed is not None:
        scenario_sets["seed"] = str(int(seed))
    try:
        sc = S.apply_overrides(S.scenario(scenario), scenario_sets)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    duration = float(duration_s) if duration_s is not None else float(sc.duration_s)
    if not duration > 0:
        raise ConfigError(f"--duration must be positive, got {duration:g}")
    return RunConfig(
        scenario=scenario, duration_s=duration, lockstep=lockstep, seed=int(sc.seed),
        log_path=log_path, summary_path=summary_path or f"{log_path}.summary.json",
        processes=names, sides=sides, scenario_sets=scenario_sets, scenario_dict=S.to_dict(sc),
        node_sets={n: s for n, s in node_sets.items() if s},
        node_params={n: node_params_json(n, node_sets[n]) for n in names},
        faults=tuple(f.spec for f in parsed), split=split, link=link, viewer=viewer,
        lcm_url=SPLIT_LCM_URL if split else DEFAULT_LCM_URL, user_sets=tuple(sets),
        warnings=tuple(warnings))


def _launched(processes: str | None, split: bool,
              interface: str) -> tuple[tuple[str, ...], dict[str, str], str]:
    """The processes to launch, their robot sides, and (``--split``) the extra channels the
    robot links carry."""
    names, sides = parse_processes(processes)
    link_extra = ""
    if split:
        for n in names:
            if not sides.get(n):
                raise ConfigError(f"--split: no robot side for {n!r}; give it as {n}@quadruped or {n}@quadrotor")
        names, sides, link_extra = _with_links(names, sides)
    names, sides = _with_interface(names, sides, interface)
    return names, sides, link_extra


def _parsed_faults(faults: list[str] | tuple[str, ...], names: tuple[str, ...], split: bool) -> list[F.Fault]:
    """Every ``--fault``, parsed and checked against what runs, before anything starts."""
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
        if f.kind in F.WIFI_KINDS:
            from cabletow.robot_link.exchange import EXCHANGE
            if not split:
                raise ConfigError(f"fault {f.spec!r} acts on the Wi-Fi between the robots: it needs --split")
            exchanged = [e.channel for e in EXCHANGE]
            if f.target not in exchanged:
                raise ConfigError(f"fault {f.spec!r}: {f.target} does not cross the robot link; "
                                  f"it carries {', '.join(exchanged)}")
    return parsed


def _route(pairs: dict[str, str], sc: Any, names: tuple[str, ...],
           warnings: list[str]) -> tuple[dict[str, str], dict[str, dict[str, str]]]:
    """(scenario sets, process -> its sets) of the ``--set`` pairs (rules 2-4 of the module
    docstring); ConfigError for a key no rule takes."""
    from cabletow.sim import scenarios as S
    scenario_keys = set(S.override_keys(sc))
    scenario_sets: dict[str, str] = {}
    node_sets: dict[str, dict[str, str]] = {n: {} for n in names}
    # the aliases first (a stable sort keeps the command line's order within each kind), so
    # that a target given explicitly overwrites what an alias set
    ordered = sorted(((k, v) for k, v in pairs.items() if not k.startswith("link.")),
                     key=lambda kv: kv[0] not in ALIASES)
    for key, value in ordered:
        applied = False
        for target in expand(key):
            if target in scenario_keys:  # the sim plant's, which every run starts
                scenario_sets[target] = value
                applied = True
                continue
            node, dot, path = target.partition(".")
            if not dot or node not in nodes.REGISTRY:
                raise _unknown_key(key, sc, names)
            if node in names:
                node_sets[node][path] = value
                applied = True
        if not applied:
            warnings.append(f"--set {key}: {', '.join(t.partition('.')[0] for t in expand(key))} not launched; ignored")
    return scenario_sets, node_sets


def _unknown_key(key: str, sc: Any, names: tuple[str, ...]) -> ConfigError:
    near = difflib.get_close_matches(key, valid_keys(sc, names), n=3, cutoff=0.6)
    return ConfigError(f"unknown --set key {key!r}" + (f"; did you mean {', '.join(near)}?" if near else "")
                       + " (keys: a scenario key such as payload.mass, NODE.PATH such as "
                       "quadruped_mpc.mpc.horizon_n, observer.epsilon / observer.enabled for both "
                       "robots, or link.delay_ms/jitter_ms/loss/backend; `cabletow params` lists them)")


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
    """Every ``--set`` key of a run: the scenario's, the aliases, every parameter of each product
    node by its full path (``quadruped_mpc.mpc.horizon_n``), and the link's; test fixtures are
    not listed."""
    from cabletow.sim import scenarios as S
    keys = list(S.override_keys(sc))
    keys += [a for a in ALIASES if a not in keys]  # cable.quadruped.length is both
    for name in processes or nodes.product_nodes():
        if name in nodes.product_nodes():
            keys += [f"{name}.{p}" for p in params.paths(nodes.REGISTRY[name].params_type()())]
    keys += [f"link.{p}" for p in params.paths(LinkSettings())]
    return keys


def warn(text: str) -> None:
    print(f"cabletow sim: warning: {text}", file=sys.stderr, flush=True)
