"""Every summary key the code produces is documented in docs/summary.md."""

from __future__ import annotations

import pathlib
import re

from cabletow import summary as S
from tests.replay.golden import DATA

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "summary.md"


def documented() -> list[re.Pattern]:
    """One pattern per key named in the table's first column (``<X>`` a placeholder, ``.a``
    shorthand for the same prefix)."""
    patterns = []
    for line in DOC.read_text().splitlines():
        if not line.startswith("| `"):
            continue
        names = re.findall(r"`([^`]+)`", line.split("|")[1])
        prefix = ""
        for name in names:
            if name.startswith(".") and prefix:
                name = prefix + name[1:]
            prefix = name.rsplit(".", 1)[0] + "." if "." in name else ""
            patterns.append(re.compile("^" + re.sub(r"<[^>]+>", r"[^.]+", re.escape(name).replace(r"\<", "<")
                                                   .replace(r"\>", ">")).replace(r"\*", ".*") + "$"))
    return patterns


def test_every_key_of_a_real_summary_is_documented() -> None:
    keys = set(S.summarize(str(DATA / "full_stack_takeoff.mcap"))) | set(S.known_keys())
    patterns = documented()
    missing = sorted(k for k in keys if not any(p.match(k) for p in patterns))
    assert not missing, f"not in docs/summary.md: {missing}"
    assert len(patterns) > 60
