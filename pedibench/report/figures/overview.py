"""``overview.png``: the headline comparison of every controller in one figure, from a results root.

Seven panels, one dot per controller (and ground type) in the controller's colour, the paper's numbers
marked (star: simulation, diamond: real robot), 95 % intervals as error bars where summary.json has them
(``<figure>_ci95``):

(a) close-range mean error, (b) far-range mean error, (c) workspace volume reached (with the fixed-base IK
kinematic set for reference), (d) largest constant base push survived per direction, (e) mean error with
0-3 kg at the foot, (f) fall rates of every experiment, (g) the loco-pedipulation map of ``teleop_tracking``
(share of walking time with the swing foot in the air against the error while the target moves). A missing
experiment leaves its panel empty with a note; extra controllers and rough-ground results join automatically.

Experiments also run under a second fidelity profile (``EXPERIMENT.PROFILE/`` beside ``EXPERIMENT/``, as
``pedibench reproduce`` runs the headline ones) show it side by side: in (a), (b) and (e) a faded dot under
each ideal one, in (d) and (f) a column ``... PROFILE`` after each ideal column.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from pedibench.report.figures.data import Run, load_run, run_dirs  # noqa: E402
from pedibench.report.figures.style import (  # noqa: E402
    PAPER_REAL_STYLE,
    PAPER_STYLE,
    ci95,
    color,
    controller_handles,
    controller_order,
    display_name,
    figure_formats,
    gid,
    paper_error_points,
    save_figure,
    terrain_style,
)

OVERVIEW_NAME = "overview"
OVERVIEW_CAPTION = (
    "every controller on the paper's evaluations: close- and far-range mean error (paper Sec. IV-B), workspace "
    "volume reached (Fig. 6), largest base push survived (Fig. 7), payload error (Sec. IV-A), fall rates and the "
    "loco-pedipulation map of teleop_tracking (swing foot in the air while walking against the error while the "
    "target moves); "
    "the paper's numbers are marked, 95 % intervals drawn as error bars."
)
# (experiment, short label) of the fall-rate panel, in this order
FALL_EXPERIMENTS = [
    ("close_range_tracking", "close range"),
    ("far_range_tracking", "far range"),
    ("close_range_workspace", "workspace"),
    ("step_response", "step response"),
    ("base_disturbance", "base push"),
    ("payload", "payload"),
    ("slippery", "slippery"),
    ("teleop_tracking", "teleop"),
    ("carry", "carry"),
]
LOCO_MAP_EXPERIMENT = "teleop_tracking"
_DIR_ORDER = ["+x", "-x", "+y", "-y", "+z", "-z"]
SECOND_PROFILE_ALPHA = 0.45  # the second profile's dots: faded, just under the ideal ones
SECOND_PROFILE_OFFSET = 0.24


def second_profile(runs: dict) -> str | None:
    """The profile of the ``EXPERIMENT.PROFILE`` tables among ``runs`` (keyed by folder), if any."""
    names = sorted(k.partition(".")[2] for k in runs if "." in k and k.partition(".")[0] in runs)
    return names[0] if names else None


def _not_run(ax) -> None:
    ax.text(0.5, 0.5, "not run", transform=ax.transAxes, ha="center", va="center", color="gray")
    ax.set_yticks([])


def _rows(ax, run: Run, ctrls: list[str]) -> dict[tuple[str, str], float]:
    """One row per controller (top to bottom) present in ``run``; ground types side by side within it."""
    here = [c for c in ctrls if c in run.controllers]
    n_t = len(run.terrains)
    w = 0.5 / max(1, n_t)
    pos = {(c, t): k + (j - (n_t - 1) / 2) * w for k, c in enumerate(here) for j, t in enumerate(run.terrains)}
    ax.set_yticks(range(len(here)), [display_name(c) for c in here])
    ax.set_ylim(len(here) - 0.5, -0.5)
    ax.grid(False, axis="y")
    return pos


def _dot(
    ax,
    y: float,
    v: float | None,
    c: str,
    t: str,
    ci: tuple[float, float] | None,
    marker: str | None = None,
    ms=6,
    profile: str | None = None,
):
    if v is None or not np.isfinite(v):
        return
    extra = {} if profile is None else {"alpha": SECOND_PROFILE_ALPHA}
    xerr = None if ci is None else [[max(v - ci[0], 0.0)], [max(ci[1] - v, 0.0)]]
    ax.errorbar(
        [v],
        [y],
        xerr=xerr,
        fmt=marker or terrain_style(t)["marker"],
        color=color(c),
        mfc=color(c) if t == "flat" else "white",
        mec=color(c),
        ms=ms,
        capsize=3,
        lw=1.2,
        gid=gid(c, terrain=t) if profile is None else gid(c, terrain=t, profile=profile),
        **extra,
    )


def _value_panel(
    ax, run: Run | None, ctrls: list[str], key: str, paper: bool = True, second: tuple[str, Run] | None = None
) -> set[str]:
    """Per controller and ground type the summary's ``key`` as a dot; returns the paper markers drawn.
    ``second``: (profile, run) of the same experiment under another profile, drawn faded under each dot."""
    if run is None:
        _not_run(ax)
        return set()
    pos = _rows(ax, run, ctrls)
    for (c, t), y in pos.items():
        v = run.stats(c, t).get(key)
        _dot(ax, y, v, c, t, ci95(run.stats(c, t), key, v))
        if second is not None and c in second[1].controllers:
            v2 = second[1].stats(c, t).get(key)
            _dot(ax, y + SECOND_PROFILE_OFFSET, v2, c, t, ci95(second[1].stats(c, t), key, v2), profile=second[0])
    drawn = set()
    if paper:
        for who, where, v in paper_error_points(run.summary.get("paper", {})):
            if (who, run.terrains[0]) in pos:
                style = PAPER_STYLE if where == "sim" else PAPER_REAL_STYLE
                ax.plot([v], [pos[(who, run.terrains[0])] - 0.25], **style)  # just above its controller's dot
                drawn.add(where)
    return drawn


def _table(ax, rows: list[tuple[str, str]], cols: list[str], grid: np.ndarray, text, cmap: str, vmax: float) -> None:
    """A table of shaded cells with their values written in; one row per (controller, ground type)."""
    ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0, vmax=vmax, aspect="auto")
    for i in range(len(rows)):
        for j in range(len(cols)):
            ax.text(j, i, text(i, j), ha="center", va="center", fontsize=7, color="k")
    several = len({t for _, t in rows}) > 1
    ax.set_yticks(range(len(rows)), [display_name(c, 99) + (f" ({t})" if several else "") for c, t in rows])
    for tick, (c, _) in zip(ax.get_yticklabels(), rows, strict=True):
        tick.set_color(color(c))
    ax.set_xticks(range(len(cols)), cols, rotation=90 if max((len(c) for c in cols), default=0) > 4 else 0)
    ax.grid(False)


def _push_panel(ax, run: Run | None, ctrls: list[str], second: tuple[str, Run] | None = None) -> None:
    """Largest constant base push survived, per controller (rows) and direction (columns), in newtons;
    ``second``: (profile, run) under another profile, a column ``DIRECTION PROFILE`` after each direction."""
    if run is None:
        _not_run(ax)
        return
    rows = [(c, t) for c in ctrls if c in run.controllers for t in run.terrains]
    dirs = sorted(
        {d for (c, t) in rows for d in (run.stats(c, t).get("max_force_survived_n") or {})},
        key=lambda d: (_DIR_ORDER.index(d) if d in _DIR_ORDER else 9, d),
    )
    top = max((float(f) for f in run.experiment.get("sweep", {}).get("magnitudes_n", [])), default=None)
    cols = [(run, d, d) for d in dirs]
    if second is not None:
        cols = [col for d in dirs for col in ((run, d, d), (second[1], d, f"{d} {second[0]}"))]
    grid = np.full((len(rows), len(cols)), np.nan)
    for i, (c, t) in enumerate(rows):
        for j, (r, d, _) in enumerate(cols):
            surv = (r.stats(c, t).get("max_force_survived_n") or {}) if c in r.controllers else {}
            if surv.get(d) is not None:
                grid[i, j] = float(surv[d])

    def text(i, j):
        v = grid[i, j]
        if np.isnan(v):
            return "–"
        return f"≥{v:.0f}" if top is not None and v >= top else f"{v:.0f}"

    ref = float((run.summary.get("paper") or {}).get("max_push_n") or 132)
    _table(ax, rows, [label for _, _, label in cols], grid, text, "Greens", 2.2 * ref)


def _fall_panel(ax, runs: dict[str, Run], ctrls: list[str], profile: str | None = None) -> None:
    """Fall rates as a table of shaded cells: one row per controller (and ground type), one column per experiment
    (and, for an experiment also run under ``profile``, a column ``LABEL PROFILE`` after it)."""
    present = [
        col
        for e, lab in FALL_EXPERIMENTS
        if e in runs
        for col in ((e, lab), *(((f"{e}.{profile}", f"{lab} {profile}"),) if f"{e}.{profile}" in runs else ()))
    ]
    terrains = sorted({t for e, _ in present for t in runs[e].terrains}, key=lambda t: (t != "flat", t))
    rows = [(c, t) for c in ctrls for t in terrains]
    grid = np.full((len(rows), len(present)), np.nan)
    for j, (e, _) in enumerate(present):
        for i, (c, t) in enumerate(rows):
            if c in runs[e].controllers and t in runs[e].terrains:
                fr = runs[e].stats(c, t).get("fall_rate")
                grid[i, j] = np.nan if fr is None else 100 * fr
    keep = ~np.all(np.isnan(grid), axis=1)  # no row for a controller on a ground it never ran on
    rows = [r for r, k in zip(rows, keep, strict=True) if k]
    grid = grid[keep]
    _table(
        ax,
        rows,
        [lab for _, lab in present],
        grid,
        lambda i, j: "–" if np.isnan(grid[i, j]) else f"{grid[i, j]:.0f}",
        "Reds",
        130,
    )
    ax.set_title("(f) falls [%] per experiment")


def _loco_map_panel(ax, run: Run | None, ctrls: list[str]) -> None:
    """(g): per controller and ground type, the share of walking time with the swing foot in the air (x) against
    the tracking error while the target moves (y); hollow at x = 0: never walked."""
    ax.set_title("(g) teleop: loco-pedipulation map")
    if run is None:
        ax.text(0.5, 0.5, f"{LOCO_MAP_EXPERIMENT} not run", transform=ax.transAxes, ha="center", va="center")
        ax.set_yticks([])
        return
    for c in [c for c in ctrls if c in run.controllers]:
        for t in run.terrains:
            st = run.stats(c, t)
            y, share = st.get("moving_error_mean_m_mean"), st.get("swing_air_share")
            if y is None:
                continue
            x = 0.0 if share is None else share
            yci, xci = st.get("moving_error_mean_m_mean_ci95"), st.get("swing_air_share_ci95")
            ax.errorbar(
                [x],
                [y],
                xerr=[[x - xci[0]], [xci[1] - x]] if xci and share is not None else None,
                yerr=[[y - yci[0]], [yci[1] - y]] if yci else None,
                fmt=terrain_style(t)["marker"],
                color=color(c),
                mfc="white" if share is None or t != "flat" else color(c),
                mec=color(c),
                ms=6,
                capsize=2,
                lw=1.0,
                gid=gid(c, terrain=t, panel="loco_map"),
            )
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(bottom=0)
    ax.set_xlabel("swing foot in the air [share of walking]")
    ax.set_ylabel("error while moving [m]")


def draw_overview(runs: dict[str, Run]) -> Figure:
    """The overview figure from the runs of a results root (keyed by experiment name)."""
    runs = {k: v for k, v in runs.items() if k != "stand_still"}  # stand only; not a comparison
    ctrls = controller_order({c for r in runs.values() for c in r.controllers} - {"stand"})
    fig, axes = plt.subplot_mosaic("abwg;pmff", figsize=(15.5, 6.4), layout="constrained")
    a, b, w, g, p, m, f = (axes[k] for k in "abwgpmf")
    prof = second_profile(runs)

    def second(exp: str) -> tuple[str, Run] | None:
        return (prof, runs[f"{exp}.{prof}"]) if prof and f"{exp}.{prof}" in runs else None

    close, far = "close_range_tracking", "far_range_tracking"
    drawn = _value_panel(a, runs.get(close), ctrls, "mean_error_m", second=second(close))
    a.set_title("(a) close-range tracking: mean error")
    drawn |= _value_panel(b, runs.get(far), ctrls, "mean_error_m", second=second(far))
    b.set_title("(b) far-range tracking: mean error")
    for ax in (a, b, m):
        ax.set_xlabel("mean final error [m]")
    ws = runs.get("close_range_workspace")
    _value_panel(w, ws, ctrls, "volume_m3", paper=False)
    ref_handles = []
    if ws is not None:
        o = (ws.summary.get("oracles") or {}).get("fixed_base_ik") or {}
        if o.get("volume_m3") is not None:
            w.axvline(o["volume_m3"], color=color("fixed_base_ik"), ls="--", lw=1)
            ref_handles.append(
                Line2D([], [], color=color("fixed_base_ik"), ls="--", label="fixed-base IK set (kinematic)")
            )
    w.set_xlabel("workspace volume reached [m³]")
    w.set_title("(c) close-range workspace reached")
    push = runs.get("base_disturbance")
    _push_panel(p, push, ctrls, second=second("base_disturbance"))
    ref = (push.summary.get("paper") or {}).get("max_push_n") if push is not None else None
    p.set_title(
        "(d) largest constant base push survived [N]\nper direction"
        + (f" (paper: {ref:g} N, real robot)" if ref else "")
    )
    _value_panel(m, runs.get("payload"), ctrls, "mean_error_m", paper=False, second=second("payload"))
    m.set_title("(e) 0-3 kg payload at the foot: mean error")
    for ax in (a, b, w, m):  # from zero, with room for a dot at zero
        ax.set_xlim(0, max(ax.get_xlim()[1], 1e-6))
        ax.set_xlim(-0.04 * ax.get_xlim()[1], ax.get_xlim()[1])
    _fall_panel(f, runs, ctrls, prof)
    _loco_map_panel(g, runs.get(LOCO_MAP_EXPERIMENT), ctrls)
    styles: list = []
    if "sim" in drawn:
        styles.append(Line2D([], [], **{**PAPER_STYLE, "label": "paper, simulation"}))
    if "real" in drawn:
        styles.append(Line2D([], [], **{**PAPER_REAL_STYLE, "label": "paper, real robot"}))
    styles += ref_handles
    if prof and any(second(e) for e in ("close_range_tracking", "far_range_tracking", "payload")):
        label = f"{prof} profile (faded, below)"
        styles.append(Line2D([], [], color="k", ls="none", marker="o", alpha=SECOND_PROFILE_ALPHA, label=label))
    marks: list = []
    terrains = sorted({t for r in runs.values() for t in r.terrains}, key=lambda t: (t != "flat", t))
    if len(terrains) > 1:
        marks += [
            Line2D([], [], color="k", ls="none", marker="o", mfc="k" if t == "flat" else "white", label=f"{t} ground")
            for t in terrains
        ]
    fig.legend(handles=controller_handles(ctrls), loc="outside right upper", frameon=False, title="controller")
    if marks:
        fig.legend(handles=marks, loc="outside right lower", frameon=False, title="markers")
    if styles:
        fig.legend(handles=styles, loc="outside lower center", ncol=len(styles), frameon=False)
    fig.suptitle(
        "pedibench overview: every controller on the paper's evaluations (error bars: 95 % CI where available)"
    )
    return fig


def load_runs(root: Path) -> dict[str, Run]:
    runs = {}
    for d in run_dirs(root):
        run = load_run(d)
        if run.rows:
            runs[d.name] = run  # by folder: a second table of one experiment (e.g. NAME.realistic) keeps its own
    return runs


def plot_overview(root: str | Path) -> list[Path]:
    """Draw ``root/overview.png`` (and ``.pdf`` unless every run is quick) from the experiment runs under ``root``."""
    root = Path(root)
    runs = load_runs(root)
    if not runs:
        return []
    quick = all(r.prov.get("config", {}).get("quick") for r in runs.values())
    return save_figure(draw_overview(runs), root, OVERVIEW_NAME, figure_formats(quick))
