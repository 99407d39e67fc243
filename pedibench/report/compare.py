"""``pedibench compare``: is controller A better than controller B, on the same episodes?

Rows of A and B are paired when they share (experiment, scenario, episode, seed) and the
target; every controller of a run meets the same targets, seeds and terrain, so the paired
differences are much sharper than a comparison of two means. Per experiment and terrain:

- final error (pairs where both stood): mean of A - B with a 95 % BCa interval and the
  Wilcoxon signed-rank test; "better" needs both to exclude zero at 5 %;
- falls, stance kept and (workspace) target reached: exact McNemar on the paired outcomes.

Like the summaries, this reads results files only. No correction is made for comparing
several figures at once: with a dozen verdicts, one "better" at p near 0.05 can be chance.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.harness.results import ResultsTable
from pedibench.report.stats import McNemar, PairedDifference, mcnemar_exact, paired_difference
from pedibench.report.summary import reached, row_terrain, scenario_terrains

TARGET_ATOL_M = 1e-9  # rows are paired only if their targets agree to this (they are the same numbers)


@dataclass(frozen=True)
class Run:
    """One experiment's results folder, read once."""

    path: Path
    experiment: dict  # the resolved definition from provenance.json
    quick: bool | None
    rows: list[dict]

    @property
    def name(self) -> str:
        return self.experiment["name"]

    def controllers(self) -> set[str]:
        return {r["key"]["controller"] for r in self.rows}


def load_runs(root: str | Path) -> dict[str, Run]:
    """Experiment name -> run, for a run folder or a tree of them (e.g. ``results/``)."""
    root = Path(root)
    if not root.is_dir():
        raise PedibenchError(f"{root}: no such results folder")
    dirs = [root] if (root / "results.jsonl").exists() else sorted(p.parent for p in root.glob("*/results.jsonl"))
    runs: dict[str, Run] = {}
    for d in dirs:
        prov_path = d / "provenance.json"
        if not prov_path.exists():
            raise PedibenchError(f"{d}: results.jsonl without provenance.json; not a pedibench run folder")
        try:
            prov = json.loads(prov_path.read_text())
            exp = prov["config"]["experiment"]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise PedibenchError(f"{prov_path}: unreadable provenance ({exc})") from None
        rows = list(ResultsTable(d / "results.jsonl", read_only=True).rows())
        runs[exp["name"]] = Run(d, exp, prov["config"].get("quick"), rows)
    if not runs:
        raise PedibenchError(f"{root}: no results (results.jsonl) in it or in its sub-folders")
    return runs


def _pair_key(row: dict) -> tuple:
    k = row["key"]
    return (k["experiment"], k["scenario"], k["episode"], k["seed"])


def _same_target(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=0.0, atol=TARGET_ATOL_M))


def pair_rows(rows_a: list[dict], rows_b: list[dict]) -> tuple[list[tuple[dict, dict]], int]:
    """Pairs (row of A, row of B) with one key and one target; also how many keys matched but not targets."""
    by_key = {_pair_key(r): r for r in rows_b}
    pairs, mismatched = [], 0
    for ra in sorted(rows_a, key=_pair_key):
        rb = by_key.get(_pair_key(ra))
        if rb is None:
            continue
        if _same_target(ra.get("target"), rb.get("target")):
            pairs.append((ra, rb))
        else:
            mismatched += 1
    return pairs, mismatched


def _mm(x: float) -> str:
    return f"{x * 1000:.1f}"


def error_verdict(d: PairedDifference | None, a: str, b: str) -> str:
    if d is None:
        return "no episode in which both stood"
    ci = d.ci95
    if d.significant and ci is not None:
        if d.mean_diff < 0:
            return f"{a} is better than {b} by {_mm(-d.mean_diff)} mm [{_mm(-ci[1])}, {_mm(-ci[0])}]"
        return f"{b} is better than {a} by {_mm(d.mean_diff)} mm [{_mm(ci[0])}, {_mm(ci[1])}]"
    diff = f"{a} - {b} = {d.mean_diff * 1000:+.1f} mm"
    if ci is not None:
        diff += f" [{ci[0] * 1000:+.1f}, {ci[1] * 1000:+.1f}]"
    if d.tests_disagree:
        return f"no clear difference: {diff} (interval and test disagree)"
    return f"no detectable difference: {diff}"


@dataclass(frozen=True)
class Outcome:
    """How to say a yes/no outcome: e.g. falls ("falls more often", "neither fell", "both always fell")."""

    noun: str
    more: str
    none: str
    every: str


FELL = Outcome("falls", "falls more often", "neither fell", "both fell every time")
STANCE = Outcome(
    "stance kept", "keeps its stance more often", "neither kept its stance", "both always kept their stance"
)
REACHED = Outcome("targets reached", "reaches more targets", "neither reached a target", "both reached every target")


def outcome_verdict(m: McNemar, a: str, b: str, o: Outcome) -> str:
    counts = f"{a} {m.count_a}/{m.n_pairs}, {b} {m.count_b}/{m.n_pairs}"
    if m.count_a == m.count_b == 0:
        return f"{o.none} ({m.n_pairs} episodes)"
    if m.count_a == m.count_b == m.n_pairs:
        return f"{o.every} ({m.n_pairs} episodes)"
    if m.significant:
        first, second = (a, b) if m.count_a > m.count_b else (b, a)
        return f"{first} {o.more} than {second} ({counts}; McNemar p = {m.p:.2g})"
    return f"no detectable difference in {o.noun} ({counts}; McNemar p = {m.p:.2g})"


def compare_pairs(experiment: dict, pairs: list[tuple[dict, dict]], a: str, b: str) -> dict:
    """Every paired figure over ``pairs`` (rows of one experiment and terrain)."""
    done = [(ra, rb) for ra, rb in pairs if ra.get("metrics") and rb.get("metrics")]
    ma = [ra["metrics"] for ra, _ in done]
    mb = [rb["metrics"] for _, rb in done]
    both_up = [
        (x["final_error_m"], y["final_error_m"])
        for x, y in zip(ma, mb, strict=True)
        if not x["fallen"] and not y["fallen"] and x["final_error_m"] is not None and y["final_error_m"] is not None
    ]
    out: dict = {
        "n_shared": len(pairs),
        "n_failed": len(pairs) - len(done),  # an episode raised on at least one side
    }
    d = paired_difference([e for e, _ in both_up], [e for _, e in both_up]) if both_up else None
    out["final_error_m"] = {**(d.as_dict() if d else {"n_pairs": 0}), "verdict": error_verdict(d, a, b)}
    if done:
        fell = mcnemar_exact([x["fallen"] for x in ma], [y["fallen"] for y in mb])
        out["fell"] = {**fell.as_dict(), "verdict": outcome_verdict(fell, a, b, FELL)}
        kept = mcnemar_exact(
            [x["stance_kept"] and not x["fallen"] for x in ma], [y["stance_kept"] and not y["fallen"] for y in mb]
        )
        out["stance_kept"] = {
            **kept.as_dict(),
            "verdict": outcome_verdict(kept, a, b, STANCE),
        }
    if "fell" in out and out["fell"]["significant"] and d is not None:
        out["final_error_m"]["caveat"] = (
            "the falls differ, so the pairs in which both stood leave out more of one side's hard targets"
        )
    if experiment.get("kind") == "workspace":
        tol = experiment.get("reach_tol_m", 0.05)
        r = mcnemar_exact([reached(ra, tol) for ra, _ in pairs], [reached(rb, tol) for _, rb in pairs])
        out["reached"] = {
            **r.as_dict(),
            "verdict": outcome_verdict(r, a, b, REACHED),
        }
    return out


def _sides(runs_a: dict[str, Run], runs_b: dict[str, Run] | None, ctrls: list[str]) -> list[tuple[str, str]]:
    """The (controller of A, controller of B) pairs the command line asks for."""
    have_a = set().union(*(r.controllers() for r in runs_a.values()))
    if runs_b is None:
        if len(ctrls) < 2:
            raise PedibenchError(
                "one results folder: name two or more controllers (-c A -c B ...; the first is compared with each "
                f"of the others); controllers here: {', '.join(sorted(have_a)) or '(none)'}"
            )
        for c in ctrls:
            if c not in have_a:
                raise UnknownNameError("controller", c, have_a)
        return [(ctrls[0], c) for c in ctrls[1:]]
    have_b = set().union(*(r.controllers() for r in runs_b.values()))
    if len(ctrls) > 2:
        raise PedibenchError("two results folders: name at most two controllers (-c IN_A [-c IN_B])")
    if not ctrls:
        shared = sorted(have_a & have_b)
        if shared:
            return [(c, c) for c in shared]
        if len(have_a) == 1 and len(have_b) == 1:
            return [(next(iter(have_a)), next(iter(have_b)))]
        raise PedibenchError(
            f"the two folders share no controller name (A: {', '.join(sorted(have_a))}; "
            f"B: {', '.join(sorted(have_b))}): name them with -c IN_A -c IN_B"
        )
    ca, cb = ctrls[0], ctrls[-1]
    if ca not in have_a:
        raise UnknownNameError("controller", ca, have_a)
    if cb not in have_b:
        raise UnknownNameError("controller", cb, have_b)
    return [(ca, cb)]


def compare(
    dir_a: str | Path,
    dir_b: str | Path | None = None,
    controllers: list[str] | None = None,
    experiments: list[str] | None = None,
) -> dict:
    """Paired comparisons; see the module docstring. Raises ``PedibenchError`` on bad input."""
    runs_a = load_runs(dir_a)
    runs_b = load_runs(dir_b) if dir_b is not None else None
    if experiments:
        for e in experiments:
            if e not in runs_a or (runs_b is not None and e not in runs_b):
                valid = set(runs_a) if runs_b is None else set(runs_a) & set(runs_b)
                raise UnknownNameError("experiment", e, valid)
    sides = _sides(runs_a, runs_b, list(controllers or []))
    label_a, label_b = str(dir_a), str(dir_b if dir_b is not None else dir_a)
    out: dict = {"pairs": []}
    for ca, cb in sides:
        a = ca if (runs_b is None or ca != cb) else f"{ca} ({label_a})"
        b = cb if (runs_b is None or ca != cb) else f"{cb} ({label_b})"
        entry: dict = {
            "a": {"dir": label_a, "controller": ca, "label": a},
            "b": {"dir": label_b, "controller": cb, "label": b},
            "results": [],
            "skipped": [],
            "notes": [],
        }
        for name in sorted(runs_a):
            if experiments and name not in experiments:
                continue
            run_a = runs_a[name]
            run_b = runs_a[name] if runs_b is None else runs_b.get(name)
            if run_b is None:
                entry["skipped"].append(f"{name}: not in {label_b}")
                continue
            rows_a = [r for r in run_a.rows if r["key"]["controller"] == ca]
            rows_b = [r for r in run_b.rows if r["key"]["controller"] == cb]
            if not rows_a or not rows_b:
                who = ca if not rows_a else cb
                entry["skipped"].append(f"{name}: no rows of {who}")
                continue
            if run_b is not run_a and (run_a.experiment != run_b.experiment or run_a.quick != run_b.quick):
                entry["notes"].append(f"{name}: the two folders' experiment definitions differ; pairs need one target")
            pairs, mismatched = pair_rows(rows_a, rows_b)
            if mismatched:
                entry["notes"].append(f"{name}: {mismatched} episodes share a key but not their target; left out")
            if not pairs:
                entry["skipped"].append(f"{name}: no shared episodes")
                continue
            terrains = scenario_terrains(run_a.experiment)
            groups: dict[str, list] = defaultdict(list)
            for p in pairs:
                groups[row_terrain(p[0], terrains)].append(p)
            for terrain in sorted(groups, key=lambda t: (t != "flat", t)):
                res = compare_pairs(run_a.experiment, groups[terrain], a, b)
                entry["results"].append({"experiment": name, "terrain": terrain, **res})
        out["pairs"].append(entry)
    if not any(e["results"] for e in out["pairs"]):
        reasons = list(dict.fromkeys(s for e in out["pairs"] for s in e["skipped"]))
        why = "; ".join(reasons[:3]) + (f"; and {len(reasons) - 3} more" if len(reasons) > 3 else "")
        raise PedibenchError(f"no shared episodes between {label_a} and {label_b} ({why})")
    return out


def format_report(report: dict) -> str:
    lines: list[str] = []
    for e in report["pairs"]:
        a, b = e["a"]["label"], e["b"]["label"]
        if lines:
            lines.append("")
        lines.append(f"{a} vs {b}: paired on shared episodes (same scenario, episode, seed, target); 95 % intervals")
        for r in e["results"]:
            lines.append(f"{r['experiment']} [{r['terrain']}]: {r['n_shared']} shared episodes")
            fe = r["final_error_m"]
            detail = ""
            if fe["n_pairs"]:
                n = fe["n_pairs"]
                detail = (
                    f" (means {_mm(fe['mean_a'])} vs {_mm(fe['mean_b'])} mm over {n} pair{'s' if n != 1 else ''} "
                    f"in which both stood; signed-rank p = {fe['wilcoxon_p']:.2g})"
                )
            lines.append(f"  final error: {fe['verdict']}{detail}")
            if fe.get("caveat"):
                lines.append(f"    caution: {fe['caveat']}")
            for k, label in (("fell", "falls"), ("stance_kept", "stance kept"), ("reached", "reached")):
                if k in r:
                    lines.append(f"  {label}: {r[k]['verdict']}")
            if r["n_failed"]:
                lines.append(f"  {r['n_failed']} shared episodes raised an exception on at least one side; left out")
        for s in e["skipped"]:
            lines.append(f"skipped {s}")
        for n in e["notes"]:
            lines.append(f"note: {n}")
    return "\n".join(lines)
