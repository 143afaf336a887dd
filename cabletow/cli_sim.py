"""``cabletow sim``: the whole stack in simulation (see :mod:`cabletow.launcher`)."""

from __future__ import annotations

import datetime
import sys

import click

_EPILOG = """\b
KEY=VALUE pairs may follow --set or stand alone (--set link.delay_ms=50 link.loss=0.1).
Keys: scenario keys (payload.mass, goal.x, observer.enabled, ...: the sim plant's scenario;
observer.* also reach both observers), NODE.PARAM (e.g. quadruped_mpc.mpc.horizon_n=12), and for
--split link.delay_ms, link.jitter_ms, link.loss (default 5 ms, 2 ms, 0.01), link.backend.

\b
Exit status: 0 the run reached --duration with every process up; 1 a process failed
(startup timeout, start limit hit, plant or recorder died); 2 bad command line or no
network-namespace support; 130 interrupted (Ctrl-C / SIGTERM: the log is still finished
and summarised, interrupted=true).
"""


@click.command("sim", epilog=_EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("args", nargs=-1, metavar="[SCENARIO] [KEY=VALUE ...]")
@click.option("--duration", type=float, default=None, help="sim seconds (default: the scenario's)")
@click.option("--lockstep/--realtime", default=True, show_default=True,
              help="lockstep: physics waits for each tick's commands (reproducible); "
                   "realtime: wall-clock pacing like hardware")
@click.option("--log", "log_path", type=click.Path(dir_okay=False), default=None,
              help="MCAP log (default logs/<scenario>-<YYYYmmdd-HHMMSS>.mcap)")
@click.option("--summary", "summary_path", type=click.Path(dir_okay=False), default=None,
              help="summary JSON (default <log>.summary.json)")
@click.option("--set", "sets", multiple=True, metavar="KEY=VALUE", help="override a parameter (repeatable)")
@click.option("--fault", "faults", multiple=True, metavar="SPEC",
              help="inject a fault: kill:P@T, stop:P@T1-T2, drop|delay|corrupt:CH:X@T1-T2, nan:CH@T, "
                   "mavlink-loss@T1-T2, push:FX,FY,FZ:DUR@T; with --split forge|replay:CH@T1-T2 (repeatable)")
@click.option("--split", is_flag=True, help="each robot in its own network namespace, their robot links joined by an emulated Wi-Fi (root)")
@click.option("--viewer", is_flag=True, help="open MuJoCo's viewer on the sim plant (needs a display)")
@click.option("--seed", type=int, default=None, help="seed of the scenario's noise and of the message faults")
@click.option("--processes", default=None, metavar="A,B[@SIDE],...",
              help="control processes to launch (default: all seven); SIDE = quadruped|quadrotor for --split")
def sim_command(args: tuple[str, ...], duration: float | None, lockstep: bool, log_path: str | None,
                summary_path: str | None, sets: tuple[str, ...], faults: tuple[str, ...], split: bool,
                viewer: bool, seed: int | None, processes: str | None) -> None:
    """Launch the sim plant, every process of both robots and the recorder as separate OS
    processes over LCM in a private network namespace; show progress; print and write the
    summary."""
    from cabletow.launcher.run import LaunchError, launch
    from cabletow.launcher.settings import ConfigError, build_config, preflight, warn

    scenario = "indoor"
    pairs = list(sets)
    positional = [a for a in args if "=" not in a]
    pairs += [a for a in args if "=" in a]
    if len(positional) > 1:
        raise click.UsageError(f"one SCENARIO expected, got {' '.join(positional)}")
    if positional:
        scenario = positional[0]
    if log_path is None:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        log_path = f"logs/{scenario}-{stamp}.mcap"
    try:
        cfg = build_config(scenario, duration_s=duration, lockstep=lockstep, log_path=log_path,
                           summary_path=summary_path, sets=pairs, faults=faults, split=split,
                           viewer=viewer, seed=seed, processes=processes)
        preflight(cfg)
    except ConfigError as exc:
        raise click.UsageError(str(exc)) from None
    for w in cfg.warnings:
        warn(w)
    try:
        result = launch(cfg)
    except LaunchError as exc:
        click.echo(f"cabletow sim: {exc}", err=True)
        sys.exit(2)
    sys.exit(result.exit_code)
