"""What machine a log was recorded on: the ``cabletow.machine`` metadata record of every log.

Floating-point results depend on the CPU's vector units (AVX2 or AVX-512 kernels in numpy,
OpenBLAS, Eigen inside pinocchio, MuJoCo) and on each package's release, so a golden log says
where it was made; ``cabletow log info`` prints it beside the run's parameters.
"""

from __future__ import annotations

import functools
import importlib.metadata
import platform
import sys

MACHINE_METADATA = "cabletow.machine"

PACKAGES = ("numpy", "scipy", "osqp", "pin", "mujoco", "casadi", "lcm", "mcap", "pymavlink", "cabletow")
"""Distributions whose release can change a controller's or the plant's numbers."""

SIMD_FLAGS = ("sse4_2", "avx", "avx2", "fma", "f16c", "avx512f", "avx512dq", "avx512bw", "avx512vl",
              "avx512_vnni", "amx_tile", "asimd", "sve")
"""CPU flags that select numerical kernels (x86 and Arm)."""


@functools.cache
def machine_record() -> dict[str, str]:
    """python, platform, cpu model, SIMD flags present, and ``<package>`` = version."""
    model, flags = _cpu()
    rec = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpu": model,
        "cpu_flags": " ".join(f for f in SIMD_FLAGS if f in flags),
    }
    for name in PACKAGES:
        try:
            rec[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            rec[name] = "not installed"
    return rec


def _cpu() -> tuple[str, set[str]]:
    """(model name, flags) from /proc/cpuinfo; the platform's processor name where there is none."""
    model, flags = "", set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "Model") and not model:
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = set(value.split())
    except OSError:
        pass
    return model or platform.processor() or platform.machine(), flags
