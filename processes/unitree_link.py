"""unitree_link: the A1's low-level UDP protocol to and from LCM (see cabletow/shells/unitree_link.py)."""

import sys

from cabletow.shells import unitree_link as shell


def main(argv: list[str] | None = None) -> int:
    return shell.main(argv)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
