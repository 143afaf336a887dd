"""``python -m cabletow.nodes NAME [options]``: run registered node NAME over LCM (what the
launcher starts for a node without a shell of its own in ``processes/``)."""

import sys

from cabletow.nodes import run

if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit("usage: python -m cabletow.nodes NAME [options]")
    sys.exit(run(sys.argv[1], sys.argv[2:]))
