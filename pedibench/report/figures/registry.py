"""Which figure each experiment gets, its caption, and the files: a plot never runs the simulator.

``plot_run(run_dir)`` draws the figure of one experiment run directory (``summary.json``,
``results.jsonl``, ``provenance.json``, ``oracles.json``) as ``<experiment>.png`` (and ``.pdf`` for a full
table), and its further figures (``EXTRA_DRAWERS``) as ``<experiment>_<suffix>.png``; ``plot_tree(root)``
draws every run below ``root`` and, at a results root, ``overview.png`` (:mod:`pedibench.report.figures.overview`).
``draw_run(run)`` returns the figure without saving it; ``figures_markdown(root)`` is SUMMARY.md's figure
section with a caption per figure.

Figures are laid out like the paper's where the paper has one (step response: Fig. 5 C/D; workspace:
Fig. 6 A/B; pushes: Fig. 7 B/C). Colours, styles, legends and error bars come from
:mod:`pedibench.report.figures.style`; every figure passes :func:`pedibench.report.figures.check.layout_problems`.
Ground types (``flat``, ``rough``; from each scenario's ``terrain`` in provenance.json) are drawn side by
side: paired boxes or bars per controller, line styles in line plots, and extra columns in the workspace.
An experiment kind without its own figure gets the tracking figure (error boxes and fall rates).
"""

from __future__ import annotations

from pathlib import Path

from matplotlib.figure import Figure

from pedibench.report.figures.common import paper_reference
from pedibench.report.figures.data import Run, load_run, run_dirs
from pedibench.report.figures.disturbance import draw_by_param, draw_disturbance
from pedibench.report.figures.loco import draw_loco, draw_loco_map
from pedibench.report.figures.overview import OVERVIEW_CAPTION, OVERVIEW_NAME, plot_overview
from pedibench.report.figures.paths import draw_paths, draw_step_walking
from pedibench.report.figures.scene import draw_scene
from pedibench.report.figures.step_response import draw_step_response
from pedibench.report.figures.style import figure_formats, save_figure
from pedibench.report.figures.tracking import draw_stand, draw_tracking
from pedibench.report.figures.workspace import draw_workspace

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
    formats = figure_formats(bool(run.prov.get("config", {}).get("quick")))
    fig = draw_run(run)
    out = [] if fig is None else save_figure(fig, run.dir, run.name, formats)
    for name, extra in draw_extras(run).items():
        out += save_figure(extra, run.dir, name, formats)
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
