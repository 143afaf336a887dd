"""quadrotor_link: the quadrotor's end of the signed robot-to-robot link (see cabletow/shells/robot_link.py)."""

import sys

from cabletow.shells import robot_link as shell


def main(argv: list[str] | None = None) -> int:
    return shell.main("quadrotor_link", argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
