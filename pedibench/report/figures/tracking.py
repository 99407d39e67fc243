"""The tracking figure: final foot error (boxes) and fall rates per controller and ground type, with the
paper's values beside them; also the figure of any experiment kind without its own (see
:mod:`pedibench.report.figures.registry`). And the stand-still figure: base height change and stance-foot
slip against the 1 cm bound."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pedibench.report.figures.common import experiment_title, legend_right, paper_reference
from pedibench.report.figures.data import Run, fall_rate, standing_errors
from pedibench.report.figures.style import (
    PAPER_REAL_STYLE,
    PAPER_STYLE,
    ci95,
    color,
    controller_handles,
    display_name,
    gid,
    paper_error_points,
    terrain_handles,
    terrain_style,
)


def _draw_paper_errors(ax, paper: dict, x_of: dict[str, float]) -> list:
    """Paper values at their controller's position (star: simulation, diamond: real robot)."""
    handles = []
    seen = set()
    for who, where, v in paper_error_points(paper):
        style = PAPER_STYLE if where == "sim" else PAPER_REAL_STYLE
        label = "paper, simulation" if where == "sim" else "paper, real robot"
        if who in x_of:
            ax.plot([x_of[who]], [v], **style, gid=f"paper;ctrl={who}")
        else:  # the paper's controller is not in these results: a reference line
            ax.axhline(v, color="gray", ls=":", lw=0.9)
            label = f"{label} ({who}, {v:.3f} m)"
        if label not in seen:
            seen.add(label)
            handles.append(Line2D([], [], **{**style, "label": label}))
    return handles


def draw_tracking(run: Run) -> Figure:
    """Close/far-range tracking (and any new kind): error boxes and fall rates, paired per ground type
    (or per scenario, when an experiment compares several flat scenarios)."""
    ctrls, terrains = run.controllers, run.conditions
    n_t = len(terrains)
    width = 0.72 / n_t
    fig, (ax, axf) = plt.subplots(
        2,
        1,
        # at least 6 in for the boxes: the box-plot title needs that much with one to three controllers
        figsize=(min(11.0, max(6.0, 1.0 + 0.85 * len(ctrls) * max(1, n_t * 0.8))) + 1.6, 4.6),
        height_ratios=[3, 1.1],
        sharex=True,
        layout="constrained",
    )
    rng = np.random.default_rng(0)
    x_flat: dict[str, float] = {}
    reachable_mask = ((run.oracles or {}).get("layers") or {}).get("fixed_base_ik")
    drew_reachable = False
    for k, c in enumerate(ctrls):
        for j, t in enumerate(terrains):
            pos = k + (j - (n_t - 1) / 2) * width
            if j == 0:
                x_flat[c] = pos + width * 0.5  # the paper's value beside its controller's flat-ground box
            rs = run.rows_in(c, t)
            st = terrain_style(t, j)
            errs = standing_errors(rs)
            tag = gid(c, terrain=t)
            if len(errs):
                bp = ax.boxplot(
                    [errs],
                    positions=[pos],
                    widths=width * 0.8,
                    patch_artist=True,
                    showfliers=False,
                    medianprops={"color": "k", "lw": 1.2},
                    whiskerprops={"color": color(c)},
                    capprops={"color": color(c)},
                )
                for b in bp["boxes"]:
                    b.set(facecolor=color(c), alpha=st["fill_alpha"], hatch=st["hatch"], edgecolor=color(c), gid=tag)
                jit = rng.uniform(-0.3, 0.3, len(errs)) * width * 0.8
                ax.plot(pos + jit, errs, ".", color=color(c), ms=2.5, alpha=0.8, gid=tag)
                mean = float(errs.mean())
                ci = ci95(run.condition_stats(c, t), "mean_error_m", mean)
                yerr = None if ci is None else [[max(mean - ci[0], 0.0)], [max(ci[1] - mean, 0.0)]]
                ax.errorbar(
                    [pos], [mean], yerr=yerr, fmt="o", color="k", mfc="white", ms=4.5, capsize=3, lw=1, zorder=5
                )
                if reachable_mask is not None and run.name != "close_range_workspace":
                    sub = [r for r in rs if reachable_mask[r["key"]["episode"]]]
                    e_r = standing_errors(sub)
                    if len(e_r) and len(e_r) < len(errs):
                        ax.plot([pos - width * 0.5], [e_r.mean()], ">", color="k", ms=4, zorder=5)
                        drew_reachable = True
            fr = fall_rate(rs)
            if fr is not None:
                ci = ci95(run.condition_stats(c, t), "fall_rate", fr)
                axf.bar(
                    [pos],
                    [100 * fr],
                    width * 0.8,
                    yerr=None if ci is None else [[100 * max(fr - ci[0], 0)], [100 * max(ci[1] - fr, 0)]],
                    capsize=2,
                    error_kw={"lw": 0.8},
                    color=color(c),
                    alpha=max(st["fill_alpha"], 0.4),
                    hatch=st["hatch"],
                    edgecolor=color(c),
                    gid=tag,
                )
                axf.text(pos, 100 * (ci[1] if ci else fr) + 4, f"{100 * fr:.0f}", ha="center", va="bottom", fontsize=6)
    handles = _draw_paper_errors(ax, run.summary.get("paper", {}), x_flat)
    handles.insert(0, Line2D([], [], marker="o", color="k", mfc="white", ms=4.5, ls="none", label="mean (95 % CI)"))
    if drew_reachable:
        handles.insert(1, Line2D([], [], marker=">", color="k", ms=4, ls="none", label="mean, IK-reachable targets"))
    if n_t > 1:
        handles = terrain_handles(terrains, kind="patch") + handles
    ax.set_ylabel("final tracking error [m]")
    ax.set_ylim(bottom=0)
    ax.set_title("final foot error of standing episodes (box: quartiles, whiskers: 1.5 IQR)")
    axf.set_ylabel("falls [%]")
    axf.set_ylim(0, 135)
    axf.set_yticks([0, 50, 100])
    axf.set_title("episodes that fell")
    axf.set_xticks(range(len(ctrls)), [display_name(c) for c in ctrls])
    axf.set_xlim(-0.55, len(ctrls) - 0.45)
    legend_right(fig, handles)
    n = len(run.rows_in(ctrls[0], terrains[0])) if ctrls else 0
    ref = paper_reference(run.experiment.get("description", ""))
    fig.suptitle(
        f"{experiment_title(run.name)}{f' (paper {ref})' if ref else ''}: foot-tracking error per controller"
        f" ({n} targets{', ' + ' vs '.join(terrains) if len(terrains) > 1 else ''})"
    )
    return fig


def draw_stand(run: Run) -> Figure:
    """Stand still: base height change and stance-foot slip per ground type, against the 1 cm bound."""
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.0), layout="constrained")
    scen = sorted({r["key"]["scenario"] for r in run.rows})
    ctrls = run.controllers
    w = 0.8 / max(1, len(ctrls))
    for ax, key, label in (
        (axes[0], "base_height_change_m", "base height change [mm]"),
        (axes[1], "stance_foot_slip_m", "max stance-foot slip [mm]"),
    ):
        for k, c in enumerate(ctrls):
            vals = []
            for s in scen:
                m = [
                    r.get("metrics") or {}
                    for r in run.rows
                    if r["key"]["controller"] == c and r["key"]["scenario"] == s
                ]
                v = [float(x[key]) for x in m if x.get(key) is not None]
                vals.append(1000 * max(v) if v else np.nan)
            xs = np.arange(len(scen)) + (k - (len(ctrls) - 1) / 2) * w
            ax.bar(xs, vals, w * 0.9, color=color(c), edgecolor=color(c), gid=gid(c))
        ax.axhline(10, color="gray", ls="--", lw=0.8)
        ax.set_xticks(range(len(scen)), scen)
        ax.set_ylabel(label)
        ax.set_ylim(0, 12)
        ax.set_title(label.split(" [")[0] + " after settling")
    handles = controller_handles(ctrls) + [Line2D([], [], color="gray", ls="--", lw=0.8, label="1 cm bound")]
    legend_right(fig, handles)
    dur = run.experiment.get("episode", {}).get("duration_s")
    fig.suptitle(f"stand still{f' for {dur:g} s' if dur else ''}: does the robot hold its pose on each ground?")
    return fig
