"""The close-range workspace figure (paper Fig. 6): the targets each controller reaches without changing
its stance, in top view (A) and side view (B), against the sampled targets and the kinematic oracles."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from pedibench.report.figures.common import GROUND, legend_right, terrain_note
from pedibench.report.figures.data import Run
from pedibench.report.figures.style import color, display_name, gid
from pedibench.report.summary import reached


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


def workspace_targets(run: Run) -> tuple[list[tuple[int, int]], np.ndarray, dict[str, np.ndarray]]:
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
    keys, targets, layers = workspace_targets(run)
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
    legend_right(fig, handles)
    fig.suptitle(
        f"close-range workspace (paper Fig. 6): targets tracked without changing the stance{terrain_note(run)}"
    )
    return fig
