"""Figures drawn from results files alone: a plot never runs the simulator.

``plot_run(run_dir)`` draws the figure of one experiment run directory (``summary.json``,
``results.jsonl``, ``provenance.json``, ``oracles.json``) as ``<experiment>.png`` and ``.pdf``;
``plot_tree(root)`` draws every run below ``root`` and, at a results root, ``overview.png``
(:mod:`pedibench.report.figures.overview`). ``draw_run(run)`` returns the figure without saving it.

Figures are laid out like the paper's where the paper has one (step response: Fig. 5 C/D; workspace:
Fig. 6 A/B; pushes: Fig. 7 B/C). Colours, styles, legends and error bars come from
:mod:`pedibench.report.figures.style`; every figure passes :func:`pedibench.report.figures.check.layout_problems`.
Ground types (``flat``, ``rough``; from each scenario's ``terrain`` in provenance.json) are drawn side by
side: paired boxes or bars per controller, line styles in line plots, and extra columns in the workspace.
An experiment kind without its own figure gets the tracking figure (error boxes and fall rates).
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.layout_engine import ConstrainedLayoutEngine  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.transforms import blended_transform_factory  # noqa: E402

from pedibench.harness.gait_trace import trace_base_xy, walking_intervals  # noqa: E402
from pedibench.report.figures.data import (  # noqa: E402
    WALK_MIN_TRAVEL_M,
    Run,
    fall_rate,
    load_run,
    run_dirs,
    standing_errors,
    trace_footholds,
    walked,
)
from pedibench.report.figures.loco import draw_loco, draw_loco_map  # noqa: E402
from pedibench.report.figures.overview import OVERVIEW_CAPTION, OVERVIEW_NAME, plot_overview  # noqa: E402
from pedibench.report.figures.style import (  # noqa: E402
    PAPER_REAL_STYLE,
    PAPER_STYLE,
    ci95,
    color,
    controller_handles,
    display_name,
    gid,
    paper_error_points,
    save_figure,
    terrain_handles,
    terrain_style,
)
from pedibench.report.summary import MIN_STEPS, reached, row_trace  # noqa: E402

plt.rcParams.update(
    {
        "font.size": 8,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "figure.dpi": 120,
        "legend.fontsize": 7,
        "hatch.linewidth": 0.6,
    }
)
GROUND = "ground"  # legend/title word after a terrain name ("rough ground")
MIN_EPISODES_FOR_BARS = 5  # swept panels: a point of fewer episodes is drawn without its 95 % interval


# ---------------------------------------------------------------------------------------------- helpers


def _title(name: str) -> str:
    return name.replace("_", " ").replace("close range", "close-range").replace("far range", "far-range")


def _terrain_note(run: Run) -> str:
    return f", {' vs '.join(run.terrains)} {GROUND}" if len(run.terrains) > 1 else ""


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


def _legend_right(fig: Figure, handles: list, title: str | None = None, loc: str = "outside right center") -> None:
    if handles:
        kw: dict[str, Any] = {"loc": loc, "frameon": False, **({"title": title} if title else {})}
        fig.legend(handles=handles, **kw)


def _style_legend(fig: Figure, handles: list) -> None:
    """Markers and line styles (not controllers) in one row under the figure."""
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), frameon=False)


def _fell_handle(label: str = "fell (× where it fell)") -> Line2D:
    return Line2D([], [], color="k", marker="x", ls="none", ms=7, label=label)


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what}", transform=ax.transAxes, ha="center", va="center", color="gray")


# -------------------------------------------------------------------------------- tracking-like figures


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
    _legend_right(fig, handles)
    n = len(run.rows_in(ctrls[0], terrains[0])) if ctrls else 0
    ref = paper_reference(run.experiment.get("description", ""))
    fig.suptitle(
        f"{_title(run.name)}{f' (paper {ref})' if ref else ''}: foot-tracking error per controller"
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
    _legend_right(fig, handles)
    dur = run.experiment.get("episode", {}).get("duration_s")
    fig.suptitle(f"stand still{f' for {dur:g} s' if dur else ''}: does the robot hold its pose on each ground?")
    return fig


# ------------------------------------------------------------------------------------ workspace, Fig. 6


def _box_outline(ax, low, high, i: int, j: int) -> None:
    x0, x1, y0, y1 = low[i], high[i], low[j], high[j]
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="gray", ls="--", lw=0.7)


def _footprint(ax, prov: dict, i: int, j: int) -> None:
    feet = prov.get("config", {}).get("footprint_control")
    if not feet:
        return
    f = np.array(feet)
    poly = f[[0, 1, 3, 2, 0]]  # LF, RF, RH, LH
    ax.plot(poly[:, i], poly[:, j], "k-", lw=0.9, alpha=0.7)
    ax.plot(f[:, i], f[:, j], "ks", ms=3)


def _seed_episode(row: dict) -> tuple[int, int]:
    return (row["key"]["seed"], row["key"]["episode"])


def _workspace_targets(run: Run) -> tuple[list[tuple[int, int]], np.ndarray, dict[str, np.ndarray]]:
    """Every (seed, episode) target of the run, its position (K, 3) and each oracle layer's mask (K,).

    From oracles.json (each seed's block when the table holds several seeds), else from the rows.
    """
    oracles = run.oracles or {}
    seeds = sorted({r["key"]["seed"] for r in run.rows}) or [0]
    blocks = oracles.get("by_seed") or ({str(seeds[0]): oracles} if oracles.get("targets") else {})
    keys: list[tuple[int, int]] = []
    pts: list = []
    masks: dict[str, list[bool]] = {}
    for sd, blk in blocks.items():
        keys += [(int(sd), e) for e in range(len(blk["targets"]))]
        pts += blk["targets"]
        for name, v in (blk.get("layers") or {}).items():
            masks.setdefault(name, []).extend(bool(x) for x in v)
    if not keys:  # no oracle file: the targets from the rows
        by_key = {_seed_episode(r): r["target"] for r in run.rows if r.get("target")}
        keys = sorted(by_key)
        pts = [by_key[k] for k in keys]
    layers = {k: np.array(v, bool) for k, v in masks.items() if len(v) == len(keys)}
    return keys, np.array(pts, float).reshape(-1, 3), layers


def draw_workspace(run: Run) -> Figure:
    """Paper Fig. 6: targets reached (filled) in top view (A) and side view (B), one row per controller."""
    ctrls, terrains = run.controllers, run.terrains
    tol = run.experiment.get("reach_tol_m", 0.05)
    keys, targets, layers = _workspace_targets(run)
    index = {k: n for n, k in enumerate(keys)}
    tgt = run.experiment.get("targets", {})
    low = np.array(tgt.get("low", np.nanmin(targets, axis=0) if len(targets) else [0, 0, 0]), float)
    high = np.array(tgt.get("high", np.nanmax(targets, axis=0) if len(targets) else [1, 1, 1]), float)
    feet = np.array(run.prov.get("config", {}).get("footprint_control") or [low])
    lo = np.minimum(low, feet.min(axis=0)) - 0.1
    hi = np.maximum(high, feet.max(axis=0)) + 0.1
    views = [("(A) top view", 0, 1, "y (left) [m]"), ("(B) side view", 0, 2, "z (up) [m]")]
    nrow = 2 * len(terrains)
    fig, axes = plt.subplots(
        nrow,
        len(ctrls),
        figsize=(2.3 * len(ctrls) + 2.6, 2.2 * nrow + 0.6),
        squeeze=False,
        sharex=True,
        sharey="row",
        layout="constrained",
    )
    oracle_label = {
        "fixed_base_ik": "fixed-base IK reachable (kinematic)",
        "placo_wbik": "placo static stance set (kinematic)",
    }
    for c_i, c in enumerate(ctrls):
        for t_i, t in enumerate(terrains):
            rs = run.rows_of(c, t)
            pts = np.array([r["target"] for r in rs if reached(r, tol)], float).reshape(-1, 3)
            st = run.stats(c, t)
            # targets this controller was given on this ground (rough scenarios may share the targets out)
            given = np.zeros(len(targets), bool)
            given[[index[k] for k in (_seed_episode(r) for r in rs) if k in index]] = True
            for v_i, (vname, i, j, ylab) in enumerate(views):
                row = 2 * t_i + v_i
                ax = axes[row][c_i]
                ax.scatter(targets[given, i], targets[given, j], s=2, c="#c8c8c8", lw=0, zorder=1)
                if "fixed_base_ik" in layers:
                    m = layers["fixed_base_ik"] & given
                    ax.scatter(
                        targets[m, i], targets[m, j], s=18, facecolors="none", edgecolors=color("fixed_base_ik"), lw=0.7
                    )
                if c in layers and c != "fixed_base_ik":
                    m = layers[c] & given
                    ax.scatter(
                        targets[m, i], targets[m, j], s=20, marker="s", facecolors="none", edgecolors="0.55", lw=0.35
                    )
                ax.scatter(pts[:, i], pts[:, j], s=10, c=color(c), lw=0, zorder=3, gid=gid(c, terrain=t))
                _box_outline(ax, low, high, i, j)
                _footprint(ax, run.prov, i, j)
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(lo[j], hi[j])
                ax.set_aspect("equal", adjustable="box")
                where = f", {t} {GROUND}" if len(terrains) > 1 else ""
                if v_i == 0:
                    vol = st.get("volume_m3")
                    ax.set_title(
                        f"{display_name(c, 99)}{where}\n"
                        f"{st.get('n_reached', len(pts))}/{st.get('n_samples', len(rs))} reached"
                        + (f", {vol:.2f} m³" if vol is not None else ""),
                        fontsize=7.5,
                    )
                if row == nrow - 1:
                    ax.set_xlabel("x (heading) [m]")
                if c_i == 0:
                    ax.set_ylabel(f"{vname}{where}\n{ylab}")
    handles = [
        Line2D(
            [],
            [],
            marker="o",
            color="k",
            ls="none",
            ms=4,
            label=f"reached (≤ {tol:.2f} m, stance kept;\nin the controller's colour)",
        ),
        Line2D([], [], marker="o", color="#c8c8c8", ls="none", ms=3, label="sampled target"),
    ]
    if "fixed_base_ik" in layers:
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                mfc="none",
                mec=color("fixed_base_ik"),
                ls="none",
                label=oracle_label["fixed_base_ik"],
            )
        )
    for k in layers:
        if k != "fixed_base_ik" and k in ctrls:
            handles.append(
                Line2D(
                    [], [], marker="s", mfc="none", mec="k", ls="none", label=oracle_label.get(k, f"{k} (kinematic)")
                )
            )
    handles += [
        Line2D([], [], color="gray", ls="--", lw=0.7, label="sampling box"),
        Line2D([], [], color="k", marker="s", ms=3, lw=0.9, label="nominal feet"),
    ]
    _legend_right(fig, handles)
    fig.suptitle(
        f"close-range workspace (paper Fig. 6): targets tracked without changing the stance{_terrain_note(run)}"
    )
    return fig


# -------------------------------------------------------------------------------- step response, Fig. 5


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
        styles.append(_fell_handle())
    if len(terrains) > 1:
        styles += terrain_handles(terrains, kind="plain")
    _legend_right(fig, controller_handles(ctrls))
    _style_legend(fig, styles)
    fig.suptitle(f"step response (paper Fig. 5 C, D): foot error after the target jumps{_terrain_note(run)}")
    return fig


# ------------------------------------------------------------------------------------ pushes, Fig. 7


def _sweep_points(rows: list[dict], direction: str | None, xkey: str) -> list[tuple[float, dict]]:
    out = []
    for r in rows:
        p = r.get("params") or {}
        if direction is not None and p.get("direction") != direction:
            continue
        if xkey in p:
            out.append((float(p[xkey]), r))
    return sorted(out, key=lambda t: t[0])


def _directions(rows: list[dict]) -> list[str]:
    order = ["+x", "-x", "+y", "-y", "+z", "-z"]
    ds = {str(d) for r in rows if (d := (r.get("params") or {}).get("direction")) is not None}
    return sorted(ds, key=lambda d: (order.index(d) if d in order else len(order), d))


def draw_disturbance(run: Run) -> Figure:
    """Paper Fig. 7 B/C: base displacement and error growth against the push, and the error over time."""
    ctrls, terrains = run.controllers, run.terrains
    dirs = _directions(run.rows) or ["+x"]
    paper = run.summary.get("paper", {}) or {}
    f_ref = float(paper.get("max_push_n", 132))
    forces = sorted({p for p, _ in _sweep_points(run.rows, None, "force_n")})
    f_series = min(forces, key=lambda f: (abs(f - f_ref), f)) if forces else f_ref
    force_start = next(
        (sc.get("force_start_s") for sc in run.experiment.get("scenario", []) if sc.get("force_start_s")), None
    )
    fig, axes = plt.subplots(3, len(dirs), figsize=(2.9 * len(dirs) + 1.8, 7.6), squeeze=False, layout="constrained")
    fell_any = False
    for col, d in enumerate(dirs):
        a_disp, a_err, a_time = axes[0][col], axes[1][col], axes[2][col]
        for k, c in enumerate(ctrls):
            for t in terrains:
                st = terrain_style(t)
                pts = _sweep_points(run.rows_of(c, t), d, "force_n")
                if not pts:
                    continue
                by_f: dict[float, list[dict]] = defaultdict(list)
                for f, r in pts:
                    by_f[f].append(r)
                f_ok, disp, err = [], [], []
                first_fall = None
                e0 = (
                    float(np.mean(standing_errors(by_f.get(0.0, []))))
                    if len(standing_errors(by_f.get(0.0, [])))
                    else np.nan
                )
                for f in sorted(by_f):
                    ms = [r["metrics"] for r in by_f[f] if r.get("metrics")]
                    if not ms or any(m["fallen"] for m in ms):
                        first_fall = f
                        break
                    f_ok.append(f)
                    disp.append(np.mean([m["base_displacement_m"] for m in ms]))
                    e = standing_errors(by_f[f])
                    err.append(float(e.mean()) - e0 if len(e) else np.nan)
                tag = gid(c, terrain=t, direction=d)
                kw = {"color": color(c), "ls": st["ls"], "marker": st["marker"], "ms": 3, "lw": 1.2, "gid": tag}
                a_disp.plot(f_ok, disp, **kw)
                a_err.plot(f_ok, err, **kw)
                if first_fall is not None:
                    fell_any = True
                    for ax in (a_disp, a_err):
                        tr = blended_transform_factory(ax.transData, ax.transAxes)
                        ax.plot([first_fall], [0.05 + 0.07 * k], "x", color=color(c), ms=6, mew=1.5, transform=tr)
                for f, r in pts:
                    if f == f_series and r.get("series"):
                        s = r["series"]
                        a_time.plot(s["t_s"], s["error_m"], color=color(c), ls=st["ls"], lw=1.2, gid=tag)
                        if r.get("metrics") and r["metrics"]["fallen"]:
                            a_time.plot([s["t_s"][-1]], [s["error_m"][-1]], "x", color=color(c), ms=6, mew=1.5)
                            fell_any = True
        for ax in (a_disp, a_err):
            ax.axvline(f_ref, color="gray", ls=":", lw=0.9)
            ax.set_xlabel("constant base force [N]")
        if d == "+x":
            if "displacement_m_at_132n" in paper:
                a_disp.plot([f_ref], [paper["displacement_m_at_132n"]], **PAPER_REAL_STYLE)
            if "error_increase_m_at_132n" in paper:
                a_err.plot([f_ref], [paper["error_increase_m_at_132n"]], **PAPER_REAL_STYLE)
        if force_start is not None:
            a_time.axvline(float(force_start), color="gray", lw=0.6, alpha=0.6)
        a_disp.set_title(f"(B) base displacement, push {d}")
        a_err.set_title(f"error increase, push {d}")
        a_time.set_title(f"(C) error over time, {f_series:.0f} N {d}")
        a_time.set_xlabel("time [s]")
        a_disp.set_ylim(bottom=0)
        a_time.set_ylim(bottom=0)
        if col == 0:
            a_disp.set_ylabel("base displacement [m]")
            a_err.set_ylabel("error increase [m]")
            a_time.set_ylabel("tracking error [m]")
    styles = [Line2D([], [], color="gray", ls=":", lw=0.9, label=f"paper's largest push ({f_ref:.0f} N)")]
    if "displacement_m_at_132n" in paper or "error_increase_m_at_132n" in paper:
        styles.append(Line2D([], [], **{**PAPER_REAL_STYLE, "label": "paper, real robot (+x)"}))
    if fell_any:
        styles.append(_fell_handle("× fell: first push that toppled it (B), time of the fall (C)"))
    if force_start is not None:
        styles.append(Line2D([], [], color="gray", lw=0.6, label=f"push starts (t = {float(force_start):g} s)"))
    if len(terrains) > 1:
        styles += terrain_handles(terrains)
    _legend_right(fig, controller_handles(ctrls))
    _style_legend(fig, styles)
    fig.suptitle(
        f"base pushes (paper Fig. 7 B, C): how far the base is pushed and how the foot error grows{_terrain_note(run)}"
    )
    return fig


# ------------------------------------------------------------ base paths and footholds (rows' ``trace``)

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
    return hs + ([_fell_handle("fell (where the base was)")] if fell else [])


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
    ground type; None when no row has a trace or no episode walked (plot_data.walked)."""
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
    _legend_right(fig, _path_handles(fell))
    fig.suptitle(
        f"{_title(run.name)}: base paths and footholds of every episode\n"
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
        # 3 px outside the figure (figure_check) once four controllers walked.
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
    _legend_right(fig, handles[:8])
    fig.suptitle(f"far step response (paper Fig. 5 D), target {where} at t = {step_t:g} s: the walking phase")
    return fig


# ------------------------------------------------------------------------- payload, slippery (by param)


def _sweep_key(run: Run) -> tuple[str, str]:
    keys = {k for r in run.rows for k in (r.get("params") or {})} - {"direction"}
    xkey = "payload_kg" if "payload_kg" in keys else ("force_n" if "force_n" in keys else (sorted(keys) or ["-"])[0])
    label = {"payload_kg": "payload at the foot [kg]", "force_n": "force on the foot [N]"}.get(xkey, f"{xkey} [as set]")
    return xkey, label


def draw_by_param(run: Run) -> Figure:
    """Payload and slippery: error, falls and slip against the swept value; one column per force direction."""
    ctrls, terrains = run.controllers, run.terrains
    xkey, xlabel = _sweep_key(run)
    dirs: list[str | None] = list(_directions(run.rows)) or [None]
    metrics = [
        ("mean final error [m]", "mean_error_m"),
        ("falls [%]", "fall_rate"),
        ("max stance-foot slip [m]", "stance_foot_slip_m_max"),
    ]
    one_row = len(dirs) == 1
    nr, nc = (1, 3) if one_row else (3, len(dirs))
    fig, axes = plt.subplots(nr, nc, figsize=(2.9 * nc + 1.8, 2.7 * nr + 0.5), squeeze=False, layout="constrained")
    for col, d in enumerate(dirs):
        for m_i, (ylabel, key) in enumerate(metrics):
            ax = axes[0][m_i] if one_row else axes[m_i][col]
            for k, c in enumerate(ctrls):
                for t in terrains:
                    st = terrain_style(t)
                    pts = _sweep_points(run.rows_of(c, t), d, xkey)
                    by_x: dict[float, list[dict]] = defaultdict(list)
                    for x, r in pts:
                        by_x[x].append(r)
                    xs, ys, lo, hi = [], [], [], []
                    for x in sorted(by_x):
                        ms = [r["metrics"] for r in by_x[x] if r.get("metrics")]
                        standing = [m for m in ms if not m["fallen"]]
                        if key == "fall_rate":
                            v = 100 * float(np.mean([m["fallen"] for m in ms])) if ms else None
                        elif key == "mean_error_m":
                            v = float(np.mean([m["final_error_m"] for m in standing])) if standing else None
                        else:
                            v = max((m["stance_foot_slip_m"] for m in standing), default=None)
                        if v is None:
                            continue
                        label = ",".join(f"{kk}={vv}" for kk, vv in sorted((by_x[x][0].get("params") or {}).items()))
                        bp = (run.stats(c, t).get("by_param") or {}).get(label, {})
                        scale = 100.0 if key == "fall_rate" else 1.0
                        # intervals of a point of a few episodes (one per force in slippery) span most of the
                        # axis and hide the curves: drawn from MIN_EPISODES_FOR_BARS episodes on
                        few = len(ms) < MIN_EPISODES_FOR_BARS or key == "stance_foot_slip_m_max"
                        ci = None if few else ci95(bp, key, v / scale)
                        xs.append(x)
                        ys.append(v)
                        lo.append(v - scale * ci[0] if ci else 0.0)
                        hi.append(scale * ci[1] - v if ci else 0.0)
                    if not xs:
                        continue
                    # fall rates of several controllers often coincide (0 %, 100 %): a small dodge keeps them apart
                    dx = (k - (len(ctrls) - 1) / 2) * 0.012 * (max(by_x) - min(by_x) or 1) if key == "fall_rate" else 0
                    tag = gid(c, terrain=t, **({"direction": d} if d else {}))
                    eb = ax.errorbar(
                        np.array(xs) + dx,
                        ys,
                        yerr=[lo, hi] if any(lo) or any(hi) else None,
                        color=color(c),
                        ls=st["ls"],
                        marker=st["marker"],
                        ms=3,
                        lw=1.2,
                        elinewidth=0.7,
                        capsize=1.5,
                        gid=tag,
                    )
                    for bar in (*eb.lines[1], *eb.lines[2]):  # intervals lighter than the curve they belong to
                        bar.set_alpha(0.45)
            ax.set_xlabel(xlabel)
            if one_row or col == 0:
                ax.set_ylabel(ylabel)
            if key == "fall_rate":
                ax.set_ylim(-5, 105)
            else:
                ax.set_ylim(bottom=0)
            what = ylabel.split(" [")[0]
            ax.set_title(what + (f", force {d}" if d else ""))
    handles = []
    paper_x = (run.summary.get("paper") or {}).get(xkey)  # e.g. payload_kg = 2.0: the paper's backpack
    if isinstance(paper_x, int | float):
        for ax in fig.axes:
            ax.axvline(float(paper_x), color="k", ls=":", lw=0.9)
        unit = xlabel.rsplit("[", 1)[-1].rstrip("]")
        handles.append(Line2D([], [], color="k", ls=":", lw=0.9, label=f"paper: {paper_x:g} {unit} (real robot)"))
    if len(terrains) > 1:
        handles += terrain_handles(terrains)
    _legend_right(fig, controller_handles(ctrls))
    _style_legend(fig, handles)
    mu = next((sc.get("friction") for sc in run.experiment.get("scenario", []) if sc.get("friction")), None)
    if run.kind == "slippery":
        title = f"slippery ground (paper Sec. IV-C; friction {mu if mu is not None else '?'}): force on the foot"
    elif xkey == "payload_kg":
        title = "payload at the foot (paper: 2 kg carried): tracking, falls and slip against the mass"
    else:
        title = f"{_title(run.name)} against {xkey}"
    fig.suptitle(title + _terrain_note(run))
    return fig


# --------------------------------------------------------------------------------------------- task scenes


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
        handles.append(_fell_handle())
    _legend_right(fig, handles)
    fig.suptitle(f"{_title(run.name)}: the object over time, every episode")
    return fig


DRAWERS = {
    "scene": draw_scene,
    "workspace": draw_workspace,
    "step_response": draw_step_response,
    "disturbance": draw_disturbance,
    "payload": draw_by_param,
    "slippery": draw_by_param,
    "tracking": draw_tracking,
    "loco": draw_loco,
}

# What each figure shows, for captions (SUMMARY.md); the paper reference comes from the experiment's
# description ("Paper Fig. 5: ...").
_WHAT = {
    "workspace": "targets each controller reaches without changing its stance, top (A) and side (B) view",
    "step_response": "tracking error against time after the target jumps, close (C) and far (D) target",
    "disturbance": "base displacement (B) and error growth against a constant base push, error over time (C)",
    "payload": "error, falls and stance-foot slip against the payload at the foot",
    "slippery": "error, falls and stance-foot slip on slippery ground against a force on the foot "
    "(the paper's Fig. 7 A is a photo of this on a wet whiteboard)",
    "tracking": "final foot-tracking error per controller (boxes) and fall rates",
    "loco": "the foot's error over time while the target moves, every episode and the median, against the "
    "target's speed, per controller",
    "stand": "base height change and stance-foot slip while standing still",
    "scene": "the scene's object over time for every episode and controller, against the success threshold, "
    "and each controller's success rate (the paper shows this task as a real-robot demo, without numbers)",
}


def paper_reference(description: str) -> str | None:
    """``'Fig. 5'`` / ``'Sec. IV-B'`` from a description starting ``Paper Fig. 5: ...``; None without one."""
    m = re.match(r"\s*Paper\s+((?:Fig|Sec|Table)\.?\s*[^:(]+?)\s*[:(]", description or "")
    return m.group(1).strip() if m else None


def figure_caption(run: Run) -> str:
    """One-sentence caption of an experiment's figure, naming the paper's figure where there is one."""
    kind = "stand" if run.name == "stand_still" else run.kind
    ref = paper_reference(run.experiment.get("description", ""))
    what = _WHAT.get(kind, _WHAT["tracking"])
    where = f" on {' and '.join(run.terrains)} ground" if len(run.terrains) > 1 else ""
    return f"{'Paper ' + ref if ref else 'No figure in the paper'}: {what}{where}."


def draw_run(run: Run) -> Figure | None:
    """The figure of one run (not saved); None when the run has no rows."""
    if not run.rows:
        return None
    fn = draw_stand if run.name == "stand_still" else DRAWERS.get(run.kind, draw_tracking)
    return fn(run)


# Further figures of a run, drawn from its rows' traces when they show walking: kind -> (file suffix, drawer).
EXTRA_DRAWERS = {
    "tracking": (("paths", draw_paths),),
    "step_response": (("walking", draw_step_walking),),
    "loco": (("map", draw_loco_map),),
}
_EXTRA_WHAT = {
    "map": "loco-pedipulation map: share of walking time with the swing foot in the air against the tracking "
    "error while the target moves, per controller and ground",
    "paths": "top view of every episode's base path, footholds (touchdowns) and target per controller",
    "walking": "far target: base paths and footholds, and the foot error with the walking phase shaded",
}


def draw_extras(run: Run) -> dict[str, Figure]:
    """``{file name: figure}`` of the run's further figures (EXTRA_DRAWERS) that have something to draw."""
    out = {}
    for suffix, fn in EXTRA_DRAWERS.get(run.kind, ()):
        fig = fn(run) if run.rows else None
        if fig is not None:
            out[f"{run.name}_{suffix}"] = fig
    return out


def plot_run(run_dir: str | Path) -> list[Path]:
    run = load_run(run_dir)
    fig = draw_run(run)
    out = [] if fig is None else save_figure(fig, run.dir, run.name)
    for name, extra in draw_extras(run).items():
        out += save_figure(extra, run.dir, name)
    return out


def plot_tree(root: Path) -> list[Path]:
    """Every experiment run directory at or below ``root``; at a results root also ``overview.png``."""
    root = Path(root)
    out: list[Path] = []
    for d in run_dirs(root):
        out += plot_run(d)
    if not (root / "summary.json").exists() and out:
        out += plot_overview(root)
    return out


def figures_markdown(root: str | Path) -> str:
    """SUMMARY.md's figures: the overview, then each experiment's figure under a caption naming the paper's."""
    root = Path(root)
    lines = ["## Figures", ""]
    if (root / f"{OVERVIEW_NAME}.png").exists():
        lines += [f"![overview]({OVERVIEW_NAME}.png)", "", f"*Overview: {OVERVIEW_CAPTION}*", ""]
    order = ["step_response", "close_range_workspace", "close_range_tracking", "far_range_tracking"]
    order += ["base_disturbance", "slippery", "payload"]
    dirs = sorted(run_dirs(root), key=lambda d: (order.index(d.name) if d.name in order else len(order), d.name))
    for d in dirs:
        run = load_run(d)
        png = d / f"{run.name}.png"
        if png.exists():
            rel = png.relative_to(root).as_posix()
            lines += [f"**{d.name}**: *{figure_caption(run)}*", "", f"![{d.name}]({rel})", ""]
        for suffix, _ in EXTRA_DRAWERS.get(run.kind, ()):
            extra = d / f"{run.name}_{suffix}.png"
            if extra.exists():
                rel = extra.relative_to(root).as_posix()
                lines += [f"**{d.name}** ({suffix}): *{_EXTRA_WHAT[suffix]}.*", "", f"![{d.name} {suffix}]({rel})", ""]
    return "\n".join(lines)
