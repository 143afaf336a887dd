"""The golden logs of the replay regression suite, and how to regenerate them.

Each golden log is a short in-process lockstep run (:class:`cabletow.sim.closed_loop.ClosedLoop`)
recorded to MCAP with every node's parameters. The replay tests re-run each node on the
recorded inputs and require identical output bytes, so any change to a controller's numbers
fails them with a field-by-field diff. Regenerating is a deliberate step, after reviewing why
the outputs changed:

    .venv/bin/python -m tests.replay.golden          # rewrites tests/replay/data/*.mcap
"""

from __future__ import annotations

import pathlib
import sys

from cabletow import nodes
from cabletow.sim import scenarios as S
from cabletow.sim.closed_loop import ClosedLoop
from cabletow.sim.full_stack import ORDER, FullStack

DATA = pathlib.Path(__file__).parent / "data"

GOLDEN: dict[str, dict] = {
    # The quadruped stack starting to tow (no quadrotor: it does not wait for the formation).
    "quadruped_tow": {
        "scenario": "indoor", "seconds": 1.5,
        "nodes": {"quadruped_estimator": {}, "quadruped_observer": {},
                  "quadruped_mpc": {"mission": {"formation_timeout_s": 0.3}}, "quadruped_wbc": {}},
    },
    # Both robots: the quadrotor arms and takes off while the quadruped waits for it.
    "full_stack_takeoff": {
        "scenario": "indoor", "seconds": 3.5, "full_stack": True,
        "nodes": {n: {} for n in ORDER},  # px4_link too: its MAVLink traffic is logged (PX4_MAVLINK_*)
    },
}


def record(name: str, path: pathlib.Path) -> pathlib.Path:
    spec = GOLDEN[name]
    if spec.get("full_stack"):
        cl = FullStack(spec["scenario"], record=str(path))
    else:
        stack = [nodes.build(n, p) for n, p in spec["nodes"].items()]
        cl = ClosedLoop(S.scenario(spec["scenario"]), stack, record=str(path))
    try:
        cl.run(spec["seconds"])
    finally:
        cl.close()
    return path


def main(argv: list[str]) -> int:
    DATA.mkdir(exist_ok=True)
    for name in argv or list(GOLDEN):
        out = record(name, DATA / f"{name}.mcap")
        print(f"wrote {out} ({out.stat().st_size / 1024:.0f} KiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
