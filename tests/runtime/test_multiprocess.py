"""Real processes over real UDP multicast (private network namespace) in lockstep."""

import pathlib
import subprocess
import sys

import pytest

from cabletow.runtime import netns

REPO = pathlib.Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.netns


def run_pipeline(n_ticks: int) -> list[float]:
    cmd = netns.in_private_netns([sys.executable, "-m", "tests.runtime.lockstep_run", str(n_ticks)])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]
    return [float(x) for x in out.stdout.split()]


def test_lockstep_two_process_pipeline_is_reproducible_message_for_message() -> None:
    a = run_pipeline(150)
    b = run_pipeline(150)
    assert len(a) == 150
    assert a == b
    assert max(abs(x) for x in a) > 0.1
