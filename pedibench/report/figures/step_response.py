"""The step-response figure (paper Fig. 5 C/D): the foot error against time after the target jumps, close
and far target. The far target's walking phase is drawn by :mod:`pedibench.report.figures.paths`."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pedibench.report.figures.common import fell_handle, legend_right, style_legend, terrain_note
from pedibench.report.figures.data import Run
from pedibench.report.figures.style import color, controller_handles, gid, terrain_handles, terrain_style


def draw_step_response(run: Run) -> Figure:
    """Paper Fig. 5 C/D: tracking error against time after the target jumps, close and far target."""
    ctrls, terrains = run.controllers, run.terrains
    episodes = sorted({r["key"]["episode"] for r in run.rows})
    fig, axes = plt.subplots(
        1, len(episodes), figsize=(3.9 * len(episodes) + 1.6, 3.3), squeeze=False, layout="constrained"
    )
    step_t = float(run.experiment.get("targets", {}).get("step_time_s", 0.0))
    tol = run.experiment.get("reach_tol_m", 0.05)
    panel = {0: "(C) close-range target", 1: "(D) far-range target"}
    fell_any = False
    for ax, e in zip(axes[0], episodes, strict=True):
        for c in ctrls:
            for t in terrains:
                for r in run.rows_of(c, t):
                    if r["key"]["episode"] != e or not r.get("series"):
                        continue
                    s = r["series"]
                    st = terrain_style(t)
                    flat = t == "flat"  # several rough seeds each draw a line: thinner, so the flat one stands out
                    ax.plot(
                        s["t_s"],
                        s["error_m"],
                        color=color(c),
                        ls=st["ls"],
                        lw=1.3 if flat else 0.9,
                        alpha=1.0 if flat else 0.8,
                        gid=gid(c, terrain=t),
                    )
                    if r.get("metrics") and r["metrics"]["fallen"]:
                        ax.plot([s["t_s"][-1]], [s["error_m"][-1]], "x", color=color(c), ms=7, mew=1.5)
                        fell_any = True
        ax.axhline(tol, ls=":", color="gray", lw=0.9)
        if step_t:
            ax.axvline(step_t, ls="-", color="gray", lw=0.6, alpha=0.6)
        tgt = next((r["target"] for r in run.rows if r["key"]["episode"] == e and r.get("target")), None)
        where = "(" + ", ".join(f"{v:.2f}" for v in tgt) + ") m" if tgt else ""
        ax.set_title(f"{panel.get(e, f'target {e}')} {where}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("tracking error [m]")
        ax.set_ylim(bottom=0)
    styles = [Line2D([], [], color="gray", ls=":", lw=0.9, label=f"{tol:.2f} m tolerance")]
    if step_t:
        styles.append(Line2D([], [], color="gray", lw=0.6, label=f"target jumps (t = {step_t:g} s)"))
    if fell_any:
        styles.append(fell_handle())
    if len(terrains) > 1:
        styles += terrain_handles(terrains, kind="plain")
    legend_right(fig, controller_handles(ctrls))
    style_legend(fig, styles)
    fig.suptitle(f"step response (paper Fig. 5 C, D): foot error after the target jumps{terrain_note(run)}")
    return fig
