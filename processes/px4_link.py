"""px4_link: the quadrotor's MAVLink link to PX4 over LCM (see cabletow/quadrotor/mavlink_udp.py)."""

import sys

from cabletow.quadrotor import mavlink_udp


def main(argv: list[str] | None = None) -> int:
    return mavlink_udp.main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
