"""quadrotor_link: the quadrotor's end of the signed robot-to-robot link (see cabletow/robot_link/udp.py)."""

import sys

from cabletow.robot_link import udp


def main(argv: list[str] | None = None) -> int:
    return udp.main("quadrotor_link", argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
