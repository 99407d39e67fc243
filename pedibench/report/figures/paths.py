"""Top views of the base paths and footholds recorded in the rows' ``trace``: every episode of a far-range
run per controller and ground, and the far step response of each controller that walks, beside its foot
error with the walking phase shaded."""

from __future__ import annotations

from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from pedibench.harness.gait_trace import trace_base_xy, walking_intervals
from pedibench.report.figures.common import GROUND, experiment_title, fell_handle, legend_right
from pedibench.report.figures.data import WALK_MIN_TRAVEL_M, Run, trace_footholds, walked
from pedibench.report.figures.style import color, display_name, gid, terrain_handles, terrain_style
from pedibench.report.summary import MIN_STEPS, row_trace

FOOTHOLD_STYLE: dict[str, Any] = {"marker": ".", "color": "0.4", "ms": 2.2, "alpha": 0.55, "ls": "none"}
TARGET_STYLE: dict[str, Any] = {"marker": "+", "color": "k", "ms": 5, "mew": 0.9, "ls": "none"}


def draw_top_view(ax, rows: list[dict], controller: str, terrain: str = "flat") -> int:
    """Top view (control frame) of rows' base paths in the controller's colour, their footholds (touchdowns,
    grey dots), targets (+) and where a fallen episode ended (x); returns how many rows had a trace."""
    st = terrain_style(terrain)
    n = 0
    for r in rows:
        tr = row_trace(r)
        if tr is None:
            continue
        n += 1
        xy = trace_base_xy(tr)
        for pts in trace_footholds(tr):
            ax.plot(pts[:, 0], pts[:, 1], **FOOTHOLD_STYLE)
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color=color(controller),
            ls=st["ls"],
            lw=0.9,
            alpha=0.85,
            gid=gid(controller, terrain=terrain),
        )
        if r.get("target"):
            ax.plot([r["target"][0]], [r["target"][1]], **TARGET_STYLE)
        if (r.get("metrics") or {}).get("fallen") and len(xy):
            ax.plot([xy[-1, 0]], [xy[-1, 1]], "x", color=color(controller), ms=6, mew=1.5)
    return n


def _path_handles(fell: bool) -> list:
    hs = [
        Line2D([], [], color="k", lw=0.9, label="base path"),
        Line2D([], [], **{**FOOTHOLD_STYLE, "ms": 5, "label": "footholds (touchdowns)"}),
        Line2D([], [], **{**TARGET_STYLE, "label": "target (x, y)"}),
    ]
    return hs + ([fell_handle("fell (where the base was)")] if fell else [])


def _set_top_view_axes(ax, xy: np.ndarray, pad_m: float = 0.25) -> None:
    lo, hi = xy.min(axis=0) - pad_m, xy.max(axis=0) + pad_m
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (heading at start) [m]")
    ax.set_ylabel("y (left) [m]")


def _extent(rows: list[dict]) -> np.ndarray:
    """The start, every target and the paths and footholds of the rows that walked (control frame xy), for
    the axis limits: a robot that fell and slid away is cut off at the edge rather than zooming out."""
    pts = [np.zeros((1, 2))]
    for r in rows:
        tr = row_trace(r)
        if tr is not None and walked(r):
            pts += [trace_base_xy(tr), *trace_footholds(tr)]
        if r.get("target"):
            pts.append(np.array([r["target"][:2]], float))
    return np.concatenate(pts)


def draw_paths(run: Run) -> Figure | None:
    """Far range: top view of every episode's base path, footholds and target, one panel per controller and
    ground type; None when no row has a trace or no episode walked (data.walked)."""
    traced = [r for r in run.rows if row_trace(r) is not None]
    if not any(walked(r) for r in traced):
        return None
    ctrls = [c for c in run.controllers if any(r["key"]["controller"] == c for r in traced)]
    terrains = run.terrains
    fig, axes = plt.subplots(
        len(terrains),
        len(ctrls),
        figsize=(2.6 * len(ctrls) + 1.9, 2.9 * len(terrains) + 0.7),
        squeeze=False,
        sharex=True,
        sharey=True,
        layout="constrained",
    )
    # the start and the targets set the view: a base that slid or fell far away is cut off at the edge
    ext = _extent([{"target": r.get("target")} for r in traced])
    fell = False
    for t_i, t in enumerate(terrains):
        for c_i, c in enumerate(ctrls):
            ax = axes[t_i][c_i]
            rs = run.rows_of(c, t)
            n = draw_top_view(ax, rs, c, t)
            ms = [r["metrics"] for r in rs if r.get("metrics")]
            n_fell = sum(bool(m["fallen"]) for m in ms)
            fell |= n_fell > 0
            n_walked = sum(walked(r) for r in rs if row_trace(r))
            ax.set_title(f"{display_name(c, 99)}, {t} {GROUND}\n{n_walked}/{n} walked, {n_fell} fell", fontsize=7.5)
            _set_top_view_axes(ax, ext)
            if t_i != len(terrains) - 1:
                ax.set_xlabel("")
            if c_i:
                ax.set_ylabel("")
    legend_right(fig, _path_handles(fell))
    fig.suptitle(
        f"{experiment_title(run.name)}: base paths and footholds of every episode\n"
        f"(control frame; walked: stood, base ends >= {WALK_MIN_TRAVEL_M:g} m from its start, "
        f"each stance foot stepped >= {MIN_STEPS} times)"
    )
    return fig


def _far_episode(run: Run) -> int | None:
    """The episode whose target lies farthest (horizontally) from the start."""
    far = {r["key"]["episode"]: float(np.hypot(*r["target"][:2])) for r in run.rows if r.get("target")}
    return max(far, key=lambda e: far[e]) if far else None


def shade_walking(ax, row: dict, controller: str) -> int:
    """Shade the intervals in which ``row``'s stance legs step (gait_trace.walking_intervals); returns how many."""
    tr = row_trace(row)
    spans = walking_intervals(tr) if tr is not None else []
    for t0, t1 in spans:
        ax.axvspan(t0, t1, color=color(controller), alpha=0.15, lw=0)
    return len(spans)


def draw_step_walking(run: Run) -> Figure | None:
    """Far step response: per controller that walks, a top view of its paths and footholds and its foot error
    against time with the walking phase (some stance foot in the air) shaded; None when none walks."""
    e = _far_episode(run)
    if e is None:
        return None
    rows = [r for r in run.rows if r["key"]["episode"] == e and row_trace(r) is not None]
    walkers = [c for c in run.controllers if any(r["key"]["controller"] == c and walked(r) for r in rows)]
    if not walkers:
        return None
    terrains = run.terrains
    fig, axes = plt.subplots(
        len(walkers),
        2,
        figsize=(9.5, 2.9 * len(walkers) + 0.8),
        squeeze=False,
        width_ratios=[1, 1.5],
        # Twice the default padding: with equal-aspect top views the constrained layout left their y labels
        # 3 px outside the figure (check.layout_problems) once four controllers walked.
        layout=ConstrainedLayoutEngine(w_pad=6 / 72),
    )
    step_t = float(run.experiment.get("targets", {}).get("step_time_s", 0.0))
    tol = run.experiment.get("reach_tol_m", 0.05)
    ext = _extent(rows)
    fell = False
    for k, c in enumerate(walkers):
        a_top, a_err = axes[k]
        for t in terrains:
            rs = [r for r in rows if r["key"]["controller"] == c and run.terrain(r) == t]
            draw_top_view(a_top, rs, c, t)
            for r in rs:
                s = r.get("series")
                if not s:
                    continue
                flat = t == "flat"
                a_err.plot(
                    s["t_s"],
                    s["error_m"],
                    color=color(c),
                    ls=terrain_style(t)["ls"],
                    lw=1.3 if flat else 0.9,
                    alpha=1.0 if flat else 0.8,
                    gid=gid(c, terrain=t),
                )
                if flat:
                    shade_walking(a_err, r, c)
                if (r.get("metrics") or {}).get("fallen"):
                    a_err.plot([s["t_s"][-1]], [s["error_m"][-1]], "x", color=color(c), ms=7, mew=1.5)
                    fell = True
        _set_top_view_axes(a_top, ext)
        a_top.set_title(f"{display_name(c, 99)}: base paths and footholds")
        a_err.axhline(tol, ls=":", color="gray", lw=0.9)
        if step_t:
            a_err.axvline(step_t, ls="-", color="gray", lw=0.6, alpha=0.6)
        a_err.set_ylim(bottom=0)
        a_err.set_xlabel("time [s]")
        a_err.set_ylabel("tracking error [m]")
        a_err.set_title(f"{display_name(c, 99)}: foot error; shaded: stepping ({terrains[0]} {GROUND})")
    tgt = next((r["target"] for r in rows if r.get("target")), None)
    where = "(" + ", ".join(f"{v:.2f}" for v in tgt) + ") m" if tgt else f"episode {e}"
    handles = _path_handles(fell) + [
        Patch(facecolor="0.5", alpha=0.3, label="stepping: a stance foot\nin the air (flat ground)"),
        Line2D([], [], color="gray", ls=":", lw=0.9, label=f"{tol:.2f} m"),
    ]
    if len(terrains) > 1:
        handles += terrain_handles(terrains, kind="plain")
    legend_right(fig, handles[:8])
    fig.suptitle(f"far step response (paper Fig. 5 D), target {where} at t = {step_t:g} s: the walking phase")
    return fig
