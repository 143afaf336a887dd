"""A node process tells systemd READY, feeds the watchdog, and stops cleanly on SIGTERM."""

import json
import pathlib
import subprocess
import sys

import pytest

from cabletow.runtime import netns
from cabletow.runtime.sdnotify import SdNotify

REPO = pathlib.Path(__file__).resolve().parents[2]


def test_no_socket_means_no_op() -> None:
    dut = SdNotify(env={})
    assert not dut.enabled and not dut.ready()


@pytest.mark.netns
def test_process_notifies_ready_watchdog_stopping_and_exits_zero() -> None:
    cmd = netns.in_private_netns([sys.executable, "-m", "tests.runtime.notify_probe"])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=90, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    text = "\n".join(report["messages"])
    assert "READY=1" in text and "WATCHDOG=1" in text and "STOPPING=1" in text
    assert report["rc"] == 0
