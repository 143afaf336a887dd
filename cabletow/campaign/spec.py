"""A campaign spec: which missions to run, what to vary, and what counts as a pass.

The spec is TOML (``campaigns/*.toml``)::

    scenario = "indoor"          # or scenarios = ["indoor", "outdoor"] (runs cycle through them)
    runs = 200                   # with [vary] grids: runs per grid point
    seed = 7                     # draws and the scenarios' noise seeds derive from it
    duration_s = 40.0            # optional: the scenario's own duration otherwise
    [vary]
    "payload.mass" = { uniform = [1.0, 3.0] }
    "wind.speed" = { choice = [0.0, 2.0, 4.0] }
    "cable.quadruped.length" = { normal = [1.0, 0.1] }    # mean, std
    "observer.epsilon" = { grid = [0.02, 0.05, 0.1] }     # every value, runs times each
    [set]                        # optional: fixed overrides for every run
    "goal.x" = 3.0
    [criteria]
    "quadruped.fell" = "== false"
    "payload.final_error_m" = "<= 0.3"

Everything is checked by :func:`load` before anything runs: every ``vary``/``set`` key goes
through the same validation as ``cabletow sim --set`` (at both ends of its range), every
criterion names a summary key and a comparison. A mistake raises :class:`SpecError` naming
the spec's line.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cabletow.verdict import OPERATORS as _OPERATORS
from cabletow.verdict import Criterion

DISTRIBUTIONS = ("uniform", "normal", "choice", "grid")

_CRITERION = re.compile(r"^\s*(<=|>=|==|!=|<|>)\s*(\S+)\s*$")


class SpecError(ValueError):
    """A spec that cannot run: the message names the file, the line and what is wrong."""


@dataclass(frozen=True)
class Variation:
    key: str
    kind: str
    """One of :data:`DISTRIBUTIONS`."""
    values: tuple[Any, ...]
    """uniform: (low, high); normal: (mean, std); choice and grid: the values."""

    def draw(self, rng: np.random.Generator) -> Any:
        if self.kind == "uniform":
            return float(rng.uniform(*self.values))
        if self.kind == "normal":
            return float(rng.normal(*self.values))
        return self.values[int(rng.integers(len(self.values)))]  # choice

    def extremes(self) -> tuple[Any, ...]:
        """Values at the ends of the range (what validation tries): ±3 std for a normal."""
        if self.kind == "uniform":
            return self.values
        if self.kind == "normal":
            mean, std = self.values
            return (mean - 3 * std, mean + 3 * std)
        return self.values


@dataclass(frozen=True)
class RunPlan:
    """One mission of the campaign: what `cabletow sim` is asked to do."""

    id: str
    index: int
    scenario: str
    seed: int
    duration_s: float | None
    params: dict[str, Any]
    """``--set`` key -> value (the varied ones and the fixed ``[set]`` ones)."""

    def sim_args(self) -> list[str]:
        args = [self.scenario, "--seed", str(self.seed)]
        if self.duration_s is not None:
            args += ["--duration", repr(float(self.duration_s))]
        for key, value in self.params.items():
            args += ["--set", f"{key}={_set_value(value)}"]
        return args

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "index": self.index, "scenario": self.scenario, "seed": self.seed,
                "duration_s": self.duration_s, "params": dict(self.params)}


@dataclass(frozen=True)
class CampaignSpec:
    path: str
    scenarios: tuple[str, ...]
    runs: int
    seed: int
    duration_s: float | None
    vary: tuple[Variation, ...]
    fixed: dict[str, Any] = field(default_factory=dict)
    criteria: tuple[Criterion, ...] = ()
    text: str = ""

    @property
    def digest(self) -> str:
        """Identifies what the runs are (not the criteria): a resumed campaign must match it."""
        what = {"scenarios": self.scenarios, "runs": self.runs, "seed": self.seed,
                "duration_s": self.duration_s, "fixed": self.fixed,
                "vary": [(v.key, v.kind, list(v.values)) for v in self.vary]}
        return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]

    def plans(self) -> list[RunPlan]:
        """Every run, in order. Run i draws from its own generator (seed, i), so a run's
        parameters do not depend on how many runs there are or which ran first."""
        grids = [v for v in self.vary if v.kind == "grid"]
        drawn = [v for v in self.vary if v.kind != "grid"]
        points = list(itertools.product(*(g.values for g in grids))) or [()]
        out = []
        for i in range(self.runs * len(points)):
            rng = np.random.default_rng([self.seed, i])
            params = dict(self.fixed)
            params.update({g.key: value for g, value in zip(grids, points[i % len(points)])})
            params.update({v.key: v.draw(rng) for v in drawn})
            out.append(RunPlan(id=f"{i:05d}", index=i, scenario=self.scenarios[i % len(self.scenarios)],
                               seed=int(rng.integers(2**31 - 1)), duration_s=self.duration_s, params=params))
        return out


def load(path: str | Path) -> CampaignSpec:
    """Parse and check a spec (see the module docstring); :class:`SpecError` if it cannot run."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SpecError(f"{path}: cannot read ({exc.strerror})") from None
    return parse(text, str(path))


def parse(text: str, path: str = "<spec>") -> CampaignSpec:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    where = _Locator(text, path)
    known = {"scenario", "scenarios", "runs", "seed", "duration_s", "vary", "set", "criteria"}
    for key in doc:
        if key not in known:
            raise where.error(key, f"unknown top-level key {key!r}; valid: {', '.join(sorted(known))}")

    from cabletow.sim.scenarios import SCENARIO_NAMES
    scenarios = doc.get("scenarios", [doc["scenario"]] if "scenario" in doc else None)
    if not scenarios or not isinstance(scenarios, list) or not all(isinstance(s, str) for s in scenarios):
        raise where.error("scenario", "needs scenario = \"NAME\" or scenarios = [\"NAME\", ...]")
    for s in scenarios:
        if s not in SCENARIO_NAMES:
            raise where.error(s, f"unknown scenario {s!r}; valid: {', '.join(SCENARIO_NAMES)}")
    runs = doc.get("runs", 1)
    if not isinstance(runs, int) or isinstance(runs, bool) or runs < 1:
        raise where.error("runs", f"runs must be a whole number >= 1, got {runs!r}")
    seed = doc.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise where.error("seed", f"seed must be a whole number >= 0, got {seed!r}")
    duration = doc.get("duration_s")
    if duration is not None and (not isinstance(duration, (int, float)) or isinstance(duration, bool)
                                 or not math.isfinite(duration) or duration <= 0):
        raise where.error("duration_s", f"duration_s must be a positive number of seconds, got {duration!r}")

    vary = tuple(_variation(k, v, where) for k, v in _table(doc, "vary", where).items())
    fixed = dict(_table(doc, "set", where))
    for key, value in fixed.items():
        if isinstance(value, (dict, list)):
            raise where.error(key, f"[set] {key!r} takes one value, got {value!r}")
    both = {v.key for v in vary} & set(fixed)
    if both:
        raise where.error(sorted(both)[0], f"{sorted(both)[0]!r} is both varied and set")
    criteria = tuple(_criterion(k, v, where) for k, v in _table(doc, "criteria", where).items())
    spec = CampaignSpec(path=path, scenarios=tuple(scenarios), runs=runs, seed=seed,
                        duration_s=None if duration is None else float(duration), vary=vary,
                        fixed=fixed, criteria=criteria, text=text)
    _check_keys(spec, where)
    return spec


def _table(doc: dict, name: str, where: "_Locator") -> dict[str, Any]:
    t = doc.get(name, {})
    if not isinstance(t, dict):
        raise where.error(name, f"[{name}] must be a table")
    return t


def _variation(key: str, value: Any, where: "_Locator") -> Variation:
    forms = "{ uniform = [LOW, HIGH] }, { normal = [MEAN, STD] }, { choice = [A, B, ...] } or { grid = [A, B, ...] }"
    if not isinstance(value, dict) or len(value) != 1 or next(iter(value)) not in DISTRIBUTIONS:
        raise where.error(key, f"{key!r}: expected one of {forms}, got {value!r}")
    kind, values = next(iter(value.items()))
    if not isinstance(values, list) or not values:
        raise where.error(key, f"{key!r}: {kind} takes a non-empty list, got {values!r}")
    if kind in ("uniform", "normal"):
        if len(values) != 2 or not all(_is_number(x) for x in values):
            raise where.error(key, f"{key!r}: {kind} takes two numbers, got {values!r}")
        a, b = float(values[0]), float(values[1])
        if kind == "uniform" and not a < b:
            raise where.error(key, f"{key!r}: uniform range [{a:g}, {b:g}] is empty (needs LOW < HIGH)")
        if kind == "normal" and not b > 0:
            raise where.error(key, f"{key!r}: normal std must be > 0, got {b:g}")
        return Variation(key, kind, (a, b))
    if any(isinstance(x, (dict, list)) for x in values):
        raise where.error(key, f"{key!r}: {kind} values must be numbers, booleans or strings, got {values!r}")
    return Variation(key, kind, tuple(values))


def _criterion(key: str, text: Any, where: "_Locator") -> Criterion:
    m = _CRITERION.match(text) if isinstance(text, str) else None
    if m is None:
        raise where.error(key, f"criterion {key!r} = {text!r}: expected \"OP VALUE\" with OP one of "
                               f"{' '.join(_OPERATORS)}, e.g. \"<= 0.3\" or \"== false\"")
    op, raw = m.groups()
    lowered = raw.lower()
    if lowered in ("true", "false"):
        value: Any = lowered == "true"
        if op not in ("==", "!="):
            raise where.error(key, f"criterion {key!r}: a boolean compares with == or !=, got {op}")
    else:
        try:
            value = float(raw)
        except ValueError:
            raise where.error(key, f"criterion {key!r}: {raw!r} is not a number, true or false") from None
    from cabletow.summary import known_keys
    if key not in known_keys():
        import difflib
        near = difflib.get_close_matches(key, sorted(known_keys()), n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(near)}?" if near else "; see docs/summary.md for the keys"
        raise where.error(key, f"criterion {key!r}: not a summary key{hint}")
    return Criterion(key, op, value, f"{op} {raw}")


def _check_keys(spec: CampaignSpec, where: "_Locator") -> None:
    """Each varied or set key, at the ends of its range, through `cabletow sim`'s own
    validation of --set (unknown key, unparsable or out-of-range value)."""
    from cabletow.launcher.settings import ConfigError, build_config
    trials: list[tuple[str, Any]] = [(k, v) for k, v in spec.fixed.items()]
    trials += [(v.key, x) for v in spec.vary for x in v.extremes()]
    for scenario in spec.scenarios:
        for key, value in trials:
            try:
                build_config(scenario, log_path="unused.mcap", duration_s=spec.duration_s,
                             sets=[f"{key}={_set_value(value)}"])
            except ConfigError as exc:
                raise where.error(key, f"{key} = {_set_value(value)} ({scenario}): {exc}") from None


class _Locator:
    """Line numbers of keys in the spec's text (tomllib keeps none)."""

    def __init__(self, text: str, path: str):
        self.lines = text.splitlines()
        self.path = path

    def error(self, key: str, message: str) -> SpecError:
        pattern = re.compile(rf'(^|[\s"\[]){re.escape(key)}(["\]\s=]|$)')
        for number, line in enumerate(self.lines, 1):
            if pattern.search(line.split("#", 1)[0]):
                return SpecError(f"{self.path}:{number}: {message}\n    {line.strip()}")
        return SpecError(f"{self.path}: {message}")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _set_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)

