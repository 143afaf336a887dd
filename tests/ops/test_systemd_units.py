"""The systemd units in deploy/ pass ``systemd-analyze verify`` without a single message, name
only units that exist, start the right processes per computer; deploy/install.sh installs them
into a temporary root; deploy/multicast-route.sh routes multicast (in a private netns)."""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import stat
import subprocess
import sys

import pytest

from cabletow import nodes

REPO = pathlib.Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
INSTALL = DEPLOY / "install.sh"
DEFAULT_PREFIX = "/opt/cabletow"
TARGETS = ("quadruped", "quadrotor", "sim")

UNIT_FILES = sorted(p.name for p in [*DEPLOY.glob("*.service"), *DEPLOY.glob("*.target")])
LINKS = tuple(nodes.LINK_PROCESSES.values()) + tuple(nodes.INTERFACE_PROCESSES.values())
"""Each robot's link and the A1's motor link: on the robot computers only (a simulation host has
one bus, and its plant reads LOW_CMD)."""
INSTANCES = [f"cabletow@{p}.service" for p in nodes.CONTROL_PROCESSES + LINKS]
OPTIONAL_DROPINS = sorted((DEPLOY / "optional").glob("*.conf"))


def systemd_analyze() -> str:
    exe = shutil.which("systemd-analyze")
    if not exe:
        pytest.fail("systemd-analyze is not installed: it comes with Debian's `systemd` package "
                    "(apt-get install -y systemd); the Makefile's test target installs it")
    return exe


def verify(paths: list[pathlib.Path]) -> str:
    """stdout+stderr of ``systemd-analyze verify``; "" means no warning at all."""
    r = subprocess.run([systemd_analyze(), "verify", *map(str, paths)], capture_output=True,
                       text=True, timeout=120, env={**os.environ, "SYSTEMD_LOG_COLOR": "0"})
    out = (r.stdout + r.stderr).strip()
    if r.returncode != 0 and not out:
        out = f"exit status {r.returncode}"
    return out


def cabletow_executable() -> str:
    """An existing cabletow (verify insists that ExecStart= binaries exist)."""
    exe = pathlib.Path(sys.executable).parent / "cabletow"
    return str(exe) if exe.exists() else (shutil.which("cabletow") or sys.executable)


def stage(dest: pathlib.Path, dropins: list[pathlib.Path] = ()) -> pathlib.Path:
    """deploy/'s units (and instance drop-ins) in ``dest``, install paths made real."""
    dest.mkdir(parents=True, exist_ok=True)
    subst = [(f"{DEFAULT_PREFIX}/venv/bin/cabletow", cabletow_executable()),
             (f"{DEFAULT_PREFIX}/deploy/", f"{DEPLOY}/")]
    for src in [*DEPLOY.glob("*.service"), *DEPLOY.glob("*.target"), *DEPLOY.glob("cabletow@*.service.d/*.conf")]:
        rel = src.relative_to(DEPLOY)
        text = src.read_text()
        for old, new in subst:
            text = text.replace(old, new)
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        (dest / rel).write_text(text)
    for d in dropins:
        (dest / "cabletow@.service.d").mkdir(exist_ok=True)
        shutil.copy(d, dest / "cabletow@.service.d" / d.name)
    return dest


@pytest.fixture(scope="module", params=["robot", "sim-host"])
def staged(request, tmp_path_factory) -> pathlib.Path:
    """Two configurations: the units as shipped; with the optional drop-ins installed."""
    dropins = OPTIONAL_DROPINS if request.param == "sim-host" else []
    return stage(tmp_path_factory.mktemp(request.param) / "system", dropins)


# -- systemd-analyze verify ----------------------------------------------------------------------

def test_systemd_analyze_is_installed() -> None:
    systemd_analyze()


@pytest.mark.parametrize("unit", UNIT_FILES + INSTANCES)
def test_unit_verifies_without_any_message(staged: pathlib.Path, unit: str) -> None:
    out = verify([staged / unit])
    assert out == "", f"systemd-analyze verify {unit}:\n{out}"


def test_verify_does_report_mistakes(tmp_path: pathlib.Path) -> None:
    """The check above is not vacuous: a bad key, a missing binary, a missing dependency show."""
    d = stage(tmp_path / "system")
    unit = d / "cabletow-recorder.service"
    unit.write_text(unit.read_text().replace("KillSignal=SIGINT", "KillSignal=SIGINT\nKillSignall=SIGINT"))
    assert "Unknown key" in verify([unit])
    tmpl = d / "cabletow@.service"
    tmpl.write_text(tmpl.read_text().replace(cabletow_executable(), "/nonexistent/cabletow"))
    assert "not executable" in verify([d / "cabletow@quadruped_mpc.service"])
    (d / "cabletow-multicast-route.service").unlink()
    assert "cabletow-multicast-route.service" in verify([d / "cabletow-sim-plant.service"])


# -- what the units say --------------------------------------------------------------------------

def parse_unit(path: pathlib.Path) -> dict[str, dict[str, list[str]]]:
    """section -> key -> values (repeated keys accumulate, like systemd's list settings)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = out.setdefault(line[1:-1], {})
            continue
        key, _, value = line.partition("=")
        assert section is not None, f"{path}: {line!r} outside a section"
        section.setdefault(key.strip(), []).append(value.strip())
    return out


def words(unit: dict, section: str, key: str) -> list[str]:
    return [w for v in unit.get(section, {}).get(key, []) for w in v.split()]


def one(unit: dict, section: str, key: str) -> str | None:
    values = unit.get(section, {}).get(key, [])
    return values[-1] if values else None


def test_every_unit_named_exists() -> None:
    shipped = set(UNIT_FILES) | set(INSTANCES)
    files = [*(DEPLOY / u for u in UNIT_FILES), *DEPLOY.glob("cabletow@*.service.d/*.conf")]
    for path in files:
        unit = parse_unit(path)
        for key in ("Wants", "Requires", "BindsTo", "PartOf", "After", "Before", "Conflicts"):
            for name in words(unit, "Unit", key):
                if name.startswith("cabletow"):
                    assert name in shipped, f"{path.name}: {key}={name} is not in deploy/"


def test_targets_start_each_computers_processes() -> None:
    want = {
        "cabletow-quadruped.target": {f"cabletow@{p}.service" for p in nodes.QUADRUPED_PROCESSES}
        | {"cabletow@quadruped_link.service", "cabletow@unitree_link.service"},
        "cabletow-quadrotor.target": {f"cabletow@{p}.service" for p in nodes.QUADROTOR_PROCESSES}
        | {"cabletow@quadrotor_link.service"},
        "cabletow-sim.target": {f"cabletow@{p}.service" for p in nodes.CONTROL_PROCESSES}
        | {"cabletow-sim-plant.service"},
    }
    for target, members in want.items():
        unit = parse_unit(DEPLOY / target)
        members = members | {"cabletow-recorder.service", "cabletow-multicast-route.service"}
        assert set(words(unit, "Unit", "Wants")) == members, target
        assert words(unit, "Install", "WantedBy") == ["multi-user.target"], target


def test_members_are_part_of_their_targets() -> None:
    expected = {p: {"cabletow-quadruped.target", "cabletow-sim.target"} for p in nodes.QUADRUPED_PROCESSES}
    expected |= {p: {"cabletow-quadrotor.target", "cabletow-sim.target"} for p in nodes.QUADROTOR_PROCESSES}
    expected |= {link: {f"cabletow-{side}.target"} for side, link in nodes.LINK_PROCESSES.items()}
    expected["unitree_link"] = {"cabletow-quadruped.target"}
    dirs = {d.name for d in DEPLOY.glob("cabletow@*.service.d")}
    assert dirs == {f"cabletow@{p}.service.d" for p in nodes.CONTROL_PROCESSES + LINKS}
    for proc, targets in expected.items():
        role = parse_unit(DEPLOY / f"cabletow@{proc}.service.d" / "10-role.conf")
        assert set(words(role, "Unit", "PartOf")) == targets, proc
        assert one(role, "Service", "CPUSchedulingPriority") and one(role, "Service", "CPUAffinity"), proc
    assert set(words(parse_unit(DEPLOY / "cabletow-recorder.service"), "Unit", "PartOf")) == {
        f"cabletow-{t}.target" for t in TARGETS}
    assert words(parse_unit(DEPLOY / "cabletow-sim-plant.service"), "Unit", "PartOf") == ["cabletow-sim.target"]


def test_control_template_settings() -> None:
    u = parse_unit(DEPLOY / "cabletow@.service")
    s = "Service"
    assert one(u, s, "Type") == "notify" and one(u, s, "NotifyAccess") == "main"
    assert 0 < float(one(u, s, "WatchdogSec")) <= 5
    assert one(u, s, "Restart") == "on-failure" and one(u, s, "RestartSec")
    assert one(u, "Unit", "StartLimitIntervalSec") and one(u, "Unit", "StartLimitBurst")
    assert one(u, s, "EnvironmentFile") == "/etc/cabletow/cabletow.env"
    assert one(u, s, "ExecStart") == f"{DEFAULT_PREFIX}/venv/bin/cabletow run %i"
    assert one(u, s, "CPUSchedulingPolicy") == "fifo" and one(u, s, "User") == "cabletow"
    assert "cabletow-multicast-route.service" in words(u, "Unit", "Requires")
    assert "cabletow-multicast-route.service" in words(u, "Unit", "After")


def test_recorder_and_sim_plant_settings() -> None:
    rec = parse_unit(DEPLOY / "cabletow-recorder.service")
    # The recorder sends no sd_notify (cabletow/mcaplog/recorder.py): Type=simple, no watchdog.
    assert one(rec, "Service", "Type") == "simple" and one(rec, "Service", "WatchdogSec") is None
    assert one(rec, "Service", "KillSignal") == "SIGINT"
    assert float(one(rec, "Service", "TimeoutStopSec")) >= 15
    assert "cabletow run recorder --out" in one(rec, "Service", "ExecStart")
    sim = parse_unit(DEPLOY / "cabletow-sim-plant.service")
    assert one(sim, "Service", "ExecStart").startswith(f"{DEFAULT_PREFIX}/venv/bin/cabletow run sim_plant")
    route = parse_unit(DEPLOY / "cabletow-multicast-route.service")
    assert one(route, "Service", "Type") == "oneshot" and one(route, "Service", "RemainAfterExit") == "yes"


def test_example_env_file_has_every_setting() -> None:
    keys = {ln.split("=", 1)[0] for ln in (DEPLOY / "cabletow.env").read_text().splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")}
    assert {"LCM_DEFAULT_URL", "CABLETOW_ROBOT_ID", "CABLETOW_LOG_DIR", "CABLETOW_CLOCK",
            "CABLETOW_LCM_IFACE", "CABLETOW_LINK_PEER", "CABLETOW_LINK_BIND"} <= keys
    # every robot bus stays on its computer: the robots meet only through their links
    assert env_values(DEPLOY / "cabletow.env")["LCM_DEFAULT_URL"].endswith("ttl=0")


def test_links_get_the_key_as_a_credential() -> None:
    for link in nodes.LINK_PROCESSES.values():
        role = parse_unit(DEPLOY / f"cabletow@{link}.service.d" / "10-role.conf")
        assert one(role, "Service", "LoadCredential") == "link.key:/etc/cabletow/link.key", link


# -- install.sh ----------------------------------------------------------------------------------

def install(root: pathlib.Path, *args: str) -> subprocess.CompletedProcess:
    r = subprocess.run(["sh", str(INSTALL), "--root", str(root), *args], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


def env_values(path: pathlib.Path) -> dict[str, str]:
    return dict(ln.split("=", 1) for ln in path.read_text().splitlines()
                if ln.strip() and not ln.lstrip().startswith("#"))


@pytest.mark.parametrize("target", TARGETS)
def test_install_into_a_temporary_root(tmp_path: pathlib.Path, target: str) -> None:
    r = install(tmp_path, "--no-venv", target)
    system = tmp_path / "etc/systemd/system"
    for name in UNIT_FILES:
        assert (system / name).is_file(), name
        assert (system / name).read_text() == (DEPLOY / name).read_text(), name
    for proc in nodes.CONTROL_PROCESSES + LINKS:
        assert (system / f"cabletow@{proc}.service.d/10-role.conf").is_file(), proc
    key = tmp_path / "etc/cabletow/link.key"
    assert not key.exists() and (("WARNING: no" in r.stdout) == (target != "sim"))
    no_rt = system / "cabletow@.service.d/90-no-realtime.conf"
    sim_clock = system / "cabletow@.service.d/80-sim-clock.conf"
    assert no_rt.is_file() == (target == "sim") and sim_clock.is_file() == (target == "sim")
    link = system / "multi-user.target.wants" / f"cabletow-{target}.target"
    assert link.is_symlink(), r.stdout + r.stderr
    assert os.readlink(link).endswith(f"/etc/systemd/system/cabletow-{target}.target")
    env = env_values(tmp_path / "etc/cabletow/cabletow.env")
    assert env["CABLETOW_ROBOT_ID"] == target
    assert env["CABLETOW_CLOCK"] == ("sim" if target == "sim" else "host")
    assert (tmp_path / "etc/sysusers.d/cabletow.conf").is_file()
    for script in ("multicast-route.sh", "lcm-spy.sh"):
        mode = (tmp_path / "opt/cabletow/deploy" / script).stat().st_mode
        assert mode & stat.S_IXUSR, script
    assert (tmp_path / "opt/cabletow/deploy/README.md").is_file()
    assert "skipping systemctl daemon-reload" in r.stdout
    assert not (tmp_path / "opt/cabletow/venv").exists()


def test_install_keeps_env_file_and_switches_realtime(tmp_path: pathlib.Path) -> None:
    install(tmp_path, "--no-venv", "sim")
    env = tmp_path / "etc/cabletow/cabletow.env"
    env.write_text(env.read_text() + "CABLETOW_LCM_IFACE=wlan0\n")
    dropin = tmp_path / "etc/systemd/system/cabletow@.service.d/90-no-realtime.conf"
    assert dropin.is_file()
    r = install(tmp_path, "--no-venv", "--rt", "quadruped")
    assert "keeping the existing" in r.stdout
    assert env_values(env)["CABLETOW_LCM_IFACE"] == "wlan0"
    assert not dropin.exists()
    assert not (tmp_path / "etc/systemd/system/cabletow@.service.d/80-sim-clock.conf").exists()


def test_install_prefix_is_written_into_the_units(tmp_path: pathlib.Path) -> None:
    install(tmp_path, "--no-venv", "--prefix", "/srv/ct", "quadrotor")
    system = tmp_path / "etc/systemd/system"
    assert "ExecStart=/srv/ct/venv/bin/cabletow run %i" in (system / "cabletow@.service").read_text()
    assert "/srv/ct/deploy/multicast-route.sh add" in (system / "cabletow-multicast-route.service").read_text()
    assert (tmp_path / "srv/ct/deploy/multicast-route.sh").is_file()
    assert DEFAULT_PREFIX not in (tmp_path / "srv/ct/deploy/lcm-spy.sh").read_text()


def test_installed_units_verify(tmp_path: pathlib.Path) -> None:
    """What install.sh wrote passes verify too (prefix pointed at a place whose binaries exist)."""
    prefix = tmp_path / "prefix"
    root = tmp_path / "root"
    install(root, "--no-venv", "--prefix", str(prefix), "sim")
    (prefix / "venv/bin").mkdir(parents=True)
    (prefix / "venv/bin/cabletow").symlink_to(cabletow_executable())
    (prefix / "deploy").symlink_to(root / str(prefix).lstrip("/") / "deploy")
    system = root / "etc/systemd/system"
    units = [system / n for n in UNIT_FILES] + [system / n for n in INSTANCES]
    out = verify(units)
    assert out == "", out


def test_install_dry_run_changes_nothing(tmp_path: pathlib.Path) -> None:
    root = tmp_path / "root"
    r = subprocess.run(["sh", str(INSTALL), "--dry-run", "--root", str(root), "quadruped"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "-m venv" in r.stdout and "pip install" in r.stdout and "enable cabletow-quadruped.target" in r.stdout
    assert not root.exists() or not any(root.rglob("*"))


def test_install_rejects_unknown_target(tmp_path: pathlib.Path) -> None:
    r = subprocess.run(["sh", str(INSTALL), "--root", str(tmp_path), "--no-venv", "rover"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "unknown target" in r.stderr


# -- multicast-route.sh --------------------------------------------------------------------------

@pytest.mark.netns
@pytest.mark.needs("netns")
def test_multicast_route_script_in_private_netns() -> None:
    script = DEPLOY / "multicast-route.sh"
    probe = (f"ip route del 224.0.0.0/4 dev lo; "
             f"CABLETOW_LCM_IFACE=lo {script} add && {script} add && ip route show 224.0.0.0/4 && "
             f"ip link show lo && {script} del && {script} del && echo AFTER && ip route show 224.0.0.0/4")
    r = subprocess.run(["unshare", "-rn", "sh", "-c", probe], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    before, after = r.stdout.split("AFTER")
    assert re.search(r"^224\.0\.0\.0/4 dev lo", before, re.M)
    assert "MULTICAST" in before
    assert "224.0.0.0/4" not in after


def test_install_link_key_makes_a_private_random_key_once(tmp_path: pathlib.Path) -> None:
    install(tmp_path, "--no-venv", "--link-key", "quadruped")
    key = tmp_path / "etc/cabletow/link.key"
    text = key.read_text().strip()
    assert stat.S_IMODE(key.stat().st_mode) == 0o600
    assert len(bytes.fromhex(text)) == 32
    from cabletow.shells.robot_link import load_key
    assert load_key(key) == bytes.fromhex(text)
    r = install(tmp_path, "--no-venv", "--link-key", "quadrotor")
    assert "keeping the existing" in r.stdout and key.read_text().strip() == text
    other = tmp_path / "other"
    install(other, "--no-venv", "--link-key", "quadrotor")
    assert (other / "etc/cabletow/link.key").read_text().strip() != text
