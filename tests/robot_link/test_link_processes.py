"""The robot link as two real processes (real LCM, real UDP) in a private network namespace:
what crosses, a key mismatch, a restart against recorded datagrams, bad key files."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cabletow.runtime import netns

pytestmark = pytest.mark.netns


def scenario(name: str) -> dict:
    if not netns.available():
        pytest.fail("cannot create a private network namespace (`unshare -rn` with `ip`)")
    out = subprocess.run(netns.in_private_netns([sys.executable, "-m", "tests.robot_link.link_processes", name]),
                         capture_output=True, text=True, timeout=180)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_only_the_exchange_channels_cross_at_their_rates() -> None:
    r = scenario("forward")
    # 2 s: the 33 Hz quadruped trajectory all through, the 100 Hz quadrotor one at its 25 Hz limit
    assert r["quadruped_to_quadrotor"] == pytest.approx(r["published"] / 3, rel=0.15)
    assert r["quadrotor_to_quadruped"] == pytest.approx(2.0 * 25.0, rel=0.15)
    assert r["low_state_crossed"] == 0
    for link in ("quadruped_link", "quadrotor_link"):
        st = r["status"][link]
        assert st["peer_authenticated"] == 1.0 and st["rejected_forged"] == 0.0, link
        assert 0.0 <= st["rtt_ms"] <= 30.0, link  # in whole 10 ms link steps: 0-2 of them on loopback
    assert r["returncodes"] == [0, 0]


def test_a_key_mismatch_forwards_nothing_and_says_so() -> None:
    r = scenario("mismatch")
    assert r["quadruped_to_quadrotor"] == 0 and r["quadrotor_to_quadruped"] == 0
    assert all("different link keys" in err for err in r["stderr"]), r["stderr"]
    for link in ("quadruped_link", "quadrotor_link"):
        assert r["status"][link]["peer_authenticated"] == 0.0 and r["status"][link]["rejected_forged"] > 10


def test_replay_window_across_a_link_restart() -> None:
    r = scenario("restart")
    assert r["received_before"] >= 0.8 * r["sent_before"]
    assert r["status_before"]["rejected_replayed"] == 10  # the same datagrams again, before the restart
    # after a SIGKILL and a restart (an empty window): nothing recorded before it gets in again,
    # every one refused, and the live peer's new datagrams still do
    old = set(range(1, r["sent_before"] + 1))
    assert not old & set(r["received_after"])
    assert len(r["received_after"]) > 30
    after = r["status_after"]
    assert after["rejected_stale"] + after["rejected_replayed"] == r["sent_before"]


@pytest.mark.parametrize("kind, message", [
    ("missing", "no link key at"),
    ("short", "holds 8 bytes, at least 32"),
    ("open", "open to other users (mode 0644): chmod 600"),
])
def test_a_bad_key_file_stops_the_link_at_start(kind: str, message: str) -> None:
    r = scenario(kind)
    assert r["returncode"] == 2 and message in r["stderr"], r["stderr"]
