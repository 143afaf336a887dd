"""Plots (PNG) and an ``index.html`` page for one recorded run: ``cabletow report LOG --out DIR``.

:func:`make_report` reads the log once (:func:`cabletow.summary.collect`), computes the
summary from the same data and draws each figure it has the channels for; a figure whose
channels are missing is skipped and the page says why.
"""

from __future__ import annotations

import html
import os
import pathlib
from collections.abc import Callable
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from cabletow import summary as S  # noqa: E402
from cabletow.summary.load import CABLES  # noqa: E402
from cabletow.summary.observers import (  # noqa: E402
    ANGULAR_GAINS, VELOCITY_GAINS, quadruped_moment_estimate, quadruped_moments,
)
from cabletow.summary.stack import last_per_pid  # noqa: E402
from cabletow.summary.table import format_value  # noqa: E402
from cabletow.summary.values import by_time  # noqa: E402
from cabletow import verdict as V  # noqa: E402
from cabletow.observers import figures as observer_figures  # noqa: E402

DPI = 110


class Skip(Exception):
    """A plot cannot be drawn from this log (the message says why)."""


def _need(cond: bool, why: str) -> None:
    if not cond:
        raise Skip(why)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of each run of True in ``mask``."""
    m = np.asarray(mask, dtype=bool)
    if not m.size:
        return []
    edges = np.diff(np.concatenate([[0], m.astype(int), [0]]))
    starts = np.nonzero(edges == 1)[0]
    ends = np.nonzero(edges == -1)[0] - 1
    return list(zip(starts.tolist(), ends.tolist()))


PHASE_COLORS = {"takeoff": "#e8eefc", "form_up": "#fdf3e1", "tow": "#e6f4e6", "landing": "#f6e6f2"}


def mission_phases(d: S.LogData) -> list[V.Phase]:
    if not d.gt:
        return []
    start, end, _ = S.towing_phase(d)
    return V.mission_phases(d.gt["t"], d.gt["quadrotor.p"], start, end)


def _phase_spans(ax: Any, d: S.LogData, label: bool = True) -> None:
    """Shade the mission's phases (take-off, form-up, tow, landing) on a time axis."""
    t_end = float(d.gt["t"][-1]) if d.gt else None
    for phase in mission_phases(d):
        if phase.start_s is None:
            continue
        end = phase.end_s if phase.end_s is not None else t_end
        if end is not None and end > phase.start_s:
            ax.axvspan(phase.start_s, end, color=PHASE_COLORS[phase.name], zorder=0,
                       label=phase.name.replace("_", "-") if label else None)


def _robust_ylim(ax: Any, *series: np.ndarray, margin: float = 0.15) -> None:
    """Y limits from the 0.5-99.5 % range of the data, so one spike (the tow's first jerk)
    does not set the scale of a whole run."""
    values = np.concatenate([np.asarray(s, dtype=float).ravel() for s in series])
    values = values[np.isfinite(values)]
    if values.size < 10:
        return
    lo, hi = np.percentile(values, [0.5, 99.5])
    pad = max(hi - lo, 1e-6) * margin
    ax.set_ylim(lo - pad, hi + pad)


# ------------------------------------------------------------------------------- the figures
def plot_formation(d: S.LogData, path: pathlib.Path) -> str:
    _need(bool(d.gt), "no GROUND_TRUTH messages")
    t = d.gt["t"]
    qr = d.gt["quadrotor.p"]
    off = S.offset_at(d, t)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for k, (ax, lab) in enumerate(zip(axes, "xyz")):
        _phase_spans(ax, d, label=k == 0)
        ax.plot(t, qr[:, k], label="quadrotor (true)")
        if off is not None:
            ax.plot(t, d.gt["quadruped_com.p"][:, k] - off[:, k], "--",
                    label="formation reference p - p^d")
        ax.set_ylabel(f"{lab} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("sim time [s]")
    fig.suptitle("Quadrotor position and its formation reference")
    _save(fig, path)
    return ("Quadrotor position x/y/z (ground truth) and the formation reference p_com - p^d "
            "(p^d from MISSION_GOAL); shaded: the mission's phases."
            + ("" if off is not None else " No MISSION_GOAL/scenario offset: reference not drawn."))


def _obstacles(ax: Any, d: S.LogData) -> None:
    for i, ob in enumerate(d.obstacles):
        (cx, cy), (sx, sy) = ob["center"], ob["size"][:2]
        ax.add_patch(Rectangle((cx - sx / 2, cy - sy / 2), sx, sy, color="tab:red", alpha=0.4,
                               label="obstacle" if i == 0 else None))


def plot_paths(d: S.LogData, path: pathlib.Path) -> str:
    _need(bool(d.gt), "no GROUND_TRUTH messages")
    fig, ax = plt.subplots(figsize=(9, 6))
    for key, lab in (("quadruped_com.p", "quadruped CoM"), ("quadrotor.p", "quadrotor"),
                     ("payload.p", "payload")):
        p = d.gt[key]
        ax.plot(p[:, 0], p[:, 1], label=lab)
        ax.plot(p[:1, 0], p[:1, 1], "o", color=ax.lines[-1].get_color(), ms=4)
    goal = S.payload_goal_xy(d)
    if goal is not None:
        ax.plot([goal[0]], [goal[1]], "k*", ms=14, label="payload goal")
    _obstacles(ax, d)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("x-y paths (ground truth); dots: start")
    _save(fig, path)
    return ("x-y paths of the quadruped CoM, the quadrotor and the payload (dots: start), "
            f"the payload goal (star) and {len(d.obstacles)} obstacle(s) (true geometry).")


def plot_pushes(d: S.LogData, path: pathlib.Path) -> str:
    _need(bool(d.gt), "no GROUND_TRUTH messages")
    p = d.gt["quadruped_com.p"]
    push = d.gt["push_force"]
    mag = np.linalg.norm(push, axis=1)
    _need(bool(np.nan_to_num(mag).max(initial=0.0) > 0.0), "no pushes in this run")
    fig, ax = plt.subplots(figsize=(9, 6))
    ax.plot(p[:, 0], p[:, 1], label="quadruped CoM")
    on = np.nan_to_num(mag) > 0.0
    n_push = 0
    fmax = float(np.nanmax(mag)) if np.isfinite(mag).any() else 0.0
    if on.any() and fmax > 0:
        scale = 0.5 / fmax  # the largest push is drawn 0.5 m long
        for i0, i1 in _runs(on):
            n_push += 1
            idx = np.arange(i0, i1 + 1, max(1, (i1 - i0 + 1) // 5))
            ax.quiver(p[idx, 0], p[idx, 1], push[idx, 0] * scale, push[idx, 1] * scale,
                      angles="xy", scale_units="xy", scale=1.0, color="tab:red", width=0.004,
                      label="push (0.5 m = %.0f N)" % fmax if n_push == 1 else None)
            ax.annotate(f"{d.gt['t'][i0]:.1f} s", (p[i0, 0], p[i0, 1]), fontsize=7)
    _obstacles(ax, d)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Quadruped path and pushes")
    _save(fig, path)
    return (f"Quadruped CoM path with the pushes applied to the trunk (GROUND_TRUTH push_force, "
            f"world x-y; {n_push} push episode(s), labelled with their onset).")


def plot_attitude(d: S.LogData, path: pathlib.Path) -> str:
    _need(bool(d.gt) and np.isfinite(d.gt["quadruped.quat"]).all(axis=1).any(),
          "no quadruped trunk pose in GROUND_TRUTH")
    t = d.gt["t"]
    roll, pitch = S.roll_pitch_deg(d.gt["quadruped.quat"])
    fig, ax = plt.subplots(figsize=(9, 4))
    _phase_spans(ax, d)
    ax.plot(t, roll, label="roll")
    ax.plot(t, pitch, label="pitch")
    fell = d.gt["quadruped_fell"] > 0.5
    if fell.any():
        ax.axvline(t[np.argmax(fell)], color="k", ls=":", label="fell")
    ax.set_xlabel("sim time [s]")
    ax.set_ylabel("[deg]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title("Quadruped trunk roll / pitch (Z-Y-X Euler, ground truth)")
    _save(fig, path)
    return "Quadruped trunk roll and pitch over time (ground truth); shaded: the mission's phases."


def plot_tracking(d: S.LogData, path: pathlib.Path) -> str:
    """The quadruped's CoM against the MPC's reference point, and the payload's distance to its
    goal, over time (the paper's Fig. 4 in time)."""
    _need(bool(d.gt), "no GROUND_TRUTH messages")
    _need(bool(d.plans), "no QUADRUPED_PLAN messages (no reference to compare with)")
    t, com = d.gt["t"], d.gt["quadruped_com.p"]
    pl = by_time(d.plans)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for k, (ax, lab) in enumerate(zip(axes[:2], "xy")):
        _phase_spans(ax, d, label=k == 0)
        ax.plot(t, com[:, k], label="CoM (true)")
        ax.plot(pl["t"], pl["p_ref"][:, k], "--", label="MPC reference p_ref")
        ax.set_ylabel(f"{lab} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    ax = axes[2]
    _phase_spans(ax, d, label=False)
    goal = S.payload_goal_xy(d)
    if goal is not None:
        ax.plot(t, np.linalg.norm(d.gt["payload.p"][:, :2] - goal, axis=1), color="tab:green",
                label="payload to goal")
    ax.axhline(V.GOAL_TOLERANCE_M, color="r", ls=":", label=f"goal tolerance {V.GOAL_TOLERANCE_M:g} m")
    ax.set_ylabel("[m]")
    ax.set_xlabel("sim time [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.suptitle("Quadruped CoM vs its reference; payload distance to its goal")
    _save(fig, path)
    return ("Top two: the quadruped's CoM (ground truth) and the MPC's reference point p_ref, x and y. "
            "Bottom: horizontal distance of the payload from its goal. Shaded: the mission's phases.")


def plot_cables(d: S.LogData, path: pathlib.Path) -> str:
    _need(bool(d.gt), "no GROUND_TRUTH messages")
    t = d.gt["t"]
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, robot in zip(axes, CABLES):
        tension = d.gt[f"cable.{robot}.tension"]
        taut = d.gt[f"cable.{robot}.taut"] > 0.5
        for k, (i0, i1) in enumerate(_runs(taut)):
            t1 = t[min(i1 + 1, t.size - 1)]
            ax.axvspan(t[i0], t1 if t1 > t[i0] else t[i0] + 0.01, color="tab:green", alpha=0.15,
                       label="taut" if k == 0 else None)
        ax.plot(t, tension, color="tab:blue", label="tension")
        ax.set_ylabel(f"{robot} cable [N]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("sim time [s]")
    fig.suptitle("Cable tensions (green: taut, white: slack)")
    _save(fig, path)
    return "Cable tensions of the quadruped and quadrotor cables; green shading: taut, white: slack."


def plot_observers(d: S.LogData, path: pathlib.Path) -> str:
    _need(bool(d.gt), "no GROUND_TRUTH messages (no truth to compare with)")
    _need(bool(d.qp_obs) or bool(d.qr_obs), "no QUADRUPED_OBSERVER or QUADROTOR_OBSERVER messages")
    t = d.gt["t"]
    fig, axes = plt.subplots(3, 3, figsize=(12, 9), sharex=True)
    missing = []
    cable_moment, total_moment = quadruped_moments(d.gt)
    # what each observer's own filter makes of the true disturbance (cabletow.observers.figures)
    ideal = {name: observer_figures.ideal_estimate(t, total, *S.observer_gains(d, node, gains))
             for name, node, gains, total in (
                 ("quadruped", "quadruped_observer", VELOCITY_GAINS,
                  d.gt["cable.quadruped.force"] + d.gt["push_force"]),
                 ("quadruped_moment", "quadruped_observer", ANGULAR_GAINS, total_moment),
                 ("quadrotor", "quadrotor_observer", VELOCITY_GAINS,
                  (d.gt["cable.quadrotor.force"] + d.gt["wind_force"]) / d.quadrotor_mass_kg))}
    # per row: (its key in ideal, truth, its label, estimate samples, their column, its label, title)
    rows = (("quadruped", d.gt["cable.quadruped.force"], "true cable force", d.qp_obs, "force",
             "estimate m R tau_2", "quadruped force {} [N]"),
            ("quadruped_moment", cable_moment, "true cable moment about the CoM",
             quadruped_moment_estimate(d.qp_obs), "moment", "estimate I tau_1",
             "quadruped moment {} (body) [N m]"),
            ("quadrotor", d.gt["cable.quadrotor.force"] / d.quadrotor_mass_kg, "true cable force / m",
             d.qr_obs, "tau_2", "estimate tau_2^q", "quadrotor tau_2 {} [m/s^2]"))
    for row, (name, truth_rows, truth_label, obs, key, estimate_label, title) in enumerate(rows):
        for k, lab in enumerate("xyz"):
            ax = axes[row, k]
            _phase_spans(ax, d, label=False)
            truth = truth_rows[:, k]
            ax.plot(t, truth, color="k", lw=1, label=truth_label)
            ax.plot(t, ideal[name][:, k], color="tab:blue", lw=1, ls="--", label="H_eps F (ideal observer)")
            estimate = np.zeros(0)
            if obs:
                o = by_time(obs)
                estimate = o[key][:, k]
                ax.plot(o["t"], estimate, color="tab:orange", lw=1, alpha=0.8, label=estimate_label)
            _robust_ylim(ax, truth, estimate)
            ax.set_title(title.format(lab), fontsize=9)
            ax.grid(True, alpha=0.3)
        axes[row, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("sim time [s]")
    if not d.qp_obs:
        missing.append("QUADRUPED_OBSERVER")
    if not d.qr_obs:
        missing.append("QUADROTOR_OBSERVER")
    fig.suptitle("Disturbance observers: estimate vs truth")
    _save(fig, path)
    return ("Observer estimates vs ground truth: top, the quadruped's estimated external force "
            "(force_world = m R tau_2) vs the quadruped cable's force_on_robot; middle, its estimated "
            "moment I tau_1 (I the composite inertia at the stand posture) vs the cable's moment about "
            "the CoM, both in body axes; bottom, the "
            f"quadrotor's tau_2 vs its cable's force_on_robot / {d.quadrotor_mass_kg:g} kg. Dashed: the "
            "same observer run on the true disturbance alone (H_eps F; with the push on the quadruped, "
            "the wind on the quadrotor), what a perfect implementation "
            "would estimate (observer.*_implementation_error)."
            + (f" Missing: {', '.join(missing)}." if missing else ""))


def plot_timing(d: S.LogData, path: pathlib.Path) -> str:
    _need(bool(d.status), "no STATUS_* messages")
    procs = sorted(d.status)
    fig, axes = plt.subplots(2, 1, figsize=(10, 7))
    ax = axes[0]
    names = []
    misses = []
    for ch in procs:
        rows = [r for r in d.status[ch] if r["max"] > 0.0]
        name = next((r["process"] for r in d.status[ch] if r["process"]), ch[7:].lower())
        names.append(name)
        misses.append(last_per_pid(d.status[ch], ("deadline_misses",)))
        pids = list(dict.fromkeys(r["pid"] for r in d.status[ch]))
        color = None
        for k, pid in enumerate(pids):
            seg = [r for r in rows if r["pid"] == pid]
            if k > 0:  # a restart: a new pid
                t_new = next(r["t"] for r in d.status[ch] if r["pid"] == pid)
                ax.axvline(t_new, color=color or "0.5", ls=":", lw=1)
            if not seg:
                continue
            tt = [r["t"] for r in seg]
            line, = ax.plot(tt, [r["p50"] for r in seg], lw=1, color=color,
                            label=f"{name} p50" if color is None else None)
            color = line.get_color()
            ax.plot(tt, [r["p99"] for r in seg], lw=1, ls="--", color=color)
    ax.set_yscale("log")
    ax.set_xlabel("sim time [s]")
    ax.set_ylabel("step time [ms] (solid p50, dashed p99)")
    ax.grid(True, alpha=0.3, which="both")
    if ax.lines:
        ax.legend(fontsize=7, ncol=2, loc="best")
    ax = axes[1]
    bars = ax.bar(range(len(names)), misses, color="tab:red")
    ax.bar_label(bars, fontsize=8)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("deadline misses (all lifetimes)")
    ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Per-process step (solve) times and deadline misses")
    fig.tight_layout()
    _save(fig, path)
    return ("Per-process step compute time per status period (STATUS_<process>: step_p50_ms solid, "
            "step_p99_ms dashed; the MPCs' steps are their solves; dotted vertical lines: a "
            "restart, i.e. a new pid) and deadline misses summed over each process's lifetimes.")


PLOTS: tuple[tuple[str, str, Callable[[S.LogData, pathlib.Path], str]], ...] = (
    ("tracking.png", "Quadruped CoM vs reference, payload to goal", plot_tracking),
    ("quadrotor_formation.png", "Quadrotor position vs formation reference", plot_formation),
    ("paths_xy.png", "x-y paths", plot_paths),
    ("quadruped_pushes.png", "Quadruped path and pushes", plot_pushes),
    ("quadruped_roll_pitch.png", "Quadruped roll and pitch", plot_attitude),
    ("cable_tensions.png", "Cable tensions", plot_cables),
    ("observers.png", "Observer estimates vs truth", plot_observers),
    ("timing.png", "Process timing and deadline misses", plot_timing),
)


def _save(fig: Any, path: pathlib.Path) -> None:
    try:
        fig.savefig(path, dpi=DPI)
    finally:
        plt.close(fig)


# ------------------------------------------------------------------------------- the page
def _html_value(v: Any) -> str:
    return html.escape(format_value(v))


def _summary_html(summary: dict[str, Any]) -> str:
    rows = [f"<tr><td>{html.escape(k)}</td><td>{_html_value(v)}</td></tr>"
            for k, v in summary.items() if k != "faults"]
    out = ["<table class='kv'><tr><th>key</th><th>value</th></tr>", *rows, "</table>"]
    faults = summary.get("faults") or []
    out.append("<h3>Faults</h3>")
    if not faults:
        out.append("<p>none</p>")
    else:
        cols = list(faults[0].keys())
        out.append("<table class='kv'><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in cols)
                   + "</tr>")
        for f in faults:
            out.append("<tr>" + "".join(f"<td>{_html_value(f.get(c))}</td>" for c in cols) + "</tr>")
        out.append("</table>")
    return "\n".join(out)


PASS_COLOR, FAIL_COLOR = "#c9efc9", "#f7c6c6"
"""Row colours of the verdict table (a browser test looks for them on the first screen)."""


def _verdict_html(summary: dict[str, Any]) -> str:
    """The mission's verdict, then each of the scenario's thresholds: value, requirement, pass."""
    ok = summary.get("mission.succeeded")
    failures = summary.get("mission.failures") or []
    checks = V.scenario_checks(summary)
    verdicts = [check.holds(summary)[0] for check in checks]
    head = ("<p class='verdict' style='font-size:20px'><b>Mission "
            + ("succeeded" if ok else "did not succeed") + "</b>"
            + (": " + html.escape("; ".join(failures)) if failures else "")
            + f"; {sum(verdicts)} of {len(checks)} thresholds met</p>")
    rows = []
    for check, passed in zip(checks, verdicts):
        color = PASS_COLOR if passed else FAIL_COLOR
        rows.append(f"<tr style='background:{color}'><td>{html.escape(check.key)}</td>"
                    f"<td>{_html_value(summary.get(check.key))}</td><td>{html.escape(check.text)}</td>"
                    f"<td>{'pass' if passed else 'FAIL'}</td></tr>")
    phases = summary.get("mission.phases") or {}
    cells = "".join(f"<td>{html.escape(name.replace('_', '-'))}: {_span(p)}</td>" for name, p in phases.items())
    return (head + "<table class='kv verdict'><tr><th>figure</th><th>value</th><th>required</th><th></th></tr>"
            + "".join(rows) + "</table>"
            + (f"<p>Phases [s]:</p><table class='kv'><tr>{cells}</tr></table>" if phases else ""))


def _span(p: dict[str, Any]) -> str:
    a, b = p.get("start_s"), p.get("end_s")
    return f"{'–' if a is None else f'{a:.2f}'} to {'–' if b is None else f'{b:.2f}'}"


def write_index(out_dir: pathlib.Path, log_path: str, summary: dict[str, Any],
                figures: list[tuple[str, str, str]], skipped: list[tuple[str, str]]) -> pathlib.Path:
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>cabletow report: {html.escape(os.path.basename(log_path))}</title>",
        "<style>body{font-family:sans-serif;max-width:1300px;margin:auto}"
        "h1{margin:8px 0}table.kv{border-collapse:collapse;font-size:13px}"
        "table.kv td,table.kv th{border:1px solid #ccc;padding:2px 8px;text-align:left}"
        "figure{margin:24px 0}img{max-width:100%}figcaption{color:#333}</style></head><body>",
        f"<h1>cabletow report: {html.escape(str(summary.get('scenario') or ''))}</h1>"
        f"<p>log: <code>{html.escape(str(log_path))}</code></p>",
        _verdict_html(summary), "<h2>Plots</h2>",
    ]
    for fname, title, caption in figures:
        parts.append(f"<figure><h3>{html.escape(title)}</h3><img src='{html.escape(fname)}' "
                     f"alt='{html.escape(title)}'><figcaption>{html.escape(caption)}</figcaption>"
                     "</figure>")
    if skipped:
        parts.append("<h2>Plots not drawn</h2><ul>")
        for title, why in skipped:
            parts.append(f"<li><b>{html.escape(title)}</b>: {html.escape(why)}</li>")
        parts.append("</ul>")
    parts += ["<h2>Every figure of the summary</h2>", _summary_html(summary), "</body></html>"]
    path = out_dir / "index.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def make_report(log_path: str | os.PathLike, out_dir: str | os.PathLike,
                data: S.LogData | None = None,
                summary: dict[str, Any] | None = None) -> list[pathlib.Path]:
    """Write the PNG plots and ``index.html`` for ``log_path`` into ``out_dir``; returns the
    paths written (the PNGs that could be drawn, then index.html). ``data``/``summary``: what
    :func:`cabletow.summary.collect`/``compute`` already returned for this log (saves a pass)."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if data is None:
        data = S.collect(log_path)
    if summary is None:
        summary = S.compute(data)
    written: list[pathlib.Path] = []
    figures: list[tuple[str, str, str]] = []
    skipped: list[tuple[str, str]] = []
    for fname, title, fn in PLOTS:
        target = out / fname
        try:
            caption = fn(data, target)
        except Skip as exc:
            skipped.append((title, str(exc)))
            continue
        except Exception as exc:  # noqa: BLE001 - one broken plot must not lose the others
            plt.close("all")
            skipped.append((title, f"failed: {type(exc).__name__}: {exc}"))
            continue
        written.append(target)
        figures.append((fname, title, caption))
    written.append(write_index(out, str(log_path), summary, figures, skipped))
    return written


__all__ = ["PLOTS", "make_report", "write_index"]
