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


def _nanmedian(values: np.ndarray) -> np.ndarray:
    """Column medians ignoring NaN; NaN (quietly) where a column has no value (every episode had ended)."""
    out = np.full(values.shape[1], np.nan)
    some = np.isfinite(values).any(axis=0)
    out[some] = np.nanmedian(values[:, some], axis=0)
    return out


def draw_loco(run: Run) -> Figure:
    ctrls = run.controllers
    terrains = run.terrains
    n = len(ctrls)
    fig, all_axes = plt.subplots(
        1, n + 1, figsize=(2.7 * n + 4.0, 3.0), layout="constrained", squeeze=False, width_ratios=[1.0] * n + [0.8]
    )
    axes, falls = all_axes[:, :n], all_axes[0][n]
    for ax in axes[0][1:]:
        ax.sharey(axes[0][0])
    t_end = max((float(r["series"]["t_s"][-1]) for r in run.rows if _series(r) is not None), default=1.0)
    grid = np.arange(0.0, t_end + 1e-9, GRID_DT_S)
    episode_s = float(run.experiment.get("episode", {}).get("duration_s", t_end))  # rows without their duration
    right = None
    for ax, c in zip(axes[0], ctrls, strict=True):
        speeds = []
        for i, terrain in enumerate(terrains):
            st = terrain_style(terrain, i)
            curves = []
            finals = [
                (m.get("duration_s", episode_s), m["final_error_m"])
                for m in (r.get("metrics") for r in run.rows_of(c, terrain))
                if m and not m["fallen"] and m.get("final_error_m") is not None
            ]
            if finals:  # the final error after the last hold, at each episode's end
                ft, fe = np.array(finals, float).T
                ax.plot(ft, fe, ls="none", marker=st["marker"], ms=4, color=color(c), gid=gid(c, terrain=terrain))
            for r in run.rows_of(c, terrain):
                s = _series(r)
                m = r.get("metrics") or {}
                fell = gid(c, terrain=terrain, mark="fell")
                if s is None:  # no time series stored: where it fell, with the error then
                    if m.get("fallen") and m.get("fall_time_s") is not None and m.get("final_error_m") is not None:
                        ax.plot(
                            m["fall_time_s"], m["final_error_m"], marker="x", color=color(c), ms=5, ls="none", gid=fell
                        )
                    continue
                t, e, v = s
                ax.plot(t, e, color=color(c), lw=0.5, alpha=0.35, ls=st["ls"])
                curves.append((t, e))
                speeds.append((t, v))
                if m.get("fallen") and len(t):
                    ax.plot(t[-1], e[-1], marker="x", color=color(c), ms=5, ls="none", gid=fell)
            if curves:
                med = _nanmedian(_on_grid(curves, grid))
                ax.plot(grid, med, color=color(c), lw=1.8, ls=st["ls"], gid=gid(c, terrain=terrain, series="median"))
        right = ax.twinx()
        if speeds:
            v_med = _nanmedian(_on_grid(speeds, grid))
            right.plot(grid, v_med, color="0.45", lw=1.0, gid=gid(c, series="target_speed"))
        right.set_ylim(0, 0.6)
        if ax is not axes[0][-1]:
            right.tick_params(labelright=False)
        ax.set_title(display_name(c))
        ax.set_xlabel("time [s]")
    axes[0][0].set_ylabel("foot-target distance [m]")
    _fall_bars(falls, run, ctrls, terrains)
    if right is not None:
        right.set_ylabel("target speed [m/s] (grey, median)")
    fig.legend(handles=controller_handles(ctrls) + terrain_handles(terrains), loc="outside right upper")
    handles = [
        Line2D([], [], color="0.45", lw=1.0, label="target speed (median)"),
        Line2D([], [], color="k", lw=1.8, label="median over episodes"),
        Line2D([], [], color="k", ls="none", marker="o", ms=4, label="final error (stood)"),
    ]
    if any((r.get("metrics") or {}).get("fallen") for r in run.rows):
        handles.append(Line2D([], [], color="k", marker="x", ls="none", label="fell"))
    fig.legend(handles=handles, loc="outside right lower")
    fig.suptitle(f"{run.name.replace('_', ' ')}: error over time against the target's speed")
    return fig


def _fall_bars(ax, run: Run, ctrls: list[str], terrains: list[str]) -> None:
    """Fall rate per controller (rows) and ground (side by side), with Wilson 95 % intervals."""
    h = 0.8 / max(1, len(terrains))
    for k, c in enumerate(ctrls):
        for j, t in enumerate(terrains):
            st = run.stats(c, t)
            rate = st.get("fall_rate")
            if rate is None:
                continue
            y = k + (j - (len(terrains) - 1) / 2) * h
            style = terrain_style(t, j)
            ax.barh(y, 100 * rate, h * 0.9, color=color(c), hatch=style["hatch"], gid=gid(c, terrain=t, panel="falls"))
            ci = st.get("fall_rate_ci95")
            if ci:
                ax.errorbar(100 * rate, y, xerr=[[100 * (rate - ci[0])], [100 * (ci[1] - rate)]], color="k", capsize=2)
    ax.set_yticks(range(len(ctrls)), [display_name(c, 14) for c in ctrls])
    ax.invert_yaxis()
    ax.set_xlim(0, 105)
    ax.set_xlabel("falls [%]")
    ax.set_title("falls (95 % Wilson)")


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
    ax.set_xlabel("swing foot in the air [share of walking time] (1 = three legs)")
    ax.set_ylabel("tracking error while the target moves [m]")
    handles = controller_handles(ctrls) + terrain_handles(terrains)
    handles.append(Line2D([], [], color="k", marker="o", mfc="none", ls="none", label="did not walk (x = 0)"))
    fig.legend(handles=handles, loc="outside right center")
    ax.set_title(f"{run.name.replace('_', ' ')}: loco-pedipulation map (95 % intervals)")
    return fig
