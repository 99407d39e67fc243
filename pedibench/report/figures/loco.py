"""Loco-pedipulation figures (experiment kind ``loco``): following a moving target while walking.

``draw_loco``: per controller, the foot's tracking error over time (every episode, and the median over them)
against the target's speed (grey, right axis). ``draw_loco_map``: the "loco-pedipulation map", one point per
controller and ground: the share of walking time with the swing foot in the air (x; 1 = a three-legged gait
throughout) against the tracking error while the target moves (y), with their 95 % intervals. A controller
that never walked is drawn hollow at x = 0. Everything comes from the rows and summary.json.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pedibench.report.figures.data import Run
from pedibench.report.figures.style import color, controller_handles, display_name, gid, terrain_handles, terrain_style

GRID_DT_S = 0.1  # the common time grid the per-controller medians are taken on


def target_speed_m_s(t_s: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """(n,) m/s: the target's speed from its sampled track (n, 3) m, by central differences."""
    t, p = np.asarray(t_s, float), np.asarray(target_m, float).reshape(-1, 3)
    if len(t) < 2:
        return np.zeros(len(t))
    return np.linalg.norm(np.gradient(p, t, axis=0), axis=1)


def _series(row: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    s = row.get("series") or {}
    if not s.get("t_s") or "target_m" not in s:
        return None
    t = np.asarray(s["t_s"], float)
    return t, np.asarray(s["error_m"], float), target_speed_m_s(t, s["target_m"])


def _on_grid(curves: list[tuple[np.ndarray, np.ndarray]], grid: np.ndarray) -> np.ndarray:
    """(len(curves), len(grid)): each curve on the grid, NaN outside its own time span (episodes differ in length)."""
    out = np.full((len(curves), len(grid)), np.nan)
    for i, (t, v) in enumerate(curves):
        inside = (grid >= t[0]) & (grid <= t[-1])
        out[i, inside] = np.interp(grid[inside], t, v)
    return out


def draw_loco(run: Run) -> Figure:
    ctrls = run.controllers
    terrains = run.terrains
    fig, axes = plt.subplots(
        1, len(ctrls), figsize=(2.7 * len(ctrls) + 1.8, 3.0), layout="constrained", sharey=True, squeeze=False
    )
    t_end = max((float(r["series"]["t_s"][-1]) for r in run.rows if _series(r) is not None), default=1.0)
    grid = np.arange(0.0, t_end + 1e-9, GRID_DT_S)
    right = None
    for ax, c in zip(axes[0], ctrls, strict=True):
        speeds = []
        for i, terrain in enumerate(terrains):
            st = terrain_style(terrain, i)
            curves = []
            for r in run.rows_of(c, terrain):
                s = _series(r)
                if s is None:
                    continue
                t, e, v = s
                ax.plot(t, e, color=color(c), lw=0.5, alpha=0.35, ls=st["ls"])
                curves.append((t, e))
                speeds.append((t, v))
                m = r.get("metrics") or {}
                if m.get("fallen") and len(t):
                    ax.plot(t[-1], e[-1], marker="x", color=color(c), ms=5, ls="none")
            if curves:
                with np.errstate(all="ignore"):
                    med = np.nanmedian(_on_grid(curves, grid), axis=0) if len(curves) else grid * np.nan
                ax.plot(grid, med, color=color(c), lw=1.8, ls=st["ls"], gid=gid(c, terrain=terrain, series="median"))
        right = ax.twinx()
        if speeds:
            with np.errstate(all="ignore"):
                v_med = np.nanmedian(_on_grid(speeds, grid), axis=0)
            right.plot(grid, v_med, color="0.45", lw=1.0, gid=gid(c, series="target_speed"))
        right.set_ylim(0, 0.6)
        if ax is not axes[0][-1]:
            right.tick_params(labelright=False)
        ax.set_title(display_name(c))
        ax.set_xlabel("time [s]")
    axes[0][0].set_ylabel("foot-target distance [m]")
    if right is not None:
        right.set_ylabel("target speed [m/s] (grey, median)")
    handles = controller_handles(ctrls) + terrain_handles(terrains, kind="plain")
    handles += [
        Line2D([], [], color="0.45", lw=1.0, label="target speed (median)"),
        Line2D([], [], color="k", lw=1.8, label="median over episodes"),
    ]
    if any((r.get("metrics") or {}).get("fallen") for r in run.rows):
        handles.append(Line2D([], [], color="k", marker="x", ls="none", label="fell"))
    fig.legend(handles=handles, loc="outside right center", title=None)
    fig.suptitle(f"{run.name.replace('_', ' ')}: error over time against the target's speed")
    return fig


def draw_loco_map(run: Run) -> Figure | None:
    """The loco-pedipulation map; None if no controller has a tracking error while moving."""
    ctrls, terrains = run.controllers, run.terrains
    fig, ax = plt.subplots(figsize=(5.6, 3.6), layout="constrained")
    drawn = 0
    for c in ctrls:
        for i, terrain in enumerate(terrains):
            st = run.stats(c, terrain)
            y = st.get("moving_error_mean_m_mean")
            if y is None:
                continue
            share = st.get("swing_air_share")
            x = 0.0 if share is None else share
            yci, xci = st.get("moving_error_mean_m_mean_ci95"), st.get("swing_air_share_ci95")
            yerr = [[y - yci[0]], [yci[1] - y]] if yci else None
            xerr = [[x - xci[0]], [xci[1] - x]] if xci and share is not None else None
            marker = terrain_style(terrain, i)["marker"]
            face = "none" if share is None else color(c)
            ax.errorbar(
                x,
                y,
                xerr=xerr,
                yerr=yerr,
                color=color(c),
                marker=marker,
                mfc=face,
                ms=7,
                capsize=2,
                lw=1,
                gid=gid(c, terrain=terrain, panel="map"),
            )
            drawn += 1
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("share of walking time with the swing foot in the air (1 = three legs)")
    ax.set_ylabel("tracking error while the target moves [m]")
    handles = controller_handles(ctrls) + terrain_handles(terrains)
    handles.append(Line2D([], [], color="k", marker="o", mfc="none", ls="none", label="did not walk (x = 0)"))
    fig.legend(handles=handles, loc="outside right center")
    ax.set_title(f"{run.name.replace('_', ' ')}: loco-pedipulation map (95 % intervals)")
    return fig
