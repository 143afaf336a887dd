"""``cabletow params [PROCESS] [--markdown]``: the parameter reference, from the declarations."""

from __future__ import annotations

import importlib
import textwrap

import click

SIM_PLANT = "sim_plant"
"""The sim plant's parameters are the scenario's keys (``--set payload.mass=2.5``)."""


def sections(process: str | None = None) -> dict[str, object]:
    """Process name -> its default parameters (every product node, then the sim plant's
    scenario), or only ``process``'s."""
    from cabletow import nodes
    from cabletow.sim.scenarios import Scenario
    out: dict[str, object] = {}
    for name in nodes.product_nodes():
        entry = nodes.REGISTRY[name]
        out[name] = getattr(importlib.import_module(entry.module), entry.params_class)()
    out[SIM_PLANT] = Scenario()
    if process is None:
        return out
    if process not in out:
        raise click.UsageError(f"unknown process {process!r}; known: {', '.join(out)}")
    return {process: out[process]}


def reference_markdown() -> str:
    """The page ``docs/parameters.md`` holds."""
    from cabletow.params.aliases import ALIASES
    from cabletow.params.reference import markdown
    return markdown(sections(), ALIASES)


def _text(name: str, group: object) -> str:
    from cabletow.params.reference import rows
    lines = [name]
    for r in rows(group):
        tun = " (tunable)" if r.tunable else ""
        head = f"  {r.path} = {r.default} {r.unit}  {r.bounds}{tun}"
        lines.append(head.rstrip())
        lines += textwrap.wrap(r.doc, 96, initial_indent="      ", subsequent_indent="      ")
    return "\n".join(lines)


@click.command("params")
@click.argument("process", required=False)
@click.option("--markdown", is_flag=True, help="Print the whole reference as the Markdown page in docs/parameters.md.")
def params_command(process: str | None, markdown: bool) -> None:
    """Every parameter of PROCESS (default: of all processes): default, unit, bounds, whether
    it is tunable live, and what it does."""
    if markdown:
        if process is not None:
            from cabletow.params.reference import markdown as page
            click.echo(page(sections(process), {}), nl=False)
        else:
            click.echo(reference_markdown(), nl=False)
        return
    click.echo("\n\n".join(_text(name, group) for name, group in sections(process).items()))
