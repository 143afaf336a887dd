"""Start `cabletow run sim_plant` alone (real time) and probe it over LCM and MAVLink.

Run inside a private netns by test_service.py; prints a JSON report.
"""

import json
import subprocess
import sys
import time

import lcm
from pymavlink import mavutil

from cabletow.runtime.runner import DEFAULT_LCM_URL


def main() -> None:
    lc = lcm.LCM(DEFAULT_LCM_URL)
    counts: dict[str, int] = {}
    lc.subscribe(".*", lambda c, d: counts.__setitem__(c, counts.get(c, 0) + 1)).set_queue_capacity(100_000)
    mav = mavutil.mavlink_connection("udpin:127.0.0.1:14540", source_system=255)
    plant = subprocess.Popen([sys.executable, "-m", "processes.sim_plant", "indoor"])
    heartbeat = None
    deadline = time.monotonic() + 40
    while time.monotonic() < deadline and (heartbeat is None or counts.get("LOW_STATE", 0) < 200):
        lc.handle_timeout(20)
        msg = mav.recv_match(type="HEARTBEAT", blocking=False)
        if msg is not None:
            heartbeat = msg
    plant.terminate()
    rc = plant.wait(timeout=20)
    print(json.dumps({"counts": counts, "rc": rc,
                      "autopilot": heartbeat.autopilot if heartbeat else None,
                      "type": heartbeat.type if heartbeat else None}))


if __name__ == "__main__":
    main()
