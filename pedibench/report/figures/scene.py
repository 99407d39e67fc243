"""The task-scene figure: the scene's object over time (every episode, coloured by controller) against the
success threshold, and each controller's success rate with its Wilson interval."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pedibench.report.figures.common import experiment_title, fell_handle, legend_right
from pedibench.report.figures.data import Run
from pedibench.report.figures.style import color, controller_handles, display_name, gid


def draw_scene(run: Run) -> Figure:
    """A task scene: the object's state over time (every episode, coloured by controller) against the success
    threshold, and each controller's success rate with its Wilson interval."""
    from pedibench.harness.scenes import PLOTTED, parse_scene_table, thresholds

    table = run.experiment.get("scene", {})
    sc = parse_scene_table(table, run.name).sample(0, 0)  # thresholds do not depend on the pose
    panels = PLOTTED[sc.kind]
    limits = thresholds(sc)
    ctrls = run.controllers
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(3.3 * (len(panels) + 1) + 1.6, 3.0), layout="constrained")
    for ax, (key, label, scale) in zip(axes, panels, strict=False):
        for c in ctrls:
            for r in run.rows_of(c):
                ser = (r.get("series") or {}).get("scene") or {}
                if key not in ser:
                    continue
                t, v = np.array(ser["t_s"]), np.array(ser[key], float) * scale
                ax.plot(t, v, color=color(c), lw=0.9, alpha=0.7, gid=gid(c, series=key))
                m = r.get("metrics") or {}
                if m.get("fallen") and m.get("fall_time_s") is not None and len(t):
                    i = min(int(np.searchsorted(t, m["fall_time_s"])), len(t) - 1)
                    ax.plot(t[i], v[i], marker="x", color=color(c), ms=6, ls="none")
        if key in limits:
            ax.axhline(limits[key], color="gray", ls="--", lw=0.8)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.set_title(label.split(" [")[0])
    ax = axes[-1]
    for k, c in enumerate(ctrls):
        st = run.summary["controllers"].get(c, {})
        rate, ci = st.get("success_rate"), st.get("success_rate_ci95")
        if rate is None:
            continue
        err = [[100 * (rate - ci[0])], [100 * (ci[1] - rate)]] if ci else None
        ax.barh(k, 100 * rate, 0.7, color=color(c), gid=gid(c, panel="success"))
        ax.errorbar(100 * rate, k, xerr=err, color="black", capsize=3, lw=1)
    ax.axvline(80, color="gray", ls=":", lw=0.8)
    ax.set_yticks(range(len(ctrls)), [display_name(c, 14) for c in ctrls])
    ax.invert_yaxis()
    ax.set_xlim(0, 105)
    ax.set_xlabel("success [%]")
    ax.set_title("success (95 % Wilson; dotted: 80 %)")  # the 80 % line is named here: the legend is full
    handles = controller_handles(ctrls) + [Line2D([], [], color="gray", ls="--", lw=0.8, label="success threshold")]
    if any((r.get("metrics") or {}).get("fallen") for r in run.rows):
        handles.append(fell_handle())
    legend_right(fig, handles)
    fig.suptitle(f"{experiment_title(run.name)}: the object over time, every episode")
    return fig
