"""px4_link's process (the MAVLink shell, cabletow/shells/px4_link.py) and the stack as real processes."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

from cabletow.runtime import netns
from cabletow.shells import px4_link as shell

REPO = pathlib.Path(__file__).resolve().parents[2]


def test_px4_link_process_help_lists_the_autopilot_option(capsys):
    with pytest.raises(SystemExit) as exc:
        shell.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for opt in ("--autopilot", "--bind", "--clock", "--no-lockstep", "--set", "--params-json", "--lcm-url"):
        assert opt in text


def test_cabletow_run_px4_link_help():
    out = subprocess.run([str(pathlib.Path(sys.executable).parent / "cabletow"), "run", "px4_link", "--help"],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0 and "--autopilot" in out.stdout


def test_address_parsing():
    assert shell._host_port("10.0.0.2:14580") == ("10.0.0.2", 14580)
    assert shell._host_port(":14540") == ("0.0.0.0", 14540)
    with pytest.raises(Exception):
        shell._host_port("nonsense")
    assert shell._is_loopback("127.0.0.1") and not shell._is_loopback("10.0.0.2")


@pytest.mark.netns
@pytest.mark.needs("netns")
def test_stack_as_processes_takes_off_in_lockstep():
    """sim_plant (lockstep) + px4_link + quadrotor_observer + quadrotor_mpc over UDP multicast in
    a private network namespace: 8 s of sim, the quadrotor takes off to its flight height."""
    cmd = netns.in_private_netns([sys.executable, "-m", "tests.quadrotor_stack.multiprocess_run", "8"])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"\nmulti-process: {res['sim_s']:.2f} s sim in {res['wall_s']:.1f} s wall, final p = {res['final_p']}, "
          f"{res['solved_commands']} solved commands, lockstep timeouts {res['lockstep_timeouts']}")
    assert res["plant_rc"] == 0 and res["sim_s"] > 7.9
    assert res["final_p"][2] == pytest.approx(1.4, abs=0.05)
    assert res["solved_commands"] > 400
    assert all(v == 0 for v in res["exceptions"].values())


def test_node_and_addresses_from_the_command_line():
    ap = shell.parser()
    sim = shell.node_from_args(ap.parse_args([]))
    assert sim.params.link.use_autopilot_time is True
    host = shell.node_from_args(ap.parse_args(["--clock", "host", "--set", "link.hover_throttle=0.55"]))
    assert host.params.link.use_autopilot_time is False and host.params.link.hover_throttle == 0.55
    forced = shell.node_from_args(ap.parse_args(["--clock", "host", "--set", "link.use_autopilot_time=true"]))
    assert forced.params.link.use_autopilot_time is True
    assert shell.bind_address(ap.parse_args([])) == ("127.0.0.1", 14540)
    assert shell.bind_address(ap.parse_args(["--autopilot", "10.213.0.1:14580"])) == ("0.0.0.0", 14540)
    assert shell.bind_address(ap.parse_args(["--autopilot", "127.0.0.1:14580"])) == ("127.0.0.1", 14540)
    assert shell.bind_address(ap.parse_args(["--bind", "10.0.0.3:15000"])) == ("10.0.0.3", 15000)
