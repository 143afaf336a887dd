"""The committed LCM bindings must match what lcm-gen makes of lcmtypes/ today."""

import pathlib

from cabletow import lcmgen


def test_committed_bindings_are_up_to_date(tmp_path: pathlib.Path) -> None:
    fresh = lcmgen.generate(tmp_path)
    stale = lcmgen.differences(fresh, lcmgen.MSGS_DIR)
    assert not stale, f"cabletow/msgs is out of date with lcmtypes/ ({stale}); run python -m cabletow.lcmgen"


def test_every_struct_starts_with_utime_and_seq_and_comments_every_field() -> None:
    sources = sorted(lcmgen.LCMTYPES_DIR.glob("*.lcm"))
    assert len(sources) >= 12
    for src in sources:
        body = src.read_text().split("{", 1)[1].rsplit("}", 1)[0]
        fields = [ln.strip() for ln in body.splitlines() if ln.strip() and not ln.strip().startswith("//")]
        assert fields[0].startswith("int64_t utime;"), src.name
        assert fields[1].startswith("int64_t seq;"), src.name
        for ln in fields:
            if ln.endswith(";") and not ln.split()[0].endswith("_t"):
                raise AssertionError(f"{src.name}: field without a comment: {ln}")
            assert "//" in ln or ln.split()[0].endswith("_t"), f"{src.name}: {ln}"
