"""Real processes over real UDP multicast (private network namespace) in lockstep."""

import os
import pathlib
import subprocess
import sys

import pytest

from cabletow.runtime import netns

REPO = pathlib.Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.netns


def run_pipeline(n_ticks: int, env: dict[str, str] | None = None) -> list[float]:
    return run_pipeline_counters(n_ticks, env)[0]


def run_pipeline_counters(n_ticks: int, env: dict[str, str] | None = None) -> tuple[list[float], dict[str, int]]:
    cmd = netns.in_private_netns([sys.executable, "-m", "tests.runtime.lockstep_run", str(n_ticks)])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=REPO,
                         env={**os.environ, **(env or {})})
    assert out.returncode == 0, out.stderr[-2000:]
    values, counters = out.stdout.strip().splitlines()[-2:]
    return [float(x) for x in values.split()], {k: int(v) for k, v in (kv.split("=") for kv in counters.split())}


def test_lockstep_two_process_pipeline_is_reproducible_message_for_message() -> None:
    a = run_pipeline(150)
    b = run_pipeline(150)
    assert len(a) == 150
    assert a == b
    assert max(abs(x) for x in a) > 0.1


def test_lockstep_does_not_wait_for_a_message_it_saw_garbled() -> None:
    """20 % of the filter's inputs garbled on the way: each is rejected (CRC) and counted, and
    the filter steps without it at once instead of waiting out the lockstep time-out."""
    from cabletow.runtime import faults

    spec = faults.to_env([faults.parse("corrupt:TOY_SIGNAL:0.2@0-100")], seed=1)
    values, counters = run_pipeline_counters(150, {faults.ENV: spec, "CABLETOW_LOCKSTEP_TIMEOUT_S": "3"})
    assert len(values) == 150
    assert counters["decode_errors"] > 10 and counters["lockstep_timeouts"] == 0


def test_lockstep_stays_in_step_through_a_delayed_link() -> None:
    """A 20 ms delay on the filter's input: it waits for the producer tick 20 ms back (what the
    delay releases now), so the run stays reproducible and never times out."""
    from cabletow.runtime import faults

    env = {faults.ENV: faults.to_env([faults.parse("delay:TOY_SIGNAL:20@0-100")], seed=1),
           "CABLETOW_LOCKSTEP_TIMEOUT_S": "3"}
    a, ca = run_pipeline_counters(150, env)
    b, _ = run_pipeline_counters(150, env)
    plain = run_pipeline(150)
    assert len(a) == 150 and a == b and ca["lockstep_timeouts"] == 0
    assert a != plain  # the delay did act
