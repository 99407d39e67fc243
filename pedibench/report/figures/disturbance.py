"""Figures of a swept disturbance: base pushes (paper Fig. 7 B/C: base displacement and error growth
against the push per direction, and the error over time), and a payload or a force on the foot on slippery
ground (error, falls and slip against the swept value)."""

from __future__ import annotations

from collections import defaultdict

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import blended_transform_factory

from pedibench.report.figures.common import experiment_title, fell_handle, legend_right, style_legend, terrain_note
from pedibench.report.figures.data import Run, standing_errors
from pedibench.report.figures.style import (
    PAPER_REAL_STYLE,
    ci95,
    color,
    controller_handles,
    gid,
    terrain_handles,
    terrain_style,
)

MIN_EPISODES_FOR_BARS = 5  # swept panels: a point of fewer episodes is drawn without its 95 % interval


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
        styles.append(fell_handle("× fell: first push that toppled it (B), time of the fall (C)"))
    if force_start is not None:
        styles.append(Line2D([], [], color="gray", lw=0.6, label=f"push starts (t = {float(force_start):g} s)"))
    if len(terrains) > 1:
        styles += terrain_handles(terrains)
    legend_right(fig, controller_handles(ctrls))
    style_legend(fig, styles)
    fig.suptitle(
        f"base pushes (paper Fig. 7 B, C): how far the base is pushed and how the foot error grows{terrain_note(run)}"
    )
    return fig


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
    legend_right(fig, controller_handles(ctrls))
    style_legend(fig, handles)
    mu = next((sc.get("friction") for sc in run.experiment.get("scenario", []) if sc.get("friction")), None)
    if run.kind == "slippery":
        title = f"slippery ground (paper Sec. IV-C; friction {mu if mu is not None else '?'}): force on the foot"
    elif xkey == "payload_kg":
        title = "payload at the foot (paper: 2 kg carried): tracking, falls and slip against the mass"
    else:
        title = f"{experiment_title(run.name)} against {xkey}"
    fig.suptitle(title + terrain_note(run))
    return fig
