"""``cabletow calibrate ...``: calibrations that anyone can rerun against the sim's ground truth."""

from __future__ import annotations

import json
import time

import click


def _radii(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise click.BadParameter(f"{text!r}: comma-separated radii in metres expected") from None
    if len(values) < 2:
        raise click.BadParameter("at least two candidate radii are needed")
    return values


@click.group("calibrate")
def calibrate_group() -> None:
    """Calibrations of the stack's model parameters against the sim plant's ground truth."""


@calibrate_group.command("rolling-radius")
@click.option("--seconds", type=float, default=14.0, show_default=True, help="sim seconds of each run")
@click.option("--settle", "settle_s", type=float, default=4.0, show_default=True,
              help="the bias is averaged from here [s] to the end of the run")
@click.option("--candidates", default="0,0.005,0.01,0.015,0.02", show_default=True,
              help="candidate rolling radii [m], comma-separated")
@click.option("--refine", type=click.IntRange(0, 5), default=1, show_default=True,
              help="extra runs at the fitted radius, each narrowing the bracket")
@click.option("--with-creep", is_flag=True,
              help="keep the estimator's creep state (default: frozen, to calibrate the rolling model alone)")
@click.option("--json", "as_json", is_flag=True, help="print the result as JSON")
def rolling_radius_command(seconds: float, settle_s: float, candidates: str, refine: int,
                           with_creep: bool, as_json: bool) -> None:
    """The estimator's rolling_radius_m: the radius where its forward-velocity bias crosses zero.

    One deterministic in-process closed loop of the quadruped stack per candidate (indoor,
    towing alone at 0.3 m/s), its BASE_STATE velocity against the plant's ground truth."""
    from cabletow.sim.rolling_calibration_run import RunConfig, calibrate, to_dict
    radii = _radii(candidates)
    try:
        config = RunConfig(seconds=seconds, settle_s=settle_s, freeze_creep=not with_creep)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None
    start = time.monotonic()

    def progress(r) -> None:
        click.echo(f"  radius {r.radius_m:.5f} m: bias {r.bias.mean_m_s * 1000:+.2f} mm/s "
                   f"({r.wall_s:.0f} s)", err=True)

    result = calibrate(radii, config, refine=refine, progress=progress)
    wall = time.monotonic() - start
    if as_json:
        click.echo(json.dumps({**to_dict(result), "wall_s": wall}, indent=2))
        return
    c = result.config
    click.echo(f"rolling-radius calibration: {c.scenario}, {c.speed_m_s:g} m/s, window {c.settle_s:g}-"
               f"{c.seconds:g} s, creep state {'frozen' if c.freeze_creep else 'on'}")
    click.echo(f"{'radius [m]':>11} {'bias [mm/s]':>12} {'rms [mm/s]':>11} {'speed [m/s]':>12}")
    for r in sorted(result.runs, key=lambda r: r.radius_m):
        click.echo(f"{r.radius_m:11.5f} {r.bias.mean_m_s * 1000:+12.2f} {r.bias.rms_m_s * 1000:11.1f} "
                   f"{r.bias.true_speed_m_s:12.3f}")
    click.echo(f"zero crossing: {result.radius_m:.4f} m (candidates alone: {result.grid_radius_m:.4f} m); "
               f"{len(result.runs)} runs, {wall:.0f} s")
