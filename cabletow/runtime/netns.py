"""Private network namespaces for multi-process runs, so no packet leaves the sandbox.

``in_private_netns(argv)`` returns a command line that runs ``argv`` in a fresh user+network
namespace (``unshare -rn``) with loopback up and multicast routed on it, which is what LCM's
``udpm://239.255.76.67:7667?ttl=0`` needs. Parallel runs in their own namespaces cannot hear
each other.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess

SETUP = "ip link set lo up && ip route add 224.0.0.0/4 dev lo"


def available() -> bool:
    """True if this host can create a private network namespace."""
    if not shutil.which("unshare") or not shutil.which("ip"):
        return False
    r = subprocess.run(["unshare", "-rn", "sh", "-c", SETUP], capture_output=True)
    return r.returncode == 0


def in_private_netns(argv: list[str]) -> list[str]:
    """``argv`` wrapped to run in a new network namespace with multicast on loopback."""
    return ["unshare", "-rn", "sh", "-c", f"{SETUP} && exec {shlex.join(argv)}"]


def inside_private_netns() -> bool:
    """Heuristic used by the launcher: only loopback exists here."""
    try:
        return sorted(os.listdir("/sys/class/net")) == ["lo"]
    except OSError:
        return False
