"""Regenerate the Python bindings of ``lcmtypes/*.lcm`` with ``lcm-gen`` (the lcm wheel's).

The bindings are committed under ``cabletow/msgs/`` together with a copy of each ``.lcm``
source (``cabletow/msgs/lcm/``, needed at run time for MCAP schemas and the lcm-spy jar);
``tests/test_lcmgen.py`` regenerates them into a temporary folder and fails when the
committed ones are out of date. Run ``python -m cabletow.lcmgen`` after editing a ``.lcm``.
"""

from __future__ import annotations

import filecmp
import pathlib
import shutil
import subprocess
import sys
import tempfile

REPO = pathlib.Path(__file__).resolve().parent.parent
LCMTYPES_DIR = REPO / "lcmtypes"
MSGS_DIR = pathlib.Path(__file__).resolve().parent / "msgs"


def lcm_gen_executable() -> str:
    exe = pathlib.Path(sys.executable).parent / "lcm-gen"
    if exe.exists():
        return str(exe)
    found = shutil.which("lcm-gen")
    if not found:
        raise FileNotFoundError("lcm-gen not found (it ships with the `lcm` wheel)")
    return found


def generate(out_dir: pathlib.Path, lcmtypes_dir: pathlib.Path = LCMTYPES_DIR) -> pathlib.Path:
    """Generate bindings + source copies into ``out_dir/msgs``; return that folder."""
    sources = sorted(lcmtypes_dir.glob("*.lcm"))
    if not sources:
        raise FileNotFoundError(f"no .lcm files in {lcmtypes_dir}")
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(
            [lcm_gen_executable(), "-p", "--ppath", tmp, *map(str, sources)],
            check=True, capture_output=True, text=True,
        )
        generated = pathlib.Path(tmp) / "cabletow" / "msgs"
        target = out_dir / "msgs"
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(generated, target)
    (target / "lcm").mkdir()
    for src in sources:
        shutil.copy2(src, target / "lcm" / src.name)
    return target


def differences(a: pathlib.Path, b: pathlib.Path) -> list[str]:
    """Relative paths that differ between two generated trees (ignoring __pycache__)."""
    out: list[str] = []

    def walk(cmp: filecmp.dircmp, prefix: str) -> None:
        out.extend(prefix + n for n in cmp.left_only + cmp.right_only if n != "__pycache__")
        out.extend(prefix + n for n in cmp.diff_files)
        for name, sub in cmp.subdirs.items():
            if name != "__pycache__":
                walk(sub, prefix + name + "/")

    walk(filecmp.dircmp(a, b, ignore=["__pycache__"]), "")
    return out


def main() -> None:
    generate(MSGS_DIR.parent)
    print(f"regenerated {MSGS_DIR}")


if __name__ == "__main__":
    main()
