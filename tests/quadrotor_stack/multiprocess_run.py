"""The quadrotor stack as four OS processes over LCM (run inside a private netns):
sim_plant (lockstep, no quadruped controller) + px4_link + quadrotor_observer + quadrotor_mpc.

python -m tests.quadrotor_stack.multiprocess_run SIM_SECONDS  -> prints one JSON line.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

from cabletow.runtime.bus import Bus

from cabletow import msgs
from cabletow.runtime.runner import DEFAULT_LCM_URL

STACK = ("px4_link", "quadrotor_observer", "quadrotor_mpc")


def main(seconds: float) -> None:
    lc = Bus(DEFAULT_LCM_URL)
    status: dict[str, msgs.node_status_t] = {}
    truth: list[tuple[float, list[float]]] = []
    commands: list[int] = []

    def on_status(c, d):
        m = msgs.node_status_t.decode(d)
        status[m.process] = m

    def on_truth(c, d):
        m = msgs.ground_truth_t.decode(d)
        q = next(b for b in m.bodies if b.name == "quadrotor")
        truth.append((m.utime / 1e6, list(q.p)))

    lc.subscribe("STATUS_.*", on_status).set_queue_capacity(10_000)
    lc.subscribe("GROUND_TRUTH", on_truth).set_queue_capacity(100_000)
    lc.subscribe("QUADROTOR_COMMAND", lambda c, d: commands.append(msgs.quadrotor_command_t.decode(d).source)
                 ).set_queue_capacity(100_000)
    procs = [subprocess.Popen([sys.executable, "-m", "processes.px4_link"]),
             *[subprocess.Popen([sys.executable, "-m", "cabletow.nodes", name]) for name in STACK[1:]]]
    deadline = time.monotonic() + 60
    while not set(STACK) <= set(status) and time.monotonic() < deadline:
        lc.handle_timeout(100)
    wall = time.monotonic()
    plant = subprocess.Popen([sys.executable, "-m", "processes.sim_plant", "--lockstep",
                              "--duration", str(seconds), "--no-wait-low-cmd",
                              "--set", "cable.quadrotor.length=5.0"])
    while plant.poll() is None:
        lc.handle_timeout(50)
    wall = time.monotonic() - wall
    for _ in range(20):
        lc.handle_timeout(20)
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(timeout=20)
    out = {
        "plant_rc": plant.returncode, "wall_s": wall, "sim_s": truth[-1][0] if truth else 0.0,
        "final_p": truth[-1][1] if truth else None, "solved_commands": commands.count(0),
        "exceptions": {k: int(v.exceptions) for k, v in status.items()},
        "lockstep_timeouts": {k: int(v.lockstep_timeouts) for k, v in status.items()},
        "fallback": {k: v.fallback for k, v in status.items()},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main(float(sys.argv[1]))
