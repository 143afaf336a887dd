"""``cabletow campaign SPEC --out DIR``: many randomized full missions (see :mod:`cabletow.campaign`)."""

from __future__ import annotations

import sys
from pathlib import Path

import click


@click.command("campaign")
@click.argument("spec_path", metavar="SPEC", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="campaign folder: campaign.json, index.html, runs/<id>/ (rerun the same command to resume)")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="missions at once on this machine (default: one per two cores)")
@click.option("--ray", "ray_address", default=None, metavar="ADDRESS",
              help="submit the runs as tasks to a Ray cluster (host:port, or auto); needs cabletow[cluster]")
def campaign_command(spec_path: str, out_dir: str, workers: int | None, ray_address: str | None) -> None:
    """Run the missions SPEC describes, each a full `cabletow sim` (every process, its own
    network namespace, lockstep), and judge each against the spec's criteria.

    \b
    An interrupted campaign (Ctrl-C, a lost node) resumes with the same command: finished
    runs are kept, the rest run. Exit status: 0 every run finished (passed or not), 1 the
    campaign could not go on, 2 a bad spec (nothing ran), 130 interrupted.
    """
    from tqdm import tqdm

    from cabletow.campaign.run import CampaignError, Progress, default_workers, execute, prepare
    from cabletow.campaign.spec import SpecError, load

    try:
        spec = load(spec_path)
    except SpecError as exc:
        click.echo(f"cabletow campaign: {exc}", err=True)
        sys.exit(2)
    if workers is not None and ray_address is not None:
        raise click.UsageError("--workers and --ray exclude each other (Ray places the runs)")
    try:
        plans, finished = prepare(spec, Path(out_dir))
    except CampaignError as exc:
        click.echo(f"cabletow campaign: {exc}", err=True)
        sys.exit(1)
    where = f"Ray cluster {ray_address}" if ray_address else f"{workers or default_workers()} worker(s)"
    click.echo(f"campaign {spec_path}: {len(plans)} runs, {len(finished)} already finished; "
               f"running {len(plans) - len(finished)} on {where}", err=True)
    bar = tqdm(total=len(plans), initial=len(finished), unit="run", dynamic_ncols=True, file=sys.stderr)

    def shown(_entry: dict, p: Progress) -> None:
        bar.update(1)
        bar.set_postfix(passed=p.passed, failed=p.failed, errors=p.errors)

    try:
        doc = execute(spec, out_dir, workers=workers, ray_address=ray_address, on_result=shown)
    except KeyboardInterrupt:
        bar.close()
        click.echo("\ncabletow campaign: interrupted; rerun the same command to resume", err=True)
        sys.exit(130)
    except CampaignError as exc:
        bar.close()
        click.echo(f"cabletow campaign: {exc}", err=True)
        sys.exit(1)
    bar.close()
    rate = "–" if doc["pass_rate"] is None else f"{100 * doc['pass_rate']:.1f} %"
    click.echo(f"{doc['finished']} runs: {doc['passed']} passed, {doc['failed']} failed, "
               f"{doc['errors']} errors (pass rate {rate})")
    click.echo(f"campaign: {out_dir}/campaign.json\npage: {out_dir}/index.html")
