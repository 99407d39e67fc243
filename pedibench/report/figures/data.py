"""A results run directory as the figures read it: rows, summary, oracles, provenance, ground types.

Figures never run the simulator; everything they draw comes from a :class:`Run`. ``Run.terrain(row)``
gives a row's ground type from its scenario's ``terrain`` in provenance.json (default ``flat``), so rough
scenarios (``rough_s1``, ``rough_s1/+x/132N``, ...) are told apart from flat ones without naming rules.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pedibench.core.errors import read_json
from pedibench.harness.gait_trace import base_travel_m
from pedibench.harness.results import ResultsTable
from pedibench.report.figures.style import controller_order
from pedibench.report.summary import row_terrain, row_trace, scenario_terrains, stepped, summarize


@dataclass
class Run:
    """One experiment run directory, read once."""

    dir: Path
    summary: dict
    rows: list[dict]
    oracles: dict | None
    prov: dict
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.summary["experiment"]

    @property
    def kind(self) -> str:
        return self.summary["kind"]

    @property
    def experiment(self) -> dict:
        return self.prov.get("config", {}).get("experiment", {})

    def terrain(self, row: dict) -> str:
        """Ground type of a row: its scenario's ``terrain`` (the name before any ``/``), default flat."""
        if "terrains" not in self._cache:
            self._cache["terrains"] = scenario_terrains(self.experiment)
        return row_terrain(row, self._cache["terrains"])

    @property
    def controllers(self) -> list[str]:
        return controller_order({r["key"]["controller"] for r in self.rows})

    @property
    def terrains(self) -> list[str]:
        ts = {self.terrain(r) for r in self.rows}
        return sorted(ts, key=lambda t: (t != "flat", t))

    def condition(self, row: dict) -> str:
        """What a row is compared under: its ground type, or its scenario when an experiment has several
        flat scenarios (e.g. ``close``, ``push+x``, ``payload``); rough seeds pool as ``rough``."""
        t = self.terrain(row)
        flat = [sc.get("name") for sc in self.experiment.get("scenario", []) if sc.get("terrain", "flat") == "flat"]
        if t != "flat" or len(flat) <= 1:
            return t
        return row["key"]["scenario"].split("/", 1)[0]

    @property
    def conditions(self) -> list[str]:
        """Conditions in the definition's scenario order (flat ones first), then ground types."""
        order = [sc.get("name") for sc in self.experiment.get("scenario", [])]
        cs = {self.condition(r) for r in self.rows}
        return sorted(cs, key=lambda c: (c != "flat", order.index(c) if c in order else len(order), c))

    def rows_in(self, controller: str, condition: str) -> list[dict]:
        return [r for r in self.rows if r["key"]["controller"] == controller and self.condition(r) == condition]

    def condition_stats(self, controller: str, condition: str) -> dict:
        """Like :meth:`stats`, for one condition (summarised here when conditions are not ground types)."""
        if self.conditions == self.terrains:
            return self.stats(controller, condition)
        key = f"condition:{condition}"
        if key not in self._cache:
            rows = [r for r in self.rows if self.condition(r) == condition]
            self._cache[key] = summarize(self.experiment or self.summary, rows, self.oracles)
        return self._cache[key]["controllers"].get(controller, {})

    def rows_of(self, controller: str, terrain: str | None = None) -> list[dict]:
        return [
            r
            for r in self.rows
            if r["key"]["controller"] == controller and (terrain is None or self.terrain(r) == terrain)
        ]

    def stats(self, controller: str, terrain: str) -> dict:
        """Summary figures (with any ``*_ci95`` intervals) of one controller on one ground type.

        From summary.json's ``by_terrain`` when it has one, the whole summary when the run has one
        ground type, else summarised here from the rows of that ground type.
        """
        stored = self.summary["controllers"].get(controller, {})
        if terrain in (stored.get("by_terrain") or {}):
            return stored["by_terrain"][terrain]
        if len(self.terrains) == 1:
            return stored
        key = f"summary:{terrain}"
        if key not in self._cache:
            rows = [r for r in self.rows if self.terrain(r) == terrain]
            self._cache[key] = summarize(self.experiment or self.summary, rows, self.oracles)
        return self._cache[key]["controllers"].get(controller, {})


def load_run(run_dir: str | Path) -> Run:
    run_dir = Path(run_dir)
    summary = read_json(run_dir / "summary.json")
    rows = list(ResultsTable(run_dir / "results.jsonl", read_only=True).rows())
    o = run_dir / "oracles.json"
    oracles = read_json(o) if o.exists() else None
    p = run_dir / "provenance.json"
    prov = read_json(p) if p.exists() else {}
    return Run(run_dir, summary, rows, oracles, prov)


def standing_errors(rows: list[dict]) -> np.ndarray:
    return np.array(
        [
            r["metrics"]["final_error_m"]
            for r in rows
            if r.get("metrics") and not r["metrics"]["fallen"] and r["metrics"]["final_error_m"] is not None
        ],
        float,
    )


def fall_rate(rows: list[dict]) -> float | None:
    m = [r["metrics"] for r in rows if r.get("metrics")]
    return float(np.mean([x["fallen"] for x in m])) if m else None


def run_dirs(root: Path) -> list[Path]:
    """Experiment run directories at or below ``root``."""
    root = Path(root)
    return [root] if (root / "summary.json").exists() else sorted(p.parent for p in root.glob("*/summary.json"))


# ------------------------------------------------------------------ per-episode traces (paths, footholds)

WALK_MIN_TRAVEL_M = 0.3  # an episode "walked" when it stood and its base ended this far from the start


def trace_footholds(trace: dict) -> list[np.ndarray]:
    """Per leg, (k, 2) m control-frame xy of the touchdowns (foot-contact rising edges)."""
    return [np.array(td, float).reshape(-1, 3)[:, 1:] for td in trace["touchdown"]]


def walked(row: dict) -> bool:
    """The episode stood to the end, its base ended at least WALK_MIN_TRAVEL_M from its start and every
    stance foot touched down at least MIN_STEPS times (a fall or a base sliding on planted feet also
    carries the base away: neither counts)."""
    tr = row_trace(row)
    if tr is None or (row.get("metrics") or {}).get("fallen", False) or base_travel_m(tr) < WALK_MIN_TRAVEL_M:
        return False
    return bool(stepped(row))
