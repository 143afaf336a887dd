"""sim_plant: the MuJoCo world standing in for both robots (see cabletow/sim/service.py)."""

from cabletow.sim.service import main

if __name__ == "__main__":
    raise SystemExit(main())
