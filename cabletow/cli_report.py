"""``cabletow report LOG [--out DIR] [--json]``: metrics and plots for a recorded run."""

from __future__ import annotations

import json

import click


@click.command("report")
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Write the PNG plots and index.html into this directory (prints their paths).")
@click.option("--json", "as_json", is_flag=True,
              help="Print the summary computed from the log as JSON (CONTRACTS.md summary keys).")
def report_command(log: str, out_dir: str | None, as_json: bool) -> None:
    """Plots (PNG) and metrics for the run recorded in LOG.

    Without options the summary is printed as a table; --json prints it as JSON; --out DIR
    writes the plots and an index.html page and prints their paths (with --json too, the JSON
    goes to stdout and the paths to stderr).
    """
    from cabletow import summary as S
    from cabletow.cli_log import usable_log

    usable_log(log, allow_unfinished=True)  # the summary of what an unfinished log holds
    try:
        data = S.collect(log)
        summary = S.compute(data)
        if out_dir is not None:
            from cabletow.report import make_report
            for p in make_report(log, out_dir, data=data, summary=summary):
                click.echo(str(p), err=as_json)
    except Exception as exc:  # noqa: BLE001 - a broken log is reported, not traced back
        raise click.ClickException(f"{log}: {type(exc).__name__}: {exc}") from None
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    elif out_dir is None:
        click.echo(S.format_table(summary))
