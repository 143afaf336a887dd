"""The campaign's page, ``DIR/index.html``: pass rate, each criterion's metric over the runs,
each metric against each varied parameter (where does it start to fail?), and the worst runs
with links to their own report pages and logs."""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

DPI = 100
WORST = 10
"""How many of the worst runs the page lists."""


def write_index(out: Path, doc: dict[str, Any]) -> Path:
    """Write ``out/index.html`` and its figures (``out/figures/*.png``) for ``doc``."""
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    runs = doc["runs"]
    parts = [f"<h1>Campaign {html.escape(Path(doc['spec']).name)}</h1>", _totals(doc)]
    for key, text in doc["criteria"].items():
        values = [(r, _number(r["summary"].get(key, r["launcher"].get(key)))) for r in runs]
        values = [(r, v) for r, v in values if v is not None]
        parts.append(f"<h2>{html.escape(key)} {html.escape(text)}</h2>")
        if not values:
            parts.append("<p>no run reported it</p>")
            continue
        parts.append(_img(figures, _histogram(figures, key, text, values)))
        for param in doc["varied"]:
            parts.append(_img(figures, _against(figures, key, param, values)))
    parts.append(_worst_table(runs, doc))
    page = out / "index.html"
    page.write_text("<!doctype html><html><head><meta charset='utf-8'><title>cabletow campaign</title>"
                    "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto}"
                    "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}"
                    ".failed{color:#b00}.error{color:#a60}.passed{color:#070}</style></head><body>"
                    + "\n".join(parts) + "</body></html>\n")
    return page


def _totals(doc: dict[str, Any]) -> str:
    rate = "–" if doc["pass_rate"] is None else f"{100 * doc['pass_rate']:.1f} %"
    return (f"<p><b>pass rate {rate}</b>: {doc['passed']} passed, {doc['failed']} failed, "
            f"{doc['errors']} errors, of {doc['finished']} finished runs ({doc['total']} planned). "
            f"Scenarios: {html.escape(', '.join(doc['scenarios']))}; varied: "
            f"{html.escape(', '.join(doc['varied']) or 'nothing')}.</p>")


def _histogram(figures: Path, key: str, text: str, values: list[tuple[dict, float]]) -> str:
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.hist([v for _, v in values], bins=min(30, max(5, len(values) // 3)), color="0.4")
    bound = _bound(text)
    if bound is not None:
        ax.axvline(bound, color="r", linestyle="--", label=f"criterion {text}")
        ax.legend()
    ax.set_xlabel(key)
    ax.set_ylabel("runs")
    return _save(fig, figures / f"hist-{_slug(key)}.png")


def _against(figures: Path, key: str, param: str, values: list[tuple[dict, float]]) -> str:
    fig, ax = plt.subplots(figsize=(6, 3))
    colors = {"passed": "tab:green", "failed": "tab:red", "error": "tab:orange"}
    for status, color in colors.items():
        pts = [(r["params"].get(param), v) for r, v in values if r["status"] == status]
        pts = [(x, v) for x, v in pts if _number(x) is not None]
        if pts:
            ax.scatter([x for x, _ in pts], [v for _, v in pts], s=14, color=color, label=status)
    ax.set_xlabel(param)
    ax.set_ylabel(key)
    ax.legend(fontsize=8)
    return _save(fig, figures / f"{_slug(key)}-vs-{_slug(param)}.png")


def _worst_table(runs: list[dict[str, Any]], doc: dict[str, Any]) -> str:
    """Errors first, then failures with the most failed criteria, then by the first criterion's
    margin."""
    def badness(r: dict[str, Any]) -> tuple:
        return ({"error": 0, "failed": 1, "passed": 2}[r["status"]], -len(r["reasons"]))
    worst = sorted(runs, key=badness)[:WORST]
    head = "".join(f"<th>{html.escape(p)}</th>" for p in doc["varied"])
    rows = []
    for r in worst:
        cells = "".join(f"<td>{_fmt(r['params'].get(p))}</td>" for p in doc["varied"])
        report = f"<a href='{html.escape(r['report'])}'>report</a>" if r.get("report") else "–"
        rows.append(f"<tr><td>{r['id']}</td><td>{html.escape(r['scenario'])}</td><td class='{r['status']}'>"
                    f"{r['status']}</td>{cells}<td>{html.escape('; '.join(r['reasons']) or '–')}</td>"
                    f"<td>{report}</td><td><a href='{html.escape(r['log'])}'>log</a></td></tr>")
    return (f"<h2>Worst runs</h2><p>Replay any of them: <code>cabletow replay DIR/runs/ID/run.mcap</code>.</p>"
            f"<table><tr><th>run</th><th>scenario</th><th>status</th>{head}<th>why</th><th></th><th></th></tr>"
            + "".join(rows) + "</table>")


def _img(figures: Path, name: str) -> str:
    return f"<img src='{figures.name}/{html.escape(name)}' alt='{html.escape(name)}'>"


def _save(fig: Any, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path.name


def _bound(text: str) -> float | None:
    try:
        return float(text.split()[1])
    except (IndexError, ValueError):
        return None


def _number(v: Any) -> float | None:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)) and math.isfinite(v):
        return float(v)
    return None


def _fmt(v: Any) -> str:
    return f"{v:.3g}" if isinstance(v, float) else html.escape(str(v))


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text)
