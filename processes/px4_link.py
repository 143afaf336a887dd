"""px4_link: the quadrotor's MAVLink link to PX4 over LCM (see cabletow/shells/px4_link.py)."""

import sys

from cabletow.shells import px4_link as shell


def main(argv: list[str] | None = None) -> int:
    return shell.main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
