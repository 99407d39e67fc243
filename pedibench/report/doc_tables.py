"""Tables of numbers in the docs, generated from ``results/*/summary.json`` so that they cannot drift.

A table in README.md or docs/*.md sits between two markers::

    <!-- pedibench:table NAME -->
    | ... generated ... |
    <!-- /pedibench:table -->

``pedibench reproduce --summary-only`` rewrites everything between them (``update_docs``); the text around
the markers is never touched, and ``check_docs`` lists the tables that no longer match the results.

NAME is one of ``TABLES`` (``headline``, ``scenes``, ``compare_example``) or

- ``summary:EXPERIMENT:KEY[,KEY...]``: one row per controller of that experiment, one column per summary key
  (``mean_error_m``, ``fall_rate``, ...) of its headline terrain, with the 95 % interval where the summary
  has one (``KEY_ci95``); ``EXPERIMENT@TERRAIN`` picks another terrain (``far_range_tracking@rough``);
- ``compare:EXPERIMENT:A,B``: the output of ``pedibench compare RESULTS -c A -c B -e EXPERIMENT`` as a code
  block (the paired verdicts, read from the tables).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pedibench.core.errors import PedibenchError, UnknownNameError, read_json

BEGIN = re.compile(r"<!-- pedibench:table (?P<name>\S+) -->")
END = "<!-- /pedibench:table -->"
HIDDEN_CONTROLLERS = ("stand",)  # the reference that only stands: not a contender in any table


@dataclass(frozen=True)
class Column:
    """One column: ``key`` of ``experiment``'s summary (headline terrain, or ``terrain``)."""

    label: str
    experiment: str
    key: str
    terrain: str | None = None


def _fmt(value, ci=None) -> str:
    """4 decimals (2 from 10 up), with the 95 % interval in brackets when given; "–" for a missing value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    digits = 2 if abs(value) >= 10 else 4
    s = f"{value:.{digits}f}"
    if ci and len(ci) == 2 and all(isinstance(c, int | float) for c in ci):
        s += f" [{ci[0]:.{digits}f}–{ci[1]:.{digits}f}]"
    return s


def _fmt_key(key: str, value, ci=None) -> str:
    """Rates, fractions and shares (keys ending so) with 2 decimals, everything else as ``_fmt``."""
    if key.endswith(("rate", "fraction", "share")) and isinstance(value, int | float):
        if ci and len(ci) == 2:
            return f"{value:.2f} [{ci[0]:.2f}–{ci[1]:.2f}]"
        return f"{value:.2f}"
    return _fmt(value, ci)


def _summary(results: Path, experiment: str) -> dict:
    path = results / experiment / "summary.json"
    if not path.exists():
        raise PedibenchError(f"doc table: no {path} (run the experiment, or `pedibench reproduce --summary-only`)")
    return read_json(path)


def _figures(summary: dict, controller: str, terrain: str | None) -> dict:
    top = summary.get("controllers", {}).get(controller, {})
    if terrain is None or terrain == summary.get("headline_terrain"):
        return top
    return (top.get("by_terrain") or {}).get(terrain, {})


def controller_table(results: Path, columns: list[Column]) -> str:
    """Rows: every controller of the columns' experiments (sorted); cells: the column's figure or "–"."""
    summaries = {c.experiment: _summary(results, c.experiment) for c in columns}
    ctrls = sorted({k for s in summaries.values() for k in s.get("controllers", {})} - set(HIDDEN_CONTROLLERS))
    lines = ["| controller | " + " | ".join(c.label for c in columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for ctrl in ctrls:
        cells = []
        for c in columns:
            f = _figures(summaries[c.experiment], ctrl, c.terrain)
            cells.append(_fmt_key(c.key, f.get(c.key), f.get(f"{c.key}_ci95")))
        lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


HEADLINE = [
    Column("close-range mean error [m]", "close_range_tracking", "mean_error_m"),
    Column("far-range mean error [m]", "far_range_tracking", "mean_error_m"),
    Column("far-range fall rate", "far_range_tracking", "fall_rate"),
    Column("moving-target error [m]", "teleop_tracking", "moving_error_mean_m_mean"),
    Column("swing foot in the air while walking", "teleop_tracking", "swing_air_share"),
    Column("base push: fall rate", "base_disturbance", "fall_rate"),
]
# The paper's figures for the headline's columns (its learned policy, Isaac Gym, ANYmal D; "–" where it gives
# none): close and far range in simulation (Sec. IV-B), its tripod gait keeping the foot up (1.00)
PAPER_HEADLINE = {
    "close-range mean error [m]": "0.037",
    "far-range mean error [m]": "0.043",
    "swing foot in the air while walking": "1.00 (three legs)",
}
SECOND_PROFILE = "realistic"  # the headline experiments' twin tables: EXPERIMENT.realistic (pedibench reproduce)


def _headline(results: Path) -> str:
    """The headline figures, each default controller under ``ideal`` and, in the row under it, under
    ``realistic`` (read from the ``EXPERIMENT.realistic`` tables where they exist; "–" where one was not run)."""
    ideal = controller_table(results, HEADLINE).splitlines()
    twins = [Column(c.label, f"{c.experiment}.{SECOND_PROFILE}", c.key, c.terrain) for c in HEADLINE]
    if not all((results / c.experiment / "summary.json").exists() for c in twins):
        return "\n".join(ideal)
    other = {line.split(" | ", 1)[0]: line for line in controller_table(results, twins).splitlines()[2:]}
    lines = [ideal[0].replace("| controller |", "| controller | profile |"), "|---" + ideal[1]]
    for line in ideal[2:]:
        head, rest = line.split(" | ", 1)
        if ":" in head:  # variants (mpc_wbc:gait=trot, ...) are in SUMMARY.md; the headline has the defaults
            continue
        lines.append(f"{head} | ideal | {rest}")
        twin = other[head].split(" | ", 1)[1] if head in other else " | ".join(["–"] * len(HEADLINE)) + " |"
        lines.append(f"{head} | {SECOND_PROFILE} | {twin}")
    lines.append(
        "| paper (learned, ANYmal D) | simulation | "
        + " | ".join(PAPER_HEADLINE.get(c.label, "–") for c in HEADLINE)
        + " |"
    )
    return "\n".join(lines)


def _scenes(results: Path) -> str:
    """Success rate of every task scene in ``results`` (kind "scene"), one column per scene."""
    names = sorted(p.parent.name for p in results.glob("*/summary.json") if read_json(p).get("kind") == "scene")
    if not names:
        raise PedibenchError(f"doc table scenes: no scene experiment in {results}")
    return controller_table(results, [Column(n, n, "success_rate") for n in names])


def compare_block(results: Path, experiment: str, a: str, b: str) -> str:
    """``pedibench compare`` of controllers ``a`` and ``b`` on ``experiment``, with its command line."""
    from pedibench.report.compare import compare, format_report

    report = format_report(compare(results, None, controllers=[a, b], experiments=[experiment]))
    return f"```\n$ pedibench compare {Path(results).name} -c {a} -c {b} -e {experiment}\n{report}\n```"


TABLES: dict[str, Callable[[Path], str]] = {
    "headline": _headline,
    "scenes": _scenes,
    "compare_example": lambda results: compare_block(results, "close_range_workspace", "learned", "wbc_qp"),
}


def render(name: str, results: Path) -> str:
    """The markdown of table ``name`` from the summaries in ``results``."""
    if name.startswith("summary:"):
        parts = name.split(":")
        if len(parts) != 3 or not parts[1] or not parts[2]:
            raise PedibenchError(f"doc table {name!r}: expected summary:EXPERIMENT[@TERRAIN]:KEY[,KEY...]")
        experiment, _, terrain = parts[1].partition("@")
        keys = parts[2].split(",")
        return controller_table(Path(results), [Column(k, experiment, k, terrain or None) for k in keys])
    if name.startswith("compare:"):
        parts = name.split(":")
        pair = parts[2].split(",") if len(parts) == 3 else []
        if len(pair) != 2 or not parts[1] or not all(pair):
            raise PedibenchError(f"doc table {name!r}: expected compare:EXPERIMENT:A,B")
        return compare_block(Path(results), parts[1], *pair)
    if name not in TABLES:
        raise UnknownNameError("doc table", name, [*TABLES, "summary:EXPERIMENT:KEY", "compare:EXPERIMENT:A,B"])
    return TABLES[name](Path(results))


def _spans(text: str, where: str) -> list[tuple[str, int, int]]:
    """(name, start, end) of each marked table's content: from after the opening marker's line to the
    closing marker."""
    out = []
    pos = 0
    while (m := BEGIN.search(text, pos)) is not None:
        start = text.find("\n", m.end())
        start = len(text) if start < 0 else start + 1
        end = text.find(END, start)
        nested = BEGIN.search(text, m.end())
        if end < 0 or (nested is not None and nested.start() < end):
            line = text.count("\n", 0, m.start()) + 1
            raise PedibenchError(f"{where}:{line}: table {m.group('name')!r} has no closing {END}")
        out.append((m.group("name"), start, end))
        pos = end + len(END)
    return out


def fill(text: str, results: Path, where: str = "<text>") -> str:
    """``text`` with every marked table regenerated from ``results``."""
    pieces, last = [], 0
    for name, start, end in _spans(text, where):
        pieces += [text[last:start], render(name, results), "\n"]
        last = end
    return "".join(pieces) + text[last:]


def doc_files(root: Path) -> list[Path]:
    """README.md and docs/*.md under ``root`` (those that exist)."""
    root = Path(root)
    return [p for p in [root / "README.md", *sorted((root / "docs").glob("*.md"))] if p.is_file()]


def update_docs(root: Path, results: Path) -> list[Path]:
    """Rewrite the marked tables of ``doc_files(root)`` from ``results``; returns the files that changed."""
    changed = []
    for p in doc_files(root):
        text = p.read_text()
        new = fill(text, results, str(p))
        if new != text:
            p.write_text(new)
            changed.append(p)
    return changed


def marked_tables(root: Path) -> list[tuple[Path, str]]:
    """(file, table name) of every marked table under ``root``."""
    return [(p, name) for p in doc_files(root) for name, _, _ in _spans(p.read_text(), str(p))]


def check_docs(root: Path, results: Path) -> list[str]:
    """One line per marked table whose content differs from what ``results`` gives (empty: all match)."""
    stale = []
    for p in doc_files(root):
        text = p.read_text()
        for name, start, end in _spans(text, str(p)):
            if text[start:end] != render(name, results) + "\n":
                stale.append(f"{p}: table {name!r} does not match {results} (pedibench reproduce --summary-only)")
    return stale
