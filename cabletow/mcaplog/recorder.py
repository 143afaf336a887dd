"""The recorder process: every LCM channel into one MCAP file.

:class:`Recorder` subscribes to ``".*"`` with a deep subscription queue (LCM's default of 30
silently drops bursts) and writes each payload inline into a :class:`McapLcmWriter`, stamped
with its receive time. Writing costs ~6 µs per message and the fsync runs on the writer's
helper thread, so inline writing sustains well over 20 000 msg/s (see
:func:`bench_recorder_throughput`). The loop flushes at least every ``flush_period_s``.

``python -m cabletow.mcaplog.recorder --out PATH [--lcm-url URL] [--meta NAME.KEY=VALUE ...]``
records until SIGINT/SIGTERM, then finishes the file and prints its counts.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable

import lcm

from cabletow import msgs
from cabletow.runtime import wire
from cabletow.runtime.netns import in_private_netns
from cabletow.mcaplog.writer import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S, McapLcmWriter

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"
QUEUE_CAPACITY = 10_000
BATCH_S = 0.005
"""After the first message, the recorder lets this long pass and then writes everything that
came meanwhile: it wakes up about 200 times a second, not once per message (4,400 a second
in a simulation), and LCM's queue holds the rest (a few dozen messages) [s]."""
"""Messages the subscription may hold before LCM drops [-] (LCM default: 30)."""
READY_LINE = "recorder: ready"
RECV_BUF_BYTES = 4 * 1024 * 1024
"""Socket receive buffer the recorder asks for on udpm [bytes] (capped by net.core.rmem_max);
the kernel default (~208 KiB, ~100 small datagrams) overflows during a 10 ms scheduling stall
at 20 kHz."""


def recorder_url(url: str, recv_buf_bytes: int = RECV_BUF_BYTES) -> str:
    """``url`` with a large ``recv_buf_size`` added for udpm (unless it already sets one)."""
    if not url.startswith("udpm://") or "recv_buf_size=" in url:
        return url
    sep = "&" if "?" in url else "?"
    return f"{url}{sep}recv_buf_size={recv_buf_bytes}"


LCM_SELF_TEST = "LCM_SELF_TEST"
SIM_CLOCK = "SIM_CLOCK"
"""The sim plant's clock channel (:mod:`cabletow.channels`), the sim time logs are kept on."""


class Recorder:
    """Subscribes to every channel of ``lc`` and hands each message to ``writer``.

    Args:
        lc: the LCM instance (its URL decides which bus is recorded).
        writer: an open :class:`McapLcmWriter` (``close()`` closes it).
        queue_capacity: subscription queue depth [messages].
        clock_ns: receive-time clock [ns since the Unix epoch]; ``time.time_ns`` by default.
        flush_clock_s: the clock ``maybe_flush`` runs on [s]; ``time.monotonic`` by default.

    Counters: ``received`` (handler calls), ``written``, ``dropped`` (writes that failed; the
    message is lost, the loop goes on), ``retransmissions`` (a message byte-identical to the
    previous one on its channel: not written again), ``errors`` (last error text in ``last_error``).
    """

    def __init__(
        self,
        lc: lcm.LCM,
        writer: McapLcmWriter,
        queue_capacity: int = QUEUE_CAPACITY,
        clock_ns: Callable[[], int] = time.time_ns,
        flush_clock_s: Callable[[], float] = time.monotonic,
        sim_log_time: bool = False,
    ):
        self.lc = lc
        self.writer = writer
        self.sim_log_time = sim_log_time
        """Log each message at the sim time of the newest SIM_CLOCK tick heard (0 before the
        first): durations, rates and playback of a simulated run are then in sim time."""
        self._sim_ns = 0
        self._clock_ns = clock_ns
        self._flush_clock_s = flush_clock_s
        self.received = 0
        self.written = 0
        self.dropped = 0
        self.retransmissions = 0
        """Messages byte-identical to the previous one on their channel, not written again: the
        plant repeats a tick it waits long for and every process then says its newest outputs
        again (same bytes, same ``seq``), which would make a log depend on the machine's load."""
        self._last: dict[str, bytes] = {}
        self.last_error = ""
        self.interrupts = 0
        self._sub = lc.subscribe(".*", self._on_message)
        self._sub.set_queue_capacity(queue_capacity)
        self._closed = False

    def _on_message(self, channel: str, data: bytes) -> None:
        if channel == LCM_SELF_TEST:
            return  # liblcm's own start-up probe on udpm, not a message of the system
        self.received += 1
        if self._last.get(channel) == data:
            self.retransmissions += 1
            return
        self._last[channel] = data
        if self.sim_log_time and channel == SIM_CLOCK:
            utime = wire.stamp_of(data, msgs.sim_clock_t)
            if utime is not None:
                self._sim_ns = max(self._sim_ns, utime * 1000)
        try:
            self.writer.write(channel, data, self._clock_ns(), self._sim_ns if self.sim_log_time else None)
        except Exception as exc:  # noqa: BLE001 - one bad record must not stop the recording
            self.dropped += 1
            self.last_error = f"{channel}: {type(exc).__name__}: {exc}"
            return
        self.written += 1

    def poll(self, timeout_ms: int = 100) -> None:
        """Handle at most one message (waiting up to ``timeout_ms``), then flush if due."""
        self.lc.handle_timeout(timeout_ms)
        self.writer.maybe_flush(self._flush_clock_s())

    def run(self, stop_event: threading.Event, timeout_ms: int = 100) -> None:
        """Record until ``stop_event`` is set; flushes at least every writer flush period."""
        handle = self.lc.handle_timeout
        maybe_flush = self.writer.maybe_flush
        clock = self._flush_clock_s
        while not stop_event.is_set():
            try:
                if handle(timeout_ms) > 0:
                    time.sleep(BATCH_S)
                    while handle(0) > 0:
                        pass
            except OSError:
                # lcm_handle_timeout() returns -1 when a signal interrupts select(); the loop
                # condition decides whether that was the stop request.
                self.interrupts += 1
            maybe_flush(clock())

    def drain(self, timeout_ms: int = 50) -> None:
        """Handle what is already queued (until the bus stays quiet for ``timeout_ms``)."""
        while True:
            try:
                if self.lc.handle_timeout(timeout_ms) <= 0:
                    return
            except OSError:
                self.interrupts += 1
                return

    def counts(self) -> dict[str, int]:
        return {
            "received": self.received,
            "written": self.written,
            "dropped": self.dropped,
            "retransmissions": self.retransmissions,
            "unknown_type": self.writer.unknown_type,
            "flushes": self.writer.flushes,
        }

    def close(self) -> pathlib.Path:
        """Unsubscribe and finish the file (renamed from ``.part``); idempotent."""
        if not self._closed:
            self._closed = True
            try:
                self.lc.unsubscribe(self._sub)
            except Exception:  # noqa: BLE001 - the LCM instance may already be gone
                pass
        return self.writer.close()


def _parse_meta(items: list[str]) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        name, dot, field = key.partition(".")
        if not sep or not dot:
            raise SystemExit(f"--meta wants NAME.KEY=VALUE, got {item!r}")
        out.setdefault(name, {})[field] = value
    return out


def _add_final_metadata(writer: McapLcmWriter, path: str | None) -> None:
    if not path or not os.path.exists(path):
        return
    try:
        records = json.loads(pathlib.Path(path).read_text())
        for name, fields in records.items():
            writer.add_metadata(name, fields)
    except Exception as exc:  # noqa: BLE001 - a bad outcome file must not lose the recording
        print(f"recorder: final metadata {path}: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cabletow.mcaplog.recorder", description=__doc__)
    ap.add_argument("--out", required=True, help="MCAP file to write (PATH.part until done)")
    ap.add_argument("--lcm-url", default=os.environ.get("LCM_DEFAULT_URL", DEFAULT_URL))
    ap.add_argument("--meta", action="append", default=[], help="metadata NAME.KEY=VALUE")
    ap.add_argument("--meta-json", help="JSON file {name: {key: value}} of metadata records")
    ap.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, help="[bytes]")
    ap.add_argument("--flush-period", type=float, default=DEFAULT_FLUSH_PERIOD_S, help="[s]")
    ap.add_argument("--log-time", choices=["wall", "sim"], default="wall",
                    help="MCAP log_time of each message: the receive time (robot) or the sim time of "
                         "the newest SIM_CLOCK tick (simulation); publish_time is the receive time")
    ap.add_argument("--final-meta-json", help="JSON file {name: {key: value}} read at close (if it "
                    "exists then) and written as metadata records last; a record repeating a name "
                    "supersedes the earlier one for readers (the launcher's run outcome)")
    args = ap.parse_args(argv)

    meta: dict[str, dict[str, str]] = {}
    if args.meta_json:
        meta.update(json.loads(pathlib.Path(args.meta_json).read_text()))
    for name, fields in _parse_meta(args.meta).items():
        meta.setdefault(name, {}).update(fields)
    meta.setdefault("recorder", {}).update({"lcm_url": args.lcm_url, "pid": str(os.getpid()),
                                            "log_time": args.log_time, "publish_time": "wall"})

    stop = threading.Event()

    def _on_signal(signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)

    lc = lcm.LCM(recorder_url(args.lcm_url))
    writer = McapLcmWriter(args.out, meta, chunk_size=args.chunk_size,
                           flush_period_s=args.flush_period)
    rec = Recorder(lc, writer, sim_log_time=args.log_time == "sim")
    print(READY_LINE, flush=True)
    try:
        rec.run(stop)
        rec.drain(timeout_ms=20)
    finally:
        _add_final_metadata(writer, args.final_meta_json)
        path = rec.close()
    print(json.dumps({"path": str(path), **rec.counts()}), flush=True)
    return 0


# -- benchmark -------------------------------------------------------------------------------

def _publish_paced(url: str, rate_hz: float, n: int, channel: str = "BASE_STATE") -> int:
    """Publish ``n`` base_state_t messages (348 bytes) at ``rate_hz``; returns the count sent.

    Pacing is done in batches against ``time.perf_counter`` so the average rate is exact.
    """
    from cabletow import msgs

    lc = lcm.LCM(url)
    msg = msgs.base_state_t()
    t0 = time.perf_counter()
    period = 1.0 / rate_hz
    for i in range(n):
        msg.seq = i
        msg.utime = i
        lc.publish(channel, wire.encode(msg))
        if i % 20 == 19:
            target = t0 + (i + 1) * period
            while True:
                dt = target - time.perf_counter()
                if dt <= 0:
                    break
                if dt > 0.0005:
                    time.sleep(dt - 0.0003)
    return n


def _udp_counters() -> dict[str, int]:
    """This network namespace's UDP counters (``/proc/net/snmp``), {} if unreadable."""
    try:
        lines = [ln.split() for ln in pathlib.Path("/proc/net/snmp").read_text().splitlines()
                 if ln.startswith("Udp:")]
        return {k: int(v) for k, v in zip(lines[0][1:], lines[1][1:])}
    except (OSError, IndexError, ValueError):
        return {}


def _bench_driver(out: str, url: str, rate_hz: float, n: int) -> None:
    """Runs inside the namespace: start the recorder process, publish, stop, print counts."""
    rec = subprocess.Popen(
        [sys.executable, "-m", "cabletow.mcaplog.recorder", "--out", out, "--lcm-url", url],
        stdout=subprocess.PIPE, text=True,
    )
    assert rec.stdout is not None
    line = rec.stdout.readline().strip()
    if line != READY_LINE:
        rec.kill()
        raise RuntimeError(f"recorder did not start: {line!r}")
    udp0 = _udp_counters()
    t0 = time.perf_counter()
    _publish_paced(url, rate_hz, n)
    elapsed = time.perf_counter() - t0
    time.sleep(0.3)
    rec.send_signal(signal.SIGINT)
    tail = rec.stdout.read()
    rec.wait()
    udp1 = _udp_counters()
    counts = json.loads(tail.strip().splitlines()[-1])
    from cabletow.mcaplog.reader import iter_lcm_messages

    # base_state_t: 8-byte fingerprint, utime, then seq (int64, big endian)
    seqs = {struct.unpack_from(">q", m.data, 16)[0] for m in iter_lcm_messages(counts["path"])}
    missing = sorted(set(range(n)) - seqs)
    by_second: dict[int, int] = {}
    for s in missing:
        by_second[int(s / rate_hz)] = by_second.get(int(s / rate_hz), 0) + 1
    udp = {k: udp1[k] - udp0.get(k, 0) for k in ("RcvbufErrors", "InErrors") if k in udp1}
    print(json.dumps({"sent": n, "publish_s": elapsed, "missing": len(missing),
                      "missing_first": missing[:10], "lost_by_second": by_second,
                      "udp_rcvbuf_errors": udp.get("RcvbufErrors"), **counts}))


def bench_recorder_throughput(
    rate_hz: float = 20_000.0, duration_s: float = 3.0, url: str = DEFAULT_URL,
    in_netns: bool = True,
) -> dict:
    """Publisher process -> recorder process over UDP multicast in a private netns.

    Offers ``rate_hz`` base_state_t messages per second for ``duration_s`` (``cabletow bench``
    runs the sustained case, 20 000 msg/s for 60 s). Returns {"p50": achieved msg/s, "p99": same
    (one run), "unit": "msg/s", "messages" (recorded), "lost" (sent - recorded), "offered_hz",
    "duration_s", "sent", "publish_hz" (achieved publishing rate), "received" (recorder handler
    calls), "udp_rcvbuf_errors" (datagrams the kernel dropped, socket buffer full),
    "lost_by_second" ({second: messages lost}), "missing_first"}. Achieved = messages recorded /
    publishing time.
    """
    n = int(rate_hz * duration_s)
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "bench.mcap")
        code = (
            "from cabletow.mcaplog.recorder import _bench_driver; "
            f"_bench_driver({out!r}, {url!r}, {rate_hz!r}, {n!r})"
        )
        argv = [sys.executable, "-c", code]
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [str(pathlib.Path(__file__).resolve().parents[2]), env.get("PYTHONPATH", "")]
        )
        res = subprocess.run(in_private_netns(argv) if in_netns else argv, capture_output=True,
                             text=True, env=env, check=False)
        if res.returncode != 0:
            raise RuntimeError(f"bench failed: {res.stderr[-2000:]}")
        r = json.loads(res.stdout.strip().splitlines()[-1])
    rate = r["written"] / r["publish_s"]
    return {"p50": rate, "p99": rate, "unit": "msg/s", "messages": r["written"],
            "lost": r["sent"] - r["written"], "offered_hz": rate_hz, "duration_s": duration_s,
            "sent": r["sent"], "publish_hz": r["sent"] / r["publish_s"],
            "received": r["received"], "dropped": r["dropped"],
            "udp_rcvbuf_errors": r["udp_rcvbuf_errors"], "lost_by_second": r["lost_by_second"],
            "missing_first": r["missing_first"]}


def bench_recorder_memq(n: int = 100_000) -> dict:
    """In-process figure: publish ``n`` messages on memq:// then record them all.

    memq delivers inside ``handle``, so this measures the recorder's per-message cost
    (LCM dispatch + MCAP write) without the network.
    """
    from cabletow import msgs

    lc = lcm.LCM("memq://")
    m = msgs.base_state_t()
    with tempfile.TemporaryDirectory() as d:
        rec = Recorder(lc, McapLcmWriter(os.path.join(d, "m.mcap")), queue_capacity=n + 10)
        for k in range(n):
            m.seq = k  # distinct messages (a repeated one is a retransmission, not written)
            lc.publish("BASE_STATE", wire.encode(m))
        t0 = time.perf_counter()
        while rec.received < n:
            rec.poll(0)
        elapsed = time.perf_counter() - t0
        rec.close()
    rate = rec.written / elapsed
    return {"p50": rate, "p99": rate, "unit": "msg/s", "messages": rec.written,
            "lost": n - rec.written}


if __name__ == "__main__":
    sys.exit(main())
