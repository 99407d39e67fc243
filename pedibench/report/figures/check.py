"""Layout checks of a drawn figure, from matplotlib's own renderer extents (display pixels).

``layout_problems(fig)`` lists what makes a figure hard to read:

- two drawn texts overlap (titles, axis and tick labels, annotations, legends taken as one box each);
- a legend covers a data point (line vertices and segments, scatter points, bars and boxes);
- a legend has more than ``MAX_LEGEND_ENTRIES`` entries;
- an axis label has no unit in brackets (``"error [m]"``, ``"fall rate [%]"``);
- a text or legend reaches past the figure's edge (it would be cut off in the saved file);
- the figure has no title (suptitle) saying what is compared.

An empty list means the figure passes. The same check runs on every figure in the tests and can be run
on any figure by hand.
"""

from __future__ import annotations

import re

import numpy as np
from matplotlib.collections import LineCollection, PathCollection
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.patches import Patch
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from pedibench.report.figures.style import MAX_LEGEND_ENTRIES

_UNIT = re.compile(r"\[[^\]]+\]")
OVERLAP_PX = 1.0  # two boxes overlap when they share more than this in both width and height


def _overlap(a: Bbox, b: Bbox, px: float = OVERLAP_PX) -> bool:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return w > px and h > px


def _shown(t: Text) -> bool:
    return bool(t.get_visible() and t.get_text().strip() and t.get_alpha() != 0)


def _tick_texts(ax) -> list[Text]:
    out = []
    for axis, interval in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
        lo, hi = sorted(interval)
        span = (hi - lo) or 1.0
        for tick in axis.get_major_ticks() + axis.get_minor_ticks():
            loc = tick.get_loc()
            if loc is None or not (lo - 1e-9 * span <= loc <= hi + 1e-9 * span):
                continue  # matplotlib does not draw ticks outside the view
            out += [lab for lab in (tick.label1, tick.label2) if _shown(lab)]
        if _shown(axis.get_offset_text()):
            out.append(axis.get_offset_text())
    return out


def _texts(fig: Figure) -> list[tuple[str, Text]]:
    out: list[tuple[str, Text]] = []
    for t in fig.texts:
        if _shown(t):
            out.append(("figure text", t))
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            out += [(f"text {t.get_text()!r}", t) for t in ax.texts if _shown(t)]
            continue
        for title in (ax.title, getattr(ax, "_left_title", None), getattr(ax, "_right_title", None)):
            if isinstance(title, Text) and _shown(title):
                out.append(("title", title))
        for lab in (ax.xaxis.label, ax.yaxis.label):
            if _shown(lab):
                out.append(("axis label", lab))
        out += [("tick label", t) for t in _tick_texts(ax)]
        out += [("text", t) for t in ax.texts if _shown(t)]
    return out


def _legends(fig: Figure) -> list[Legend]:
    legs = list(fig.legends)
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None and leg.get_visible():
            legs.append(leg)
    return legs


def _densify(pts: np.ndarray, step_px: float = 2.0) -> np.ndarray:
    """Points every ``step_px`` pixels along a polyline (display coordinates)."""
    if len(pts) < 2:
        return pts
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            continue
        n = int(np.ceil(np.hypot(*(b - a)) / step_px))
        if n > 0:
            out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def _data_points(ax) -> list[tuple[str, np.ndarray]]:
    """Display coordinates of everything drawn as data in ``ax`` (clipped to the axes)."""
    out = []
    for ln in ax.lines:
        if not ln.get_visible() or len(ln.get_xydata()) == 0:
            continue
        pts = ln.get_transform().transform(np.asarray(ln.get_xydata(), float))
        if ln.get_linestyle() not in ("None", "none", " ", ""):
            pts = _densify(pts)
        out.append((str(ln.get_label() or "line"), pts))
    for c in ax.collections:
        if not c.get_visible():
            continue
        offsets = np.asarray(c.get_offsets()) if isinstance(c, PathCollection) else np.zeros((0, 2))
        if isinstance(c, PathCollection) and len(offsets):
            out.append((str(c.get_label() or "points"), c.get_offset_transform().transform(offsets)))
        elif isinstance(c, LineCollection):
            for seg in c.get_segments():
                if len(seg):
                    out.append((str(c.get_label() or "segments"), _densify(c.get_transform().transform(seg))))
    return out


def _data_patches(ax, renderer) -> list[tuple[str, Bbox]]:
    return [
        (str(p.get_label() or "patch"), p.get_window_extent(renderer))
        for p in ax.patches
        if p.get_visible() and isinstance(p, Patch) and p.get_alpha() != 0
    ]


def layout_problems(fig: Figure) -> list[str]:
    """What makes ``fig`` hard to read; empty when it passes (see the module docstring)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]  # Agg canvas (matplotlib.use("Agg"))
    problems: list[str] = []
    legends = _legends(fig)
    boxes: list[tuple[str, Bbox]] = [
        (f"{kind} {t.get_text()!r}", t.get_window_extent(renderer)) for kind, t in _texts(fig)
    ]
    boxes += [(f"legend ({len(leg.get_texts())} entries)", leg.get_window_extent(renderer)) for leg in legends]
    fb = fig.bbox
    for name, bb in boxes:
        if bb.x0 < fb.x0 - 1 or bb.y0 < fb.y0 - 1 or bb.x1 > fb.x1 + 1 or bb.y1 > fb.y1 + 1:
            problems.append(f"{name} is cut off at the figure's edge")
    for i, (na, a) in enumerate(boxes):
        for nb, b in boxes[i + 1 :]:
            if _overlap(a, b):
                problems.append(f"{na} overlaps {nb}")
    for leg in legends:
        lb = leg.get_window_extent(renderer)
        n = len([t for t in leg.get_texts() if t.get_text().strip()])
        if n > MAX_LEGEND_ENTRIES:
            problems.append(f"legend has {n} entries (at most {MAX_LEGEND_ENTRIES})")
        inner = Bbox.from_extents(lb.x0 + 1, lb.y0 + 1, lb.x1 - 1, lb.y1 - 1)
        for ax in fig.axes:
            ab = ax.get_window_extent(renderer)
            for label, pts in _data_points(ax):
                pts = pts[np.all(np.isfinite(pts), axis=1)]
                inside_ax = (pts[:, 0] >= ab.x0) & (pts[:, 0] <= ab.x1) & (pts[:, 1] >= ab.y0) & (pts[:, 1] <= ab.y1)
                hit = inside_ax & (pts[:, 0] > inner.x0) & (pts[:, 0] < inner.x1)
                hit &= (pts[:, 1] > inner.y0) & (pts[:, 1] < inner.y1)
                if hit.any():
                    problems.append(f"legend covers data of {label!r} in axes {ax.get_title()!r}")
                    break
            else:
                for label, pb in _data_patches(ax, renderer):
                    clipped = Bbox.intersection(pb, ab)
                    if clipped is not None and _overlap(clipped, inner):
                        problems.append(f"legend covers patch {label!r} in axes {ax.get_title()!r}")
                        break
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            continue
        for which, lab in (("x", ax.get_xlabel()), ("y", ax.get_ylabel())):
            if lab.strip() and not _UNIT.search(lab):
                problems.append(f"{which} label {lab!r} has no [unit]")
    sup = fig.get_suptitle()
    if not sup.strip():
        problems.append("figure has no title (suptitle)")
    return problems
