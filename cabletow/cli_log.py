"""``cabletow log ...`` and ``cabletow play``: the log tools on the command line."""

from __future__ import annotations

import json
import sys

import click

from cabletow.mcaplog import tools
from cabletow.mcaplog.check import LogFileError, check_log

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"


def usable_log(path: str, allow_unfinished: bool = False) -> str:
    """``path``, or a one-line error (exit 1) saying what is wrong with it and what to do."""
    try:
        check_log(path, allow_unfinished=allow_unfinished)
    except LogFileError as exc:
        raise click.ClickException(str(exc)) from None
    return path


@click.group("log", help="Inspect, repair, compare and convert MCAP logs.")
def log_group() -> None:
    pass


@log_group.command("info", help="Channels, types, counts, rates, duration and the run's parameters.")
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def info_command(log: str, as_json: bool) -> None:
    usable_log(log, allow_unfinished=True)  # an unfinished log: the counts of its intact chunks
    try:
        d = tools.info(log)
    except Exception as exc:  # noqa: BLE001 - report, don't trace back
        raise click.ClickException(f"{log}: {exc}") from None
    click.echo(json.dumps(d, indent=2) if as_json else tools.format_info(d))


@log_group.command("export", help="Convert to JSON-encoded MCAP (what Foxglove opens) or an LCM event log "
                                   "(what lcm-logplayer plays).")
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["mcap-json", "json", "lcmlog"]), required=True,
              help="mcap-json (alias json): an MCAP file whose messages are JSON, with JSON schemas "
                   "that carry each field's unit and frame (name OUT *.mcap); lcmlog: LCM event log.")
def export_command(log: str, out: str, fmt: str) -> None:
    fn = tools.export_lcmlog if fmt == "lcmlog" else tools.export_json
    usable_log(log)
    try:
        rep = fn(log, out)
    except Exception as exc:  # noqa: BLE001
        raise click.ClickException(f"export failed: {type(exc).__name__}: {exc}") from None
    click.echo(rep.text())


@log_group.command("recover", help="Make a readable, indexed MCAP out of a truncated or unfinished (*.part) one.")
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.argument("out", type=click.Path(dir_okay=False))
def recover_command(log: str, out: str) -> None:
    usable_log(log, allow_unfinished=True)
    try:
        rep = tools.recover(log, out)
    except Exception as exc:  # noqa: BLE001
        raise click.ClickException(f"recover failed: {type(exc).__name__}: {exc}") from None
    click.echo(rep.text())


@log_group.command("diff", help="Exit 0 only if A and B hold the same channels and payloads in the same order.")
@click.argument("a", type=click.Path(exists=True, dir_okay=False))
@click.argument("b", type=click.Path(exists=True, dir_okay=False))
@click.option("--per-channel", is_flag=True,
              help="Compare each channel's order only, not how channels interleave.")
def diff_command(a: str, b: str, per_channel: bool) -> None:
    for path in (a, b):
        try:
            check_log(path)
        except LogFileError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(2)
    try:
        res = tools.diff(a, b, per_channel=per_channel)
    except Exception as exc:  # noqa: BLE001
        click.echo(f"diff failed: {type(exc).__name__}: {exc}", err=True)
        sys.exit(2)
    if res.equal:
        click.echo(res.message)
        return
    click.echo(f"logs differ ({res.a_count} vs {res.b_count} messages): {res.message}")
    sys.exit(1)


@click.command("play", help="Republish a log onto LCM with its original timing (for lcm-spy and live tools).")
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--speed", type=float, default=1.0, show_default=True,
              help="Time scale; 2 = twice as fast, 0 = as fast as possible.")
@click.option("--lcm-url", default=DEFAULT_URL, show_default=True, help="LCM URL to publish on.")
@click.option("--channel", "channels", multiple=True, help="Only these channels (repeatable).")
def play_command(log: str, speed: float, lcm_url: str, channels: tuple[str, ...]) -> None:
    if speed < 0:
        raise click.BadParameter("must be >= 0", param_hint="--speed")
    usable_log(log)
    try:
        rep = tools.play(log, lcm_url, speed=speed, channels=list(channels) or None)
    except KeyboardInterrupt:
        click.echo("interrupted")
        sys.exit(130)
    except Exception as exc:  # noqa: BLE001
        raise click.ClickException(f"play failed: {type(exc).__name__}: {exc}") from None
    click.echo(f"published {rep.messages} messages, log span {rep.log_span_s:.3f} s "
               f"in {rep.wall_s:.3f} s (max late {rep.max_late_s * 1e3:.1f} ms)")
