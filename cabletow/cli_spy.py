"""``cabletow spy``: lcm-spy that decodes every cabletow channel.

lcm-spy (Java, shipped in the ``lcm`` wheel) decodes a channel only if a Java class of its type
is on the CLASSPATH. This command builds, once, a jar of all cabletow LCM types -- ``lcm-gen -j``
on the ``.lcm`` sources shipped inside the package (``cabletow/msgs/lcm/*.lcm``, so it works from
an installed package too), ``javac -cp lcm.jar``, packed with :mod:`zipfile` -- and then runs the
wheel's lcm-spy with that jar on the CLASSPATH.

The jar is cached under ``$CABLETOW_CACHE/lcm-spy/`` (default ``$XDG_CACHE_HOME/cabletow`` or
``~/.cache/cabletow``) with a name that hashes the ``.lcm`` sources, the lcm version and lcm.jar,
so editing a type or upgrading lcm rebuilds it.

Needs a Java runtime and compiler (``java`` and ``javac``, JDK 8 or newer; the GUI needs a
non-headless JRE and a display). Nothing else in cabletow needs Java.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import zipfile

import click

PACKAGE_DIR = pathlib.Path(__file__).resolve().parent
LCM_SOURCES_DIR = PACKAGE_DIR / "msgs" / "lcm"
JAVA_HINT = ("cabletow spy needs Java (java and javac, JDK 8 or newer), e.g. "
             "`apt-get install openjdk-17-jdk` (the GUI needs the non-headless JRE)")


class SpyError(click.ClickException):
    """A missing tool or a failed build step, reported without a traceback."""


# -- locating lcm's tools ------------------------------------------------------------------------

def _lcm_roots() -> list[pathlib.Path]:
    """Where the lcm wheel (or a system install) keeps ``bin/`` and ``share/java/``."""
    roots: list[pathlib.Path] = []
    try:
        import lcm  # the wheel lays out site-packages/{lcm,bin,share}
        roots.append(pathlib.Path(lcm.__file__).resolve().parent.parent)
    except ImportError:  # pragma: no cover - lcm is a dependency
        pass
    roots += [pathlib.Path(sys.prefix), pathlib.Path(sys.executable).resolve().parent.parent,
              pathlib.Path("/usr/local"), pathlib.Path("/usr")]
    out: list[pathlib.Path] = []
    for r in roots:
        if r not in out:
            out.append(r)
    return out


def find_lcm_gen() -> pathlib.Path:
    """``lcm-gen``: next to the Python executable, in the lcm wheel, or on PATH."""
    candidates = [pathlib.Path(sys.executable).parent / "lcm-gen"]
    candidates += [root / "bin" / "lcm-gen" for root in _lcm_roots()]
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    found = shutil.which("lcm-gen")
    if found:
        return pathlib.Path(found)
    raise SpyError("lcm-gen not found (it ships with the `lcm` wheel: pip install lcm)")


def find_lcm_jar() -> pathlib.Path:
    """``lcm.jar``: the wheel's ``share/java/lcm.jar`` (or a system one)."""
    for root in _lcm_roots():
        for c in (root / "share" / "java" / "lcm.jar", root / "bin" / "lcm.jar"):
            if c.is_file():
                return c
    raise SpyError("lcm.jar not found (it ships with the `lcm` wheel under share/java/)")


def find_lcm_spy() -> pathlib.Path | None:
    """The wheel's ``lcm-spy`` shell script (it adds jchart2d etc. and honours CLASSPATH)."""
    for root in _lcm_roots():
        c = root / "bin" / "lcm-spy"
        if c.is_file() and os.access(c, os.X_OK):
            try:
                if c.read_bytes()[:64].startswith(b"#!/bin/sh"):
                    return c
            except OSError:
                continue
    return None


def lcm_version() -> str:
    try:
        from importlib.metadata import version
        return version("lcm")
    except Exception:  # noqa: BLE001 - a system lcm without metadata
        return "unknown"


def _java_tool(name: str) -> str:
    found = shutil.which(name)
    if not found:
        java_home = os.environ.get("JAVA_HOME")
        if java_home and (pathlib.Path(java_home) / "bin" / name).is_file():
            return str(pathlib.Path(java_home) / "bin" / name)
        raise SpyError(f"`{name}` not found. {JAVA_HINT}")
    return found


# -- the jar -------------------------------------------------------------------------------------

def cache_dir() -> pathlib.Path:
    base = os.environ.get("CABLETOW_CACHE")
    if base:
        return pathlib.Path(base).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (pathlib.Path(xdg) if xdg else pathlib.Path.home() / ".cache") / "cabletow"


def lcm_sources(sources_dir: pathlib.Path = LCM_SOURCES_DIR) -> list[pathlib.Path]:
    sources = sorted(sources_dir.glob("*.lcm"))
    if not sources:
        raise SpyError(f"no .lcm files in {sources_dir}")
    return sources


def build_key(sources: list[pathlib.Path], lcm_jar: pathlib.Path) -> str:
    """Hash of everything the jar depends on: the type sources, lcm's version, lcm.jar."""
    h = hashlib.sha256()
    h.update(f"lcm {lcm_version()}\n".encode())
    h.update(hashlib.sha256(lcm_jar.read_bytes()).digest())
    for src in sources:
        h.update(src.name.encode() + b"\0")
        h.update(hashlib.sha256(src.read_bytes()).digest())
    return h.hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class TypesJar:
    path: pathlib.Path
    classes: tuple[str, ...]
    """Fully qualified names of the top-level LCM type classes in the jar."""
    built: bool
    """False when the cached jar was reused."""


def jar_classes(path: pathlib.Path) -> tuple[str, ...]:
    with zipfile.ZipFile(path) as zf:
        return tuple(sorted(n[:-6].replace("/", ".") for n in zf.namelist()
                            if n.endswith(".class") and "$" not in n))


def build_jar(sources_dir: pathlib.Path = LCM_SOURCES_DIR, cache: pathlib.Path | None = None,
              force: bool = False, log=None) -> TypesJar:
    """The jar of all LCM types, built into the cache unless an up-to-date one is there."""
    sources = lcm_sources(sources_dir)
    lcm_jar = find_lcm_jar()
    out_dir = (cache or cache_dir()) / "lcm-spy"
    target = out_dir / f"cabletow-lcmtypes-{build_key(sources, lcm_jar)}.jar"
    if target.is_file() and not force:
        try:
            return TypesJar(target, jar_classes(target), built=False)
        except zipfile.BadZipFile:
            pass  # a damaged cache entry: rebuild it
    javac = _java_tool("javac")
    lcm_gen = find_lcm_gen()
    if log:
        log(f"building {target.name} from {len(sources)} .lcm files (lcm {lcm_version()})")
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cabletow-spy-") as tmp:
        src_dir, cls_dir = pathlib.Path(tmp, "java"), pathlib.Path(tmp, "classes")
        cls_dir.mkdir()
        _check([str(lcm_gen), "-j", "--jpath", str(src_dir), *map(str, sources)], "lcm-gen -j")
        java_files = sorted(str(p) for p in src_dir.rglob("*.java"))
        if not java_files:
            raise SpyError("lcm-gen -j produced no Java sources")
        _check([javac, "-nowarn", "-encoding", "UTF-8", "-cp", str(lcm_jar), "-d", str(cls_dir),
                *java_files], "javac")
        part = target.with_name(target.name + f".{os.getpid()}.part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("META-INF/MANIFEST.MF", "Manifest-Version: 1.0\r\nCreated-By: cabletow spy\r\n\r\n")
            for cls in sorted(cls_dir.rglob("*.class")):
                zf.write(cls, cls.relative_to(cls_dir).as_posix())
        os.replace(part, target)
    for old in out_dir.glob("cabletow-lcmtypes-*.jar"):
        if old != target:
            old.unlink(missing_ok=True)
    return TypesJar(target, jar_classes(target), built=True)


def _check(argv: list[str], what: str) -> None:
    r = subprocess.run(argv, capture_output=True, text=True)
    if r.returncode != 0:
        raise SpyError(f"{what} failed (exit {r.returncode}):\n{r.stdout}{r.stderr}".rstrip())


# -- running lcm-spy -----------------------------------------------------------------------------

def spy_argv(types_jar: pathlib.Path, lcm_url: str | None) -> tuple[list[str], dict[str, str]]:
    """The command line and environment that run lcm-spy with ``types_jar`` on the CLASSPATH."""
    env = dict(os.environ)
    env["CLASSPATH"] = os.pathsep.join(p for p in (str(types_jar), env.get("CLASSPATH", "")) if p)
    args = ["--title", "cabletow"]
    if lcm_url:
        args += ["--lcm-url", lcm_url]
    script = find_lcm_spy()
    if script is not None:
        return [str(script), *args], env
    # No launcher script: the same as it does (lcm.jar plus whatever sits beside it).
    lcm_jar = find_lcm_jar()
    jars = [str(lcm_jar)] + [str(p) for p in sorted(lcm_jar.parent.glob("*.jar")) if p != lcm_jar]
    cp = os.pathsep.join([*jars, env["CLASSPATH"]])
    return [_java_tool("java"), "-Djava.net.preferIPv4Stack=true", "-ea", "-cp", cp, "lcm.spy.Spy",
            *args], env


@click.command("spy")
@click.option("--build-only", is_flag=True, help="build (or find) the types jar, print its path and class count")
@click.option("--rebuild", is_flag=True, help="rebuild the jar even if the cached one is up to date")
@click.option("--lcm-url", default=lambda: os.environ.get("LCM_DEFAULT_URL"), show_default="$LCM_DEFAULT_URL",
              help="LCM provider URL to listen on")
def spy_command(build_only: bool, rebuild: bool, lcm_url: str | None) -> None:
    """lcm-spy decoding every cabletow channel (needs Java: java and javac).

    Builds a jar of all cabletow LCM types once (cached under $CABLETOW_CACHE or
    ~/.cache/cabletow, rebuilt when a .lcm file or the lcm version changes), then runs the
    lcm wheel's lcm-spy with it on the CLASSPATH.
    """
    jar = build_jar(force=rebuild, log=lambda s: click.echo(s, err=True))
    if build_only:
        click.echo(str(jar.path))
        click.echo(f"{len(jar.classes)} LCM type classes")
        return
    _java_tool("java")
    argv, env = spy_argv(jar.path, lcm_url)
    click.echo(f"lcm-spy with {len(jar.classes)} cabletow types ({jar.path})", err=True)
    sys.stdout.flush()
    sys.stderr.flush()
    # Replace this process, so stopping `cabletow spy` by its pid stops the JVM.
    os.execvpe(argv[0], argv, env)
