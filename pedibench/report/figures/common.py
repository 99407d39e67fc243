"""What every figure family shares: matplotlib's backend and defaults, titles, legends outside the axes,
the "fell" marker and the paper reference of an experiment's description."""

from __future__ import annotations

import re
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from pedibench.report.figures.data import Run  # noqa: E402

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


def experiment_title(name: str) -> str:
    """An experiment's name as words in a title (``close_range_tracking`` -> ``close-range tracking``)."""
    return name.replace("_", " ").replace("close range", "close-range").replace("far range", "far-range")


def terrain_note(run: Run) -> str:
    """``", flat vs rough ground"`` for a title when the run compares ground types, else ``""``."""
    return f", {' vs '.join(run.terrains)} {GROUND}" if len(run.terrains) > 1 else ""


def legend_right(fig: Figure, handles: list, title: str | None = None, loc: str = "outside right center") -> None:
    """One legend outside the axes (right of them by default); nothing without handles."""
    if handles:
        kw: dict[str, Any] = {"loc": loc, "frameon": False, **({"title": title} if title else {})}
        fig.legend(handles=handles, **kw)


def style_legend(fig: Figure, handles: list) -> None:
    """Markers and line styles (not controllers) in one row under the figure."""
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 4), frameon=False)


def fell_handle(label: str = "fell (× where it fell)") -> Line2D:
    """The legend entry of the × drawn where an episode fell."""
    return Line2D([], [], color="k", marker="x", ls="none", ms=7, label=label)


def paper_reference(description: str) -> str | None:
    """``'Fig. 5'`` / ``'Sec. IV-B'`` from a description starting ``Paper Fig. 5: ...``; None without one."""
    m = re.match(r"\s*Paper\s+((?:Fig|Sec|Table)\.?\s*[^:(]+?)\s*[:(]", description or "")
    return m.group(1).strip() if m else None
