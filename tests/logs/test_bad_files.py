"""Every `cabletow` command that reads a log, on a file that is not one: a text file, an empty
file and a truncated recording. Each says in one line what is wrong and what to do, exits
non-zero, and never shows a traceback; the commands made to read unfinished logs (info,
recover, report) read what is intact."""

from __future__ import annotations

import pathlib

import pytest
from click.testing import CliRunner

from cabletow.cli import main as cli
from tests.logs.test_tools import write_log


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, pathlib.Path]:
    tmp = tmp_path_factory.mktemp("bad")
    text, empty, good = tmp / "notes.txt", tmp / "empty.mcap", tmp / "good.mcap"
    text.write_text("not a log at all\n")
    empty.write_bytes(b"")
    write_log(good, n=2000)
    truncated = tmp / "cut.mcap"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    return {"text": text, "empty": empty, "truncated": truncated}


COMMANDS = {
    "replay": lambda f, tmp: ["replay", str(f)],
    "report": lambda f, tmp: ["report", str(f), "--json"],
    "log info": lambda f, tmp: ["log", "info", str(f)],
    "log recover": lambda f, tmp: ["log", "recover", str(f), str(tmp / "fixed.mcap")],
    "log export json": lambda f, tmp: ["log", "export", str(f), str(tmp / "out.json.mcap"), "--format", "json"],
    "log export lcmlog": lambda f, tmp: ["log", "export", str(f), str(tmp / "out.lcmlog"), "--format", "lcmlog"],
    "log diff": lambda f, tmp: ["log", "diff", str(f), str(f)],
    "play": lambda f, tmp: ["play", str(f), "--speed", "0"],
}
READS_UNFINISHED = {"report", "log info", "log recover"}
WHAT = {"text": "not an MCAP log", "empty": "empty file, not an MCAP log",
        "truncated": "truncated or unfinished MCAP log"}


@pytest.mark.parametrize("kind", ["text", "empty", "truncated"])
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_bad_file_is_one_line_and_a_non_zero_exit(files, tmp_path, command, kind) -> None:
    result = CliRunner().invoke(cli, COMMANDS[command](files[kind], tmp_path))
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    if kind == "truncated" and command in READS_UNFINISHED:
        assert result.exit_code == 0, result.output  # it reads what is intact
        return
    assert result.exit_code != 0
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and WHAT[kind] in lines[0] and str(files[kind]) in lines[0], result.output
    if kind == "truncated":
        assert "cabletow log recover" in lines[0]
    assert not (tmp_path / "fixed.mcap").exists()  # recover wrote nothing from a non-log


def test_an_unexpected_error_in_any_command_is_one_line(monkeypatch, files) -> None:
    from cabletow.mcaplog import tools

    def broken(*a, **k):
        raise RuntimeError("disk on fire")
    monkeypatch.setattr(tools, "format_info", broken)
    good = files["truncated"].with_name("good.mcap")
    result = CliRunner().invoke(cli, ["log", "info", str(good)])
    assert result.exit_code == 1
    assert result.output.strip() == "cabletow: error: RuntimeError: disk on fire (CABLETOW_DEBUG=1 shows the traceback)"
