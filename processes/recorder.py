"""recorder: every LCM channel into one MCAP file (see cabletow/mcaplog)."""

from cabletow.mcaplog.recorder import main

if __name__ == "__main__":
    raise SystemExit(main())
