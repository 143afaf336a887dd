"""unitree_link: the A1's low-level UDP protocol to and from LCM (see cabletow/unitree/udp.py)."""

import sys

from cabletow.unitree import udp


def main(argv: list[str] | None = None) -> int:
    return udp.main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
