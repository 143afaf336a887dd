"""The ``cabletow`` command (see CONTRACTS.md). Every subcommand has ``--help``."""

from __future__ import annotations

import importlib
import json
import os
import sys

import click


class _Commands(click.Group):
    """The command group; an unexpected error in any command is one line, not a traceback
    (``CABLETOW_DEBUG=1`` lets the traceback through)."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise
        except Exception as exc:  # noqa: BLE001 - the one place that turns a crash into a message
            if os.environ.get("CABLETOW_DEBUG"):
                raise
            click.echo(f"cabletow: error: {type(exc).__name__}: {exc} "
                       "(CABLETOW_DEBUG=1 shows the traceback)", err=True)
            ctx.exit(1)


@click.group(cls=_Commands, context_settings={"help_option_names": ["-h", "--help"]})
def main() -> None:
    """cabletow: a quadruped and a quadrotor towing one payload (observer-based distributed MPC)."""


@main.command(context_settings={"ignore_unknown_options": True, "allow_extra_args": True,
                                 "help_option_names": []})
@click.argument("process")
@click.pass_context
def run(ctx: click.Context, process: str) -> None:
    """Run one PROCESS on its own (what the systemd units call). Extra options, --help
    included, go to it."""
    if process in ("-h", "--help"):
        from cabletow import nodes
        click.echo(ctx.get_help())
        click.echo(f"\nProcesses: sim_plant, recorder, {', '.join(nodes.product_nodes())}")
        return
    try:
        mod = importlib.import_module(f"processes.{process}")
    except ModuleNotFoundError:
        from cabletow import nodes
        if process not in nodes.REGISTRY:
            raise click.UsageError(f"unknown process {process!r}") from None
        sys.exit(nodes.run(process, list(ctx.args)))
    sys.exit(mod.main(list(ctx.args)))


@main.command()
@click.argument("log", type=click.Path(exists=True, dir_okay=False))
@click.option("--node", "node_names", multiple=True, help="replay only this node (repeatable)")
def replay(log: str, node_names: tuple[str, ...]) -> None:
    """Re-run nodes on the inputs recorded in LOG; exit 0 only if their outputs match."""
    from cabletow.cli_log import usable_log
    from cabletow.replay import replay as do_replay
    usable_log(log)
    results = list(do_replay(log, list(node_names) or None))
    if not results:
        click.echo("no replayable nodes in this log", err=True)
        sys.exit(2)
    failed = False
    for r in results:
        if r.ok:
            click.echo(f"{r.node}: OK ({r.steps} steps, {r.compared} messages identical)")
        else:
            failed = True
            click.echo(f"{r.node}: MISMATCH after {r.steps} steps")
            for m in r.mismatches[:1]:
                click.echo(str(m))
            if r.compared == 0:
                click.echo("  (no recorded outputs to compare)")
    sys.exit(1 if failed else 0)


@main.command()
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None, help="write the figures here")
@click.option("--only", multiple=True, help="run only these entries (prefix match)")
def bench(json_path: str | None, only: tuple[str, ...]) -> None:
    """The benchmark suite: p50/p99 of every hot path (CONTRACTS.md)."""
    from cabletow.bench import run_all
    results = run_all(list(only) or None, progress=lambda s: click.echo(s, err=True))
    for name, entry in results.items():
        click.echo(f"{name:45s} p50={entry.get('p50')!s:>10} p99={entry.get('p99')!s:>10} {entry.get('unit', '')}")
    if json_path:
        with open(json_path, "w") as f:
            json.dump(results, f, indent=2)


def _attach_optional() -> None:
    """Subcommands that live in their own modules."""
    for module, attr in (("cabletow.cli_log", "log_group"), ("cabletow.cli_log", "play_command"),
                         ("cabletow.cli_sim", "sim_command"), ("cabletow.cli_report", "report_command"),
                         ("cabletow.cli_spy", "spy_command"), ("cabletow.cli_campaign", "campaign_command"),
                         ("cabletow.cli_params", "params_command"), ("cabletow.cli_calibrate", "calibrate_group")):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:
                continue
            raise
        main.add_command(getattr(mod, attr))


_attach_optional()
