"""The figures' shared look: one colour per controller, one line style and marker per terrain or direction.

Every figure (each family of :mod:`pedibench.report.figures.registry`, and the overview) takes its colours,
styles, legends and error bars from here, so a controller, terrain or direction added later looks the same
everywhere.

Colours are the Okabe-Ito colour-blind-safe set. The mapping is fixed for the known controllers
(``CONTROLLER_COLORS``); a variant ``name:arg`` of a known controller gets a darker shade of its colour;
any other name (``onnx:PATH``, a user's controller) gets one of ``EXTRA_COLORS`` chosen by a CRC-32 of
the name, so it is the same in every figure and every process.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

# Okabe & Ito (2008). learned = blue and fixed_base_ik = orange, as the paper's Fig. 6 draws them.
CONTROLLER_COLORS: dict[str, str] = {
    "learned": "#0072B2",
    "fixed_base_ik": "#E69F00",
    "wbc_qp": "#009E73",
    "placo_wbik": "#CC79A7",
    "mpc_wbc": "#D55E00",
    "stand": "#555555",
}
# For every other controller (Okabe-Ito sky blue, then Paul Tol's colour-blind-safe "muted" set).
EXTRA_COLORS = ["#56B4E9", "#882255", "#999933", "#332288", "#DDCC77", "#117733", "#661100", "#6699CC"]
CONTROLLER_ORDER = list(CONTROLLER_COLORS)

# Terrains: line style, marker, and for boxes/bars a fill hatch.
TERRAIN_STYLE: dict[str, dict[str, Any]] = {
    "flat": {"ls": "-", "marker": "o", "hatch": None, "fill_alpha": 0.55},
    "rough": {"ls": "--", "marker": "s", "hatch": "///", "fill_alpha": 0.25},
}
# Force directions (control frame): line style and a marker that points the same way.
DIRECTION_STYLE: dict[str, dict[str, Any]] = {
    "+x": {"ls": "-", "marker": ">"},
    "-x": {"ls": "--", "marker": "<"},
    "+y": {"ls": "-.", "marker": "^"},
    "-y": {"ls": ":", "marker": "v"},
    "+z": {"ls": (0, (5, 1, 1, 1)), "marker": "P"},
    "-z": {"ls": (0, (1, 1)), "marker": "X"},
}
PAPER_STYLE: dict[str, Any] = {
    "marker": "*",
    "color": "black",
    "ms": 11,
    "mec": "white",
    "mew": 0.6,
    "ls": "none",
    "zorder": 6,
}
PAPER_REAL_STYLE: dict[str, Any] = {
    "marker": "D",
    "color": "none",
    "mec": "black",
    "ms": 6,
    "mew": 1.0,
    "ls": "none",
    "zorder": 6,
}
MAX_LEGEND_ENTRIES = 8


def color(controller: str) -> str:
    """Hex colour of a controller, the same in every figure."""
    if controller in CONTROLLER_COLORS:
        return CONTROLLER_COLORS[controller]
    base = controller.split(":", 1)[0]
    if base in CONTROLLER_COLORS:  # a variant such as wbc_qp:mu=0.1: a darker shade of its controller
        r, g, b = mcolors.to_rgb(CONTROLLER_COLORS[base])
        return mcolors.to_hex((r * 0.55, g * 0.55, b * 0.55))
    return EXTRA_COLORS[zlib.crc32(controller.encode()) % len(EXTRA_COLORS)]


def controller_order(names: Iterable[str]) -> list[str]:
    """Known controllers in their fixed order, then the others alphabetically (so panels line up)."""
    names = set(names)

    def key(n: str):
        base = n.split(":", 1)[0]
        i = CONTROLLER_ORDER.index(base) if base in CONTROLLER_ORDER else len(CONTROLLER_ORDER)
        return (i, n)

    return sorted(names, key=key)


# Further conditions (e.g. an experiment's scenarios): styles in the order the conditions come.
CONDITION_STYLES: list[dict[str, Any]] = [
    {"ls": "-.", "marker": "D", "hatch": "xx", "fill_alpha": 0.35},
    {"ls": ":", "marker": "^", "hatch": "..", "fill_alpha": 0.3},
    {"ls": (0, (5, 1, 1, 1)), "marker": "v", "hatch": "\\\\\\", "fill_alpha": 0.25},
    {"ls": (0, (1, 1)), "marker": "P", "hatch": "++", "fill_alpha": 0.2},
]


def terrain_style(terrain: str, index: int = 0) -> dict:
    """Style of a ground type (``flat``, ``rough``) or of the ``index``-th other condition."""
    if terrain in TERRAIN_STYLE:
        return TERRAIN_STYLE[terrain]
    if index == 0:
        return TERRAIN_STYLE["flat"]
    return CONDITION_STYLES[(index - 1) % len(CONDITION_STYLES)]


def direction_style(direction: str) -> dict:
    return DIRECTION_STYLE.get(direction, {"ls": "-", "marker": "o"})


def gid(controller: str, **tags: str) -> str:
    """Artist id naming what an artist draws; tests read it to check colours and facets."""
    return ";".join([f"ctrl={controller}", *(f"{k}={v}" for k, v in sorted(tags.items()))])


def display_name(controller: str, width: int = 18) -> str:
    """A controller's name as figures print it: ``onnx:`` paths cut to the file name, long names wrapped."""
    base, sep, arg = controller.partition(":")
    if sep and ("/" in arg or "\\" in arg):
        arg = Path(arg).name
    name = f"{base}{sep}{arg}"
    if len(name) > width and sep:
        return f"{base}{sep}\n{arg}"
    return name


def controller_handles(names: Iterable[str]) -> list[Line2D]:
    """Legend entries, one per controller; ``gid`` names the controller (tests read it)."""
    return [Line2D([], [], color=color(n), lw=2.5, marker="s", ms=6, label=display_name(n), gid=gid(n)) for n in names]


def terrain_handles(terrains: Iterable[str], kind: str = "line") -> list:
    """Legend entries for ground types: ``line`` (style and marker), ``plain`` (style only) or ``patch`` (fill)."""
    out: list = []
    for i, t in enumerate(terrains):
        st = terrain_style(t, i)
        word = f"{t} ground" if t in TERRAIN_STYLE else t
        if kind == "patch":
            face = (0.5, 0.5, 0.5, st["fill_alpha"])
            out.append(Patch(facecolor=face, edgecolor="k", hatch=st["hatch"], label=word))
        else:
            marker = st["marker"] if kind == "line" else None
            out.append(Line2D([], [], color="k", ls=st["ls"], marker=marker, ms=4, label=word))
    return out


def ci95(stats: dict, key: str, value: float | None, tol: float = 1e-9) -> tuple[float, float] | None:
    """The 95 % interval ``stats[key + '_ci95']`` if present and ``stats[key]`` is ``value``.

    The check on the value makes sure the interval belongs to the rows drawn (a summary pooled over
    terrains has an interval for the pooled mean, not for the flat rows alone).
    """
    ci = stats.get(f"{key}_ci95")
    if not ci or len(ci) != 2 or ci[0] is None or ci[1] is None or value is None:
        return None
    if stats.get(key) is None or abs(float(stats[key]) - float(value)) > tol * max(1.0, abs(float(value))):
        return None
    return float(ci[0]), float(ci[1])


def paper_error_points(paper: dict) -> list[tuple[str, str, float]]:
    """``(controller, 'sim'|'real', value)`` from keys like ``learned_sim_mean_error_m``."""
    out = []
    for key, v in (paper or {}).items():
        if not key.endswith("_mean_error_m") or not isinstance(v, int | float):
            continue
        who = key[: -len("_mean_error_m")]
        where = "sim"
        for tag in ("_sim", "_real"):
            if who.endswith(tag):
                who, where = who[: -len(tag)], tag[1:]
        out.append((who, where, float(v)))
    return out


FULL_FORMATS = ("png", "pdf")
QUICK_FORMATS = ("png",)  # a quick table is a first look: no vector copy (it is a third of the figure time)


def figure_formats(quick: bool) -> tuple[str, ...]:
    """The files a table's figures are written as: PNG, and for a full (paper-size) table also PDF."""
    return QUICK_FORMATS if quick else FULL_FORMATS


def save_figure(fig: Figure, out_dir: Path, name: str, formats: tuple[str, ...] = FULL_FORMATS) -> list[Path]:
    out = []
    for ext in formats:
        p = out_dir / f"{name}.{ext}"
        # constrained layout keeps every text and legend inside the figure; no PDF creation date, so a
        # redraw of unchanged tables leaves the files byte-identical
        fig.savefig(p, metadata={"CreationDate": None} if ext == "pdf" else None)
        out.append(p)
    plt.close(fig)
    return out
