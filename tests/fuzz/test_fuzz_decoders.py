"""Fuzz the strict decoders, the NodeDriver input path and an LcmRunner over memq:// (issue 8).

Valid samples of every registered message type (arrays of several sizes) go through a seeded
mutation engine (tests/fuzz/engine.py: bit flips, byte replacement, truncation, trailing
garbage, insertion/deletion/duplication, size-field and string-length tampering up to ±2**31,
NaN/inf in double and float fields, wrong fingerprints, splices, stacked "havoc") and every
payload is fed to

(a) ``wire.decode`` for the expected type (and, for a quarter, by fingerprint, and with
    ``check_finite=False``): only a valid message or a DecodeError may come out, never another
    exception, never a hang; mutations with a known answer (truncation, trailing bytes, NaN,
    wrong fingerprint, negative or oversized sizes) must give that answer;
(b) a NodeDriver whose node subscribes to every channel: nothing raises, the node only ever
    sees valid messages, and decode_errors + nonfinite + accepted == received, per reason equal
    to what wire.decode said;
(c) an LcmRunner on ``lcm.LCM("memq://")`` stepping on SIM_CLOCK ticks, with mutated inputs,
    mutated ticks and PARAM_REQUESTs, half of the time with transport faults (corrupt, delay,
    nan) on: no exception escapes its handlers or its step, every delivered payload is counted.

Size: ``CABLETOW_FUZZ_N`` payloads in all (default 20 000: about 50 % decode, 30 % driver,
20 % runner), seed ``CABLETOW_FUZZ_SEED`` (default 0). Full run (>= 100 000 payloads)::

    CABLETOW_FUZZ_N=100000 .venv/bin/python -m pytest -q -s tests/fuzz

``-s`` prints the figures (payloads, time, outcomes by reason); ``CABLETOW_FUZZ_REPORT=PATH``
also writes them as JSON. A failure names (seed, part, index) and the payload in hex.
"""

from __future__ import annotations

import collections
import json
import os
import random
import struct
import time
import traceback
from dataclasses import dataclass, field

import lcm
import pytest

from cabletow import channels, msgs
from cabletow.runtime import faults, wire
from cabletow.runtime.driver import NodeDriver
from cabletow.runtime.node import Inbox, Input, Node, Outputs
from cabletow.runtime.runner import LcmRunner
from tests.fuzz import engine
from tests.fuzz.engine import ACCEPT, ANY, REJECT

N = int(os.environ.get("CABLETOW_FUZZ_N", "20000"))
SEED = int(os.environ.get("CABLETOW_FUZZ_SEED", "0"))
N_DECODE, N_DRIVER = N // 2, (3 * N) // 10
N_RUNNER = N - N_DECODE - N_DRIVER
MAX_DECODE_S = 1.0
"""Longest any single decode may take [s] (a hang guard; typical: 10-500 µs)."""
TIMEOUT_S = 120 + N // 500
"""pytest-timeout per fuzz test [s]."""

REPORT: dict[str, dict] = {}


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    total = sum(part.get("payloads", 0) for part in REPORT.values())
    summary = {"n_requested": N, "seed": SEED, "payloads_total": total, "parts": REPORT}
    print("\nfuzz report:", json.dumps(summary, indent=1, sort_keys=True))
    path = os.environ.get("CABLETOW_FUZZ_REPORT")
    if path:
        with open(path, "w") as f:
            json.dump(summary, f, indent=1, sort_keys=True)


@pytest.fixture(scope="module")
def pool() -> dict[type, list[bytes]]:
    return engine.sample_pool(SEED)


def outcome(data: bytes, cls: type | None, check_finite: bool = True):
    """("accepted", msg) or (Reject, None); any other exception propagates."""
    try:
        return "accepted", wire.decode(data, cls, check_finite=check_finite)
    except wire.DecodeError as exc:
        return exc.reason, None


def label(r) -> str:
    return r if isinstance(r, str) else r.value


def meets(expect, r) -> bool:
    if expect == ANY:
        return True
    if expect == ACCEPT:
        return r == "accepted"
    if expect == REJECT:
        return r != "accepted"
    return r is expect


def fail_context(part: str, i: int, cls: type, op: str, data: bytes) -> str:
    return (f"fuzz failure: seed={SEED} part={part} index={i} type={cls.__name__} op={op} "
            f"len={len(data)} payload={data[:256].hex()}{'...' if len(data) > 256 else ''}")


# -- self checks of the engine -------------------------------------------------------------

def test_pool_covers_every_type_and_every_channel(pool) -> None:
    assert set(pool) == {mt.cls for mt in wire.registry().values()}
    for channel in engine.every_channel():
        assert channels.type_of(channel) in pool, channel
    for cls, samples in pool.items():
        assert len(samples) >= 4
        for d in samples:
            engine.assert_valid(wire.decode(d, cls), cls)


def test_layout_finds_every_size_string_and_float(pool) -> None:
    for cls, samples in pool.items():
        for d in samples:
            lay = engine.layout(d, cls)
            assert lay.length == len(d), cls
            msg = wire.decode(d, cls)
            for off, value in lay.sizes:
                assert struct.unpack(">i", d[off:off + 4])[0] == value
            for off, value in lay.strlens:
                assert struct.unpack(">I", d[off:off + 4])[0] == value and d[off + 4 + value - 1] == 0
            n_floats = sum(1 for _ in _floats(msg, cls))
            assert n_floats == len(lay.doubles) + len(lay.floats), cls


def _floats(msg, cls):
    for name, tname, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        v = getattr(msg, name)
        items = [v] if dims is None else list(engine._flatten(v, len(dims)))
        for item in items:
            if tname in ("double", "float"):
                yield item
            elif tname.startswith("cabletow.msgs."):
                yield from _floats(item, engine.class_of(tname))


# -- (a) wire.decode -----------------------------------------------------------------------

def test_single_mutations_of_every_type_give_the_exact_reject(pool) -> None:
    """Deterministic sweep: every cut, every float slot, every size and string-length field."""
    counts: collections.Counter = collections.Counter()
    others = [mt.fingerprint for mt in wire.registry().values()]
    t0 = time.perf_counter()
    for cls, samples in pool.items():
        data = samples[3]
        lay = engine.layout(data, cls)
        cases: list[tuple[bytes, object]] = []
        step = max(1, len(data) // 1500)
        cases += [(data[:cut], wire.Reject.TRUNCATED) for cut in range(0, len(data), step)]
        cases += [(data + b"\x00", wire.Reject.TRAILING), (data + data, wire.Reject.TRAILING)]
        # a sender that encodes NaN seals it correctly: the finiteness check must catch it ...
        seal = wire.seal if wire.sealed(cls) else bytes
        for off in lay.doubles[:400]:
            cases += [(seal(data[:off] + bad + data[off + 8:]), wire.Reject.NONFINITE)
                      for bad in engine.NONFINITE_DOUBLE[:3]]
        for off in lay.floats[:400]:
            cases += [(seal(data[:off] + bad + data[off + 4:]), wire.Reject.NONFINITE)
                      for bad in engine.NONFINITE_FLOAT[:3]]
        # ... while one flipped bit of a number on the way (still a plausible number) is the CRC's
        if wire.sealed(cls):
            for off in lay.doubles[:400]:
                flipped = bytearray(data)
                flipped[off + 7] ^= 0x01  # lowest mantissa bit: the value barely changes
                cases.append((bytes(flipped), wire.Reject.CHECKSUM))
        for off, _ in lay.sizes:
            for bad in (-1, -(2**31), len(data) + 1, 2**31 - 1):
                cases.append((data[:off] + bad.to_bytes(4, "big", signed=True) + data[off + 4:], REJECT))
        for off, _ in lay.strlens:
            for bad in (len(data), 2**31, 2**32 - 1):
                cases.append((data[:off] + bad.to_bytes(4, "big") + data[off + 4:], wire.Reject.TRUNCATED))
        own = cls._get_packed_fingerprint()
        cases += [(fp + data[8:], wire.Reject.FINGERPRINT) for fp in others if fp != own]
        for payload, expect in cases:
            r, msg = outcome(payload, cls)
            assert meets(expect, r), (cls.__name__, expect, r, payload[:64].hex())
            if r is wire.Reject.NONFINITE:
                loose, lmsg = outcome(payload, cls, check_finite=False)
                assert loose == "accepted"
                engine.assert_valid(lmsg, cls, finite=False)
            counts[label(r)] += 1
    REPORT["a0_single_mutations"] = {"payloads": sum(counts.values()), "seconds": round(time.perf_counter() - t0, 2),
                                     "outcomes": dict(counts)}


@pytest.mark.timeout(TIMEOUT_S)
def test_fuzz_wire_decode(pool) -> None:
    rnd = random.Random(f"decode-{SEED}")
    mut = engine.Mutator(rnd, pool)
    classes = list(pool)
    by_op: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    by_type: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    outcomes: collections.Counter = collections.Counter()
    slowest = 0.0
    t0 = time.perf_counter()
    for i in range(N_DECODE):
        cls = classes[i % len(classes)]
        m = mut.mutate(mut.pick(cls), cls)
        try:
            t = time.perf_counter()
            r, msg = outcome(m.data, cls)
            slowest = max(slowest, time.perf_counter() - t)
            assert meets(m.expect, r), f"expected {m.expect}, got {r}"
            if msg is not None:
                engine.assert_valid(msg, cls)
            # check_finite=False relaxes the value checks (finite, in range) only
            loose, lmsg = outcome(m.data, cls, check_finite=False)
            value_rejects = (wire.Reject.NONFINITE, wire.Reject.OUT_OF_RANGE)
            if r == "accepted" or r in value_rejects:
                assert loose == "accepted" or (r in value_rejects and loose is wire.Reject.ARRAY_SIZE), loose
                if lmsg is not None:
                    engine.assert_valid(lmsg, cls, finite=False)
            else:
                assert loose is r, (loose, r)
            if i % 4 == 0:  # by fingerprint: the type the fingerprint names, or a DecodeError
                ur, umsg = outcome(m.data, None)
                if umsg is not None:
                    engine.assert_valid(umsg, wire.by_fingerprint()[bytes(m.data[:8])].cls)
                if m.data[:8] == cls._get_packed_fingerprint():
                    assert ur == r
        except Exception as exc:
            raise AssertionError(fail_context("decode", i, cls, m.op, m.data)) from exc
        outcomes[label(r)] += 1
        by_op[m.op][label(r)] += 1
        by_type[cls.__name__][label(r)] += 1
    elapsed = time.perf_counter() - t0
    assert slowest < MAX_DECODE_S, slowest
    assert outcomes["accepted"] > 0 and len(outcomes) >= 5, outcomes  # the fuzzer reaches every path
    REPORT["a_decode"] = {"payloads": N_DECODE, "seconds": round(elapsed, 2), "slowest_decode_ms": round(slowest * 1e3, 2),
                          "outcomes": dict(outcomes), "by_op": {k: dict(v) for k, v in sorted(by_op.items())},
                          "by_type": {k: dict(v) for k, v in sorted(by_type.items())}}


# -- (b) NodeDriver ------------------------------------------------------------------------

@dataclass(frozen=True)
class SinkParams:
    gain: float = field(default=1.0, metadata={"bounds": (0.0, 10.0)})


class FuzzSink(Node):
    """Subscribes to every channel; checks that what it sees is valid; publishes nothing."""

    name = "fuzz_sink"
    period_s = 0.01
    tunable = ("gain",)

    def __init__(self, inputs: list[str]):
        super().__init__()
        self.params = SinkParams()
        self.inputs = tuple(Input(c, max_age_s=0.5, history=(k % 3 == 0)) for k, c in enumerate(inputs))
        self.seen = 0
        self.problems: list[str] = []

    def _check(self, channel: str, m) -> None:
        self.seen += 1
        if type(m) is not channels.type_of(channel) or not wire.is_finite(m):
            self.problems.append(f"{channel}: {type(m).__name__} finite={wire.is_finite(m)}")

    def step(self, t: float, inbox: Inbox) -> Outputs:
        for c in inbox.channels():
            m = inbox.get(c)
            if m is not None:
                self._check(c, m)
                assert inbox.age(c) >= 0.0
            for h in inbox.all(c):
                self._check(c, h)
        return {}

    def safe_output(self, t: float, reason: str) -> Outputs:
        return {}

    def status_values(self) -> dict[str, float]:
        return {"seen": float(self.seen), "gain": self.params.gain}


def pick_channel_payload(rnd: random.Random, mut: engine.Mutator, inputs: list[str],
                         types: list[type]) -> tuple[str, type, engine.Mutant]:
    channel = rnd.choice(inputs)
    cls = channels.type_of(channel) if rnd.random() < 0.9 else rnd.choice(types)
    return channel, cls, mut.mutate(mut.pick(cls), cls)


@pytest.mark.timeout(TIMEOUT_S)
def test_fuzz_node_driver_counts_every_rejection(pool) -> None:
    rnd = random.Random(f"driver-{SEED}")
    mut = engine.Mutator(rnd, pool)
    inputs = engine.every_channel()
    types = list(pool)
    node = FuzzSink(inputs)
    dut = NodeDriver(node)
    expected: collections.Counter = collections.Counter()
    accepted = steps = 0
    utime = 0
    t0 = time.perf_counter()
    for i in range(N_DRIVER):
        channel, cls, m = pick_channel_payload(rnd, mut, inputs, types)
        try:
            r, _ = outcome(m.data, channels.type_of(channel))
            got = dut.on_message(channel, m.data)
            assert (got is not None) == (r == "accepted"), (r, got)
            if got is not None:
                accepted += 1
                engine.assert_valid(got, channels.type_of(channel))
            else:
                expected[label(r)] += 1
            if i % 50 == 49:
                utime += 10_000
                dut.step(utime if rnd.random() < 0.9 else rnd.randint(-(2**40), 2**62))
                steps += 1
                status = dut.status_message(utime, os.getpid(), [0.1, 0.2], 100.0)
                engine.assert_valid(wire.decode(wire.encode(status), msgs.node_status_t), msgs.node_status_t)
        except Exception as exc:
            raise AssertionError(fail_context("driver", i, cls, m.op, m.data)) from exc
    elapsed = time.perf_counter() - t0
    c = dut.counters
    assert c.received == N_DRIVER
    assert c.decode_errors + c.nonfinite + accepted == c.received
    assert c.by_reason == dict(expected), (c.by_reason, expected)
    assert c.nonfinite == expected.get("nonfinite", 0)
    assert sum(c.by_reason.values()) == c.decode_errors + c.nonfinite
    assert c.exceptions == 0 and not node.problems, (c.exceptions, dut.last_error, node.problems[:5])
    assert c.steps == steps and node.seen > 0 and accepted > 0
    REPORT["b_driver"] = {"payloads": N_DRIVER, "seconds": round(elapsed, 2), "accepted": accepted,
                          "decode_errors": c.decode_errors, "nonfinite": c.nonfinite,
                          "by_reason": dict(c.by_reason), "steps": c.steps, "node_saw": node.seen,
                          "seq_gaps": c.seq_gaps, "stale": c.stale}


# -- (c) LcmRunner over memq:// ------------------------------------------------------------

def _param_requests(rnd: random.Random, n: int) -> list[bytes]:
    out = []
    for k in range(n):
        q = msgs.param_request_t()
        q.utime, q.seq = k, k
        q.process = rnd.choice(["*", "fuzz_sink", "someone_else", ""])
        q.action = rnd.choice([0, 1, 2, 2, 3, -1])
        # "no.such" is the known runner bug below: it is fed, and tallied, not hidden
        q.name = rnd.choice(["gain", "gain", "", "nope", "gain.x", "no.such", "ümlaut"])
        q.value = rnd.choice([0.5, 3.0, -1.0, 11.0, 1e300])
        out.append(wire.encode(q))
    return out


def _escapes_known_param_bug(exc: BaseException) -> bool:
    """runner._on_param -> Node.param_bounds('a.b') -> _field_of: AttributeError escapes."""
    names = [f.name for f in traceback.extract_tb(exc.__traceback__)]
    return isinstance(exc, AttributeError) and "_on_param" in names and "_field_of" in names


def known_param_bug_present() -> bool:
    runner = LcmRunner(FuzzSink(["LOW_STATE"]), lc=lcm.LCM("memq://"), log=lambda s: None)
    q = msgs.param_request_t()
    q.process, q.action, q.name, q.value = "*", 2, "no.such", 0.5
    runner.lc.publish("PARAM_REQUEST", wire.encode(q))
    try:
        while runner.lc.handle_timeout(0) > 0:
            pass
    except AttributeError as exc:
        return _escapes_known_param_bug(exc)
    return False


def test_param_request_for_unknown_dotted_name_is_refused_not_raised() -> None:
    assert not known_param_bug_present()


def _run_runner_fuzz(pool, n: int, seed: str, with_faults: bool) -> dict:
    rnd = random.Random(seed)
    mut = engine.Mutator(rnd, pool)
    inputs = engine.every_channel()
    input_set = set(inputs)
    types = list(pool)
    logs: collections.deque = collections.deque(maxlen=50)
    lc = lcm.LCM("memq://")
    node = FuzzSink(inputs)
    tapped: collections.Counter = collections.Counter()
    statuses: list[bytes] = []

    def tap(channel: str, data: bytes) -> None:
        tapped[channel] += 1
        if channel == channels.status_channel(node.name):
            statuses.append(data)

    # subscribed first, so LCM calls it before any runner handler (one that raises would
    # stop LCM's dispatch of that message to the subscribers after it)
    lc.subscribe(".*", tap).set_queue_capacity(100_000)
    runner = LcmRunner(node, lc=lc, clock="sim", lockstep=False, status_period_s=0.05, log=logs.append)
    if with_faults:
        runner.faults = faults.TransportFaults([
            faults.parse("corrupt:*:0.3@0-1000000"),
            faults.parse("delay:*:3@0-1000000"),
            faults.parse("nan:*@0.5"), faults.parse("nan:LOW_STATE@1.5"),
        ], seed=7)
    accepted = [0]
    on_message = runner.driver.on_message

    def counting(channel: str, data: bytes):
        got = on_message(channel, data)
        if got is not None:
            accepted[0] += 1
        return got

    runner.driver.on_message = counting  # type: ignore[method-assign]
    escapes: list[str] = []
    known = [0]
    bug_present = False  # fixed in runner._on_param; any escape now fails the test

    def guard(fn, *args) -> object:
        """Call ``fn``; an exception that escapes is recorded (None returned)."""
        try:
            return fn(*args)
        except Exception as exc:  # noqa: BLE001 - the point: nothing may get here
            if bug_present and _escapes_known_param_bug(exc):
                known[0] += 1
            else:
                escapes.append(f"{type(exc).__name__}: {exc}\n"
                               f"{''.join(traceback.format_tb(exc.__traceback__)[-3:])}")
            return None

    def pump() -> None:
        for _ in range(1_000_000):
            if guard(lc.handle_timeout, 0) == 0:  # memq: 0 = nothing queued
                break
        while runner.ticks:
            tick = runner.ticks.popleft()
            runner._now_utime = tick
            guard(runner._release_delayed, tick)
            if runner.driver.due(tick):
                guard(runner._step, tick)

    params = _param_requests(rnd, 64)
    sent: collections.Counter = collections.Counter()
    tick_utime = tick_seq = 0
    published = 0
    t0 = time.perf_counter()
    i = 0
    while published < n:
        r = rnd.random()
        if r < 0.10:  # valid clock tick: the node steps
            tick_utime += 2000
            tick = msgs.sim_clock_t()
            tick.utime, tick.seq, tick.tick_us = tick_utime, tick_seq, 2000
            tick_seq += 1
            channel, data, cls, op = "SIM_CLOCK", wire.encode(tick), msgs.sim_clock_t, "valid"
        elif r < 0.13:
            channel = "PARAM_REQUEST"
            cls, data = msgs.param_request_t, rnd.choice(params)
            m = mut.mutate(data, cls) if rnd.random() < 0.5 else engine.Mutant(data, "valid", ACCEPT)
            data, op = m.data, m.op
        else:
            channel, cls, m = pick_channel_payload(rnd, mut, inputs, types)
            data, op = m.data, m.op
        try:
            lc.publish(channel, data)
        except Exception as exc:
            raise AssertionError(fail_context("runner", i, cls, op, data)) from exc
        published += 1
        sent[channel] += 1
        i += 1
        if rnd.random() < 1 / 16:
            pump()
    pump()
    # A resealed SIM_CLOCK mutant less than CLOCK_JUMP_US ahead is taken as time; the valid
    # ticks behind it are then old ticks and ignored, so the node waits until the real
    # timeline passes it. Run the timeline on until it has and the node has stepped and
    # reported a while (0.1 s) beyond it.
    resume_at = runner._newest_tick + 100_000
    while tick_utime < resume_at:
        tick_utime += 2000
        tick = msgs.sim_clock_t()
        tick.utime, tick.seq, tick.tick_us = tick_utime, tick_seq, 2000
        tick_seq += 1
        lc.publish("SIM_CLOCK", wire.encode(tick))
        sent["SIM_CLOCK"] += 1
        pump()
    guard(runner._release_delayed, 2**62)
    pump()
    elapsed = time.perf_counter() - t0
    c = runner.driver.counters
    delivered = sum(v for k, v in tapped.items() if k in input_set)
    answers = tapped.get("PARAM_RESPONSE", 0) - sent.get("PARAM_RESPONSE", 0)  # the runner's own
    assert answers >= 0
    assert ({k: v for k, v in tapped.items() if k in input_set and k != "PARAM_RESPONSE"}
            == {k: v for k, v in sent.items() if k != "PARAM_RESPONSE"})  # memq lost nothing
    assert not escapes, escapes[:3]
    assert not runner._delayed
    assert c.received == delivered, (c.received, delivered)
    assert c.decode_errors + c.nonfinite + accepted[0] == c.received
    assert sum(c.by_reason.values()) == c.decode_errors + c.nonfinite
    assert c.exceptions == 0 and not node.problems, (runner.driver.last_error, node.problems[:5])
    assert c.steps > 0 and statuses
    for s in statuses:
        engine.assert_valid(wire.decode(s, msgs.node_status_t), msgs.node_status_t)
    return {"payloads": published, "seconds": round(elapsed, 2), "delivered_to_driver": c.received,
            "accepted": accepted[0], "decode_errors": c.decode_errors, "nonfinite": c.nonfinite,
            "by_reason": dict(c.by_reason), "steps": c.steps, "clock_errors": runner.clock_errors,
            "status_messages": len(statuses), "param_responses": answers,
            "faults_injected": dict(runner.faults.injected) if with_faults else {},
            "known_param_bug_escapes": known[0]}


@pytest.mark.timeout(TIMEOUT_S)
@pytest.mark.parametrize("with_faults", [False, True], ids=["plain", "transport-faults"])
def test_fuzz_lcm_runner_memq(pool, with_faults: bool) -> None:
    n = N_RUNNER // 2 if not with_faults else N_RUNNER - N_RUNNER // 2
    REPORT[f"c_runner_{'faults' if with_faults else 'plain'}"] = _run_runner_fuzz(
        pool, n, f"runner-{SEED}-{with_faults}", with_faults)
