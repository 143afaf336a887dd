"""Fault specs (CONTRACTS.md "Fault specs") and their injection in the transport path.

The launcher handles process faults (``kill``, ``stop``) and pushes; every runner applies the
message faults (``drop``, ``delay``, ``corrupt``, ``nan``) to what it *receives*, between the
socket and the node, so nodes see exactly what a lossy or hostile link would give them.
Decisions are drawn from an RNG seeded by (seed, channel, sequence number): a lockstep run with
the same seed injects the same faults.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from cabletow.runtime import wire

ENV = "CABLETOW_FAULTS"
"""Environment variable carrying the run's message faults as JSON (set by the launcher)."""


@dataclass(frozen=True)
class Fault:
    kind: str            # kill | stop | drop | delay | corrupt | nan | mavlink-loss | push | forge | replay
    spec: str            # the text it was parsed from
    target: str = ""     # process or channel ('*' = every channel)
    t0: float = 0.0      # start [s, sim time]
    t1: float = 0.0      # end [s, sim time] (t0 for instantaneous faults)
    amount: float = 0.0  # drop/corrupt fraction [-], delay [ms]
    vector: tuple[float, float, float] = (0.0, 0.0, 0.0)  # push force, world [N]

    def active(self, t: float) -> bool:
        if self.kind == "nan":
            return self.t0 <= t < self.t0 + NAN_BURST_S
        return self.t0 <= t < self.t1

    def matches(self, channel: str) -> bool:
        return self.target == "*" or self.target == channel


NAN_BURST_S = 0.1
"""Duration of a ``nan:CHANNEL@T`` burst [s]."""

_RANGE = r"(?P<t0>[0-9.]+)-(?P<t1>[0-9.]+)"
_PATTERNS = {
    "kill": rf"kill:(?P<target>[\w-]+)@(?P<t0>[0-9.]+)$",
    "stop": rf"stop:(?P<target>[\w-]+)@{_RANGE}$",
    "drop": rf"drop:(?P<target>[\w*]+):(?P<amount>[0-9.]+)@{_RANGE}$",
    "delay": rf"delay:(?P<target>[\w*]+):(?P<amount>[0-9.]+)@{_RANGE}$",
    "corrupt": rf"corrupt:(?P<target>[\w*]+):(?P<amount>[0-9.]+)@{_RANGE}$",
    "nan": rf"nan:(?P<target>[\w*]+)@(?P<t0>[0-9.]+)$",
    "mavlink-loss": rf"mavlink-loss@{_RANGE}$",
    "push": rf"push:(?P<vec>[-0-9.]+,[-0-9.]+,[-0-9.]+):(?P<dur>[0-9.]+)@(?P<t0>[0-9.]+)$",
    "forge": rf"forge:(?P<target>\w+)@{_RANGE}$",
    "replay": rf"replay:(?P<target>\w+)@{_RANGE}$",
}
WIFI_KINDS = ("forge", "replay")
"""Faults on the emulated Wi-Fi of ``sim --split`` (:mod:`cabletow.launcher.wifi`)."""


def parse(spec: str) -> Fault:
    """Parse one ``--fault`` spec; raises ValueError with the accepted forms."""
    kind = spec.split(":", 1)[0].split("@", 1)[0]
    pattern = _PATTERNS.get(kind)
    m = re.match(pattern, spec) if pattern else None
    if not m:
        raise ValueError(f"bad fault spec {spec!r}; forms: kill:PROCESS@T, stop:PROCESS@T1-T2, "
                         "drop|delay|corrupt:CHANNEL:X@T1-T2, nan:CHANNEL@T, mavlink-loss@T1-T2, "
                         "push:FX,FY,FZ:DUR@T, and with --split forge|replay:CHANNEL@T1-T2")
    g = m.groupdict()
    t0 = float(g["t0"])
    t1 = float(g.get("t1") or t0)
    if kind == "push":
        t1 = t0 + float(g["dur"])
    if t1 < t0:
        raise ValueError(f"fault {spec!r} ends before it starts")
    amount = float(g.get("amount") or 0.0)
    if kind in ("drop", "corrupt") and not 0.0 <= amount <= 1.0:
        raise ValueError(f"fault {spec!r}: fraction must be in [0, 1]")
    vec = tuple(float(x) for x in g["vec"].split(",")) if g.get("vec") else (0.0, 0.0, 0.0)
    return Fault(kind, spec, g.get("target") or "", t0, t1, amount, vec)  # type: ignore[arg-type]


MESSAGE_KINDS = ("drop", "delay", "corrupt", "nan")


def to_env(faults: list[Fault], seed: int) -> str:
    return json.dumps({"seed": seed, "faults": [dataclasses.asdict(f) for f in faults if f.kind in MESSAGE_KINDS]})


class TransportFaults:
    """Applies message faults to received payloads at sim time ``t``."""

    def __init__(self, faults: list[Fault], seed: int = 0):
        self.faults = [f for f in faults if f.kind in MESSAGE_KINDS]
        self.seed = seed
        self.injected: dict[str, int] = {}
        self._delayed: list[tuple[float, str, bytes]] = []

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None) -> "TransportFaults":
        text = (os.environ if env is None else env).get(ENV, "")
        if not text:
            return cls([])
        data = json.loads(text)
        faults = [Fault(**{**f, "vector": tuple(f["vector"])}) for f in data["faults"]]
        return cls(faults, int(data.get("seed", 0)))

    def __bool__(self) -> bool:
        return bool(self.faults)

    def _rng(self, channel: str, data: bytes) -> np.random.Generator:
        digest = hashlib.blake2b(data[:64] + channel.encode(), digest_size=8, key=str(self.seed).encode()).digest()
        return np.random.default_rng(int.from_bytes(digest, "little"))

    def delays(self, t: float, channels: Iterable[str]) -> dict[str, float]:
        """{channel: delay [s]} for those of ``channels`` an active delay fault holds back at
        ``t``: a lockstep runner waits for their producer's tick that far back (what the delay
        releases now), so the stack stays in lockstep through a delay window."""
        active = [f for f in self.faults if f.kind == "delay" and f.active(t)]
        out: dict[str, float] = {}
        for c in channels:
            d = [f.amount / 1000.0 for f in active if f.matches(c)]
            if d:
                out[c] = max(d)
        return out

    def apply(self, channel: str, data: bytes, t: float) -> list[tuple[float, bytes]]:
        """Return [(deliver_at_s, payload)] for one received payload (empty = dropped)."""
        out_t = t
        for f in self.faults:
            if not (f.matches(channel) and f.active(t)):
                continue
            rng = self._rng(channel + f.spec, data)
            if f.kind == "drop" and rng.random() < f.amount:
                self._count(f)
                return []
            if f.kind == "corrupt" and rng.random() < f.amount:
                self._count(f)
                data = corrupt(data, rng)
            elif f.kind == "delay":
                self._count(f)
                out_t = max(out_t, t + f.amount / 1000.0)
            elif f.kind == "nan":
                self._count(f)
                data = nan_fill(channel, data)
        return [(out_t, data)]

    def _count(self, f: Fault) -> None:
        self.injected[f.spec] = self.injected.get(f.spec, 0) + 1


def corrupt(data: bytes, rng: np.random.Generator) -> bytes:
    """Garble a payload: flip bytes, truncate, or append garbage."""
    b = bytearray(data)
    choice = rng.integers(3)
    if choice == 0 and b:
        for i in rng.integers(0, len(b), size=max(1, len(b) // 50)):
            b[i] ^= int(rng.integers(1, 256))
    elif choice == 1:
        b = b[: int(rng.integers(0, max(1, len(b))))]
    else:
        b += bytes(rng.integers(0, 256, size=int(rng.integers(1, 16)), dtype=np.uint8))
    return bytes(b)


def nan_fill(channel: str, data: bytes) -> bytes:
    """Replace every float field of a decodable payload by NaN (undecodable ones pass)."""
    try:
        msg = wire.decode(data, None, check_finite=False)
    except wire.DecodeError:
        return data
    _fill(msg)
    return wire.encode(msg)


def _fill(msg: object) -> None:
    for name, tname, dims in zip(msg.__slots__, msg.__typenames__, msg.__dimensions__):  # type: ignore[attr-defined]
        value = getattr(msg, name)
        if tname in ("double", "float"):
            setattr(msg, name, _nanlike(value) if dims else float("nan"))
        elif tname.startswith("cabletow.msgs."):
            for item in (value if dims else [value]):
                _fill(item)


def _nanlike(v):
    if isinstance(v, (list, tuple)):
        return [_nanlike(x) for x in v]
    return float("nan")
