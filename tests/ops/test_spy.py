"""``cabletow spy``: the jar of LCM types holds a class for every struct in lcmtypes/, is cached
and rebuilt when its inputs change, and lcm-spy (under Xvfb) finds every one of them."""

from __future__ import annotations

import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

from cabletow import cli_spy
from cabletow.runtime import netns

REPO = pathlib.Path(__file__).resolve().parents[2]
LCMTYPES = REPO / "lcmtypes"


def structs() -> set[str]:
    """Fully qualified names of every struct in lcmtypes/*.lcm, counted from the files."""
    out = set()
    for src in sorted(LCMTYPES.glob("*.lcm")):
        text = re.sub(r"//[^\n]*|/\*.*?\*/", "", src.read_text(), flags=re.S)
        pkg = re.search(r"^\s*package\s+([\w.]+)\s*;", text, re.M)
        for name in re.findall(r"^\s*struct\s+(\w+)", text, re.M):
            out.add(f"{pkg.group(1)}.{name}" if pkg else name)
    assert out, f"no structs in {LCMTYPES}"
    return out


def require(tool: str, install: str) -> str:
    exe = shutil.which(tool)
    if not exe:
        pytest.fail(f"`{tool}` is not installed: {install} (the Makefile's test target installs it)")
    return exe


def cabletow_argv() -> list[str]:
    exe = pathlib.Path(sys.executable).parent / "cabletow"
    if exe.exists():
        return [str(exe)]
    return [sys.executable, "-c", "from cabletow.cli import main; main()"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> pathlib.Path:
    return tmp_path_factory.mktemp("cabletow-cache")


@pytest.fixture(scope="module")
def jar(cache: pathlib.Path) -> cli_spy.TypesJar:
    require("javac", "apt-get install -y openjdk-17-jdk-headless")
    return cli_spy.build_jar(cache=cache)


def test_package_ships_the_same_lcm_sources() -> None:
    shipped = {p.name: p.read_text() for p in cli_spy.lcm_sources()}
    assert shipped == {p.name: p.read_text() for p in LCMTYPES.glob("*.lcm")}


def test_jar_has_a_class_for_every_struct(jar: cli_spy.TypesJar, cache: pathlib.Path) -> None:
    assert jar.path.is_file() and jar.path.is_relative_to(cache)
    assert set(jar.classes) == structs()
    assert jar.built


def test_jar_is_cached(jar: cli_spy.TypesJar, cache: pathlib.Path) -> None:
    again = cli_spy.build_jar(cache=cache)
    assert not again.built and again.path == jar.path and again.classes == jar.classes


def test_key_changes_with_sources_and_lcm_version(tmp_path: pathlib.Path, monkeypatch) -> None:
    for src in LCMTYPES.glob("*.lcm"):
        shutil.copy(src, tmp_path / src.name)
    sources = cli_spy.lcm_sources(tmp_path)
    lcm_jar = cli_spy.find_lcm_jar()
    key = cli_spy.build_key(sources, lcm_jar)
    assert cli_spy.build_key(sources, lcm_jar) == key
    first = sources[0]
    first.write_text(first.read_text() + "\n// edited\n")
    edited = cli_spy.build_key(sources, lcm_jar)
    assert edited != key
    monkeypatch.setattr(cli_spy, "lcm_version", lambda: "9.9.9")
    assert cli_spy.build_key(sources, lcm_jar) not in (key, edited)


def test_cli_build_only_prints_jar_and_count(jar: cli_spy.TypesJar, cache: pathlib.Path) -> None:
    r = subprocess.run([*cabletow_argv(), "spy", "--build-only"], capture_output=True,
                       text=True, timeout=120, env={**os.environ, "CABLETOW_CACHE": str(cache)})
    assert r.returncode == 0, r.stderr
    path, count = r.stdout.strip().splitlines()
    assert path == str(jar.path)
    assert count == f"{len(structs())} LCM type classes"


def test_cli_lists_spy() -> None:
    from click.testing import CliRunner

    from cabletow.cli import main
    out = CliRunner().invoke(main, ["--help"])
    assert out.exit_code == 0 and re.search(r"^\s+spy\s", out.output, re.M), out.output


def test_missing_javac_is_a_clear_error(tmp_path: pathlib.Path, monkeypatch) -> None:
    real_which = shutil.which
    monkeypatch.setattr(cli_spy.shutil, "which", lambda n, *a, **k: None if n in ("java", "javac") else real_which(n, *a, **k))
    monkeypatch.delenv("JAVA_HOME", raising=False)
    with pytest.raises(cli_spy.SpyError, match="needs Java"):
        cli_spy.build_jar(cache=tmp_path)


def test_lcm_spy_under_xvfb_finds_every_type(jar: cli_spy.TypesJar, cache: pathlib.Path) -> None:
    """Run `cabletow spy` for a few seconds in a virtual X server; lcm-spy prints
    "Found N LCM types" once it has scanned the CLASSPATH."""
    xvfb_run = require("xvfb-run", "apt-get install -y xvfb xauth")
    require("java", "apt-get install -y openjdk-17-jdk")
    argv = [xvfb_run, "-a", "-s", "-screen 0 1024x768x24", *cabletow_argv(), "spy"]
    if netns.available():  # keep lcm-spy's multicast socket inside a private network namespace
        argv = netns.in_private_netns(argv)
    env = {**os.environ, "CABLETOW_CACHE": str(cache), "LCM_DEFAULT_URL": "udpm://239.255.76.67:7667?ttl=0"}
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env, start_new_session=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 90
        found = None
        while found is None and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            found = next((m for m in map(re.compile(r"Found (\d+) LCM types").search, list(lines)) if m), None)
        time.sleep(2.0)  # the window is up and lcm-spy is listening: it must still be running
        alive = proc.poll() is None
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)  # the session we started: xvfb-run, Xvfb, the JVM
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=15)
        reader.join(timeout=5)
    text = "".join(lines)
    assert found is not None, f"lcm-spy did not report its types:\n{text[-3000:]}"
    assert int(found.group(1)) == len(structs()), text[-3000:]
    assert alive, f"lcm-spy exited early:\n{text[-3000:]}"
    assert "cabletow-lcmtypes" not in "".join(ln for ln in lines if "ClassDiscoverer" in ln or "jar:" in ln)
    assert "Exception" not in "".join(ln for ln in lines if "ClassDiscoverer" not in ln and "jar:" not in ln
                                      and "class:" not in ln), text[-3000:]
