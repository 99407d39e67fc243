"""Summaries computed from results rows alone (never from the simulator).

``summarize`` gives the common per-controller figures and adds the extras of
the experiment's kind; ``write_summary`` stores ``summary.json`` atomically.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from pedibench.metrics import percentile_summary
from pedibench.results import ResultsTable, atomic_write_json

PUSH_REFERENCE_N = 132.0  # the largest push in the paper


def _base(rows: list[dict]) -> dict:
    ok = [r for r in rows if r.get("metrics")]
    m = [r["metrics"] for r in ok]
    standing = [x for x in m if not x["fallen"]]
    errs = percentile_summary(np.array([x["final_error_m"] for x in standing if x["final_error_m"] is not None]))
    n = len(m)
    info: dict[str, int] = defaultdict(int)
    for x in m:
        for k, v in (x.get("info_counts") or {}).items():
            info[k] += v
    return {
        "n_episodes": n,
        "n_failed_episodes": len(rows) - len(ok),
        "mean_error_m": errs["mean"],
        "median_error_m": errs["median"],
        "p90_error_m": errs["p90"],
        "fall_rate": float(np.mean([x["fallen"] for x in m])) if n else None,
        "stance_kept_rate": float(np.mean([x["stance_kept"] and not x["fallen"] for x in m])) if n else None,
        "base_displacement_m_mean": _mean([x["base_displacement_m"] for x in standing]),
        "stance_foot_slip_m_max": _max([x["stance_foot_slip_m"] for x in standing]),
        "base_height_change_m_max": _max([x["base_height_change_m"] for x in standing]),
        "compute_us_median": _median([x["compute_us_median"] for x in m]),
        "info_counts": dict(info),
        "errors": sorted({r["error"] for r in rows if r.get("error")})[:5],
    }


def _mean(v):
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


def _median(v):
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


def _max(v):
    v = [x for x in v if x is not None]
    return float(np.max(v)) if v else None


def reached(row: dict, tol_m: float) -> bool:
    """The paper's workspace criterion: tracked within tol, every stance foot in contact, no fall."""
    m = row.get("metrics")
    return bool(
        m and not m["fallen"] and m["stance_kept"] and m["final_error_m"] is not None and m["final_error_m"] <= tol_m
    )


def _box_volume(raw: dict) -> float | None:
    t = raw.get("targets", {})
    if "low" not in t or "high" not in t:
        return None
    return float(np.prod(np.array(t["high"]) - np.array(t["low"])))


def summarize(experiment: dict, rows: list[dict], oracles: dict | None) -> dict:
    """``experiment``: the resolved definition (``provenance.json['config']['experiment']``)."""
    name, kind = experiment["name"], experiment["kind"]
    tol = experiment.get("reach_tol_m", 0.05)
    step_time = float(experiment.get("targets", {}).get("step_time_s", 0.0))
    by_ctrl: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_ctrl[r["key"]["controller"]].append(r)
    out = {"experiment": name, "kind": kind, "paper": experiment.get("paper", {}), "controllers": {}}
    vol = _box_volume(experiment)
    layers = (oracles or {}).get("layers", {})
    for ctrl, rs in sorted(by_ctrl.items()):
        s = _base(rs)
        if kind == "workspace":
            n_reached = sum(reached(r, tol) for r in rs)
            s.update(
                n_samples=len(rs), n_reached=n_reached, volume_m3=vol * n_reached / len(rs) if vol and rs else None
            )
        if "fixed_base_ik" in layers and kind in ("tracking", "workspace"):
            mask = layers["fixed_base_ik"]
            sub = [r for r in rs if r.get("target") is not None and mask[r["key"]["episode"]]]
            b = _base(sub)
            s.update(
                reachable_fraction=float(np.mean(mask)),
                reachable_mean_error_m=b["mean_error_m"],
                reachable_median_error_m=b["median_error_m"],
                reachable_p90_error_m=b["p90_error_m"],
                reachable_n_episodes=b["n_episodes"],
            )
        if kind == "disturbance":
            s.update(_disturbance(rs))
        if kind == "slippery":
            m = [r["metrics"] for r in rs if r.get("metrics")]
            s.update(
                standing_rate=1.0 - s["fall_rate"] if s["fall_rate"] is not None else None,
                stance_foot_slip_m_mean=_mean([x["stance_foot_slip_m"] for x in m if not x["fallen"]]),
            )
        if kind in ("payload", "slippery", "disturbance"):
            s["by_param"] = _by_param(rs)
        if kind == "step_response":
            s["by_target"] = {
                str(r["key"]["episode"]): {
                    "final_error_m": r["metrics"]["final_error_m"] if r.get("metrics") else None,
                    "settling_time_s": _settling_time(r, tol, step_time),
                }
                for r in rs
            }
        out["controllers"][ctrl] = s
    if kind == "workspace" and layers:
        n = len(next(iter(layers.values())))
        out["oracles"] = {
            k: {"n_samples": n, "n_reached": int(sum(v)), "volume_m3": vol * sum(v) / n if vol else None}
            for k, v in layers.items()
        }
    return out


def _settling_time(row: dict, tol: float, step_time_s: float = 0.0) -> float | None:
    """Time (s) after the target step until the error stays within ``tol``; None if it never does."""
    s = row.get("series")
    if not s:
        return None
    t, e = np.array(s["t_s"]), np.array(s["error_m"])
    after = t >= step_time_s - 1e-9
    t, e = t[after], e[after]
    if len(t) == 0:
        return None
    outside = np.nonzero(e > tol)[0]
    if len(outside) == 0:
        return float(t[0] - step_time_s)
    if outside[-1] == len(e) - 1:
        return None  # never settled
    return float(t[outside[-1] + 1] - step_time_s)


def _by_param(rs: list[dict]) -> dict:
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in rs:
        label = ",".join(f"{k}={v}" for k, v in sorted((r.get("params") or {}).items())) or "-"
        groups[label].append(r)
    return {
        k: {
            kk: v
            for kk, v in _base(g).items()
            if kk
            in (
                "n_episodes",
                "mean_error_m",
                "fall_rate",
                "stance_kept_rate",
                "base_displacement_m_mean",
                "stance_foot_slip_m_max",
            )
        }
        for k, g in sorted(groups.items())
    }


def _disturbance(rs: list[dict]) -> dict:
    """Per direction: largest force with no fall below it, and the figures at the paper's 132 N."""
    by_dir: dict[str, dict[float, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rs:
        p = r.get("params") or {}
        if "direction" in p:
            by_dir[p["direction"]][p["force_n"]].append(r)
    survived, disp, err_inc = {}, {}, {}
    for d, by_f in by_dir.items():
        best = 0.0
        for f in sorted(by_f):
            if all(r.get("metrics") and not r["metrics"]["fallen"] for r in by_f[f]):
                best = f
            else:
                break
        survived[d] = best
        base_err = _mean([r["metrics"]["final_error_m"] for r in by_f.get(0.0, []) if r.get("metrics")])
        at = [r["metrics"] for r in by_f.get(PUSH_REFERENCE_N, []) if r.get("metrics") and not r["metrics"]["fallen"]]
        disp[d] = _mean([m["base_displacement_m"] for m in at])
        e = _mean([m["final_error_m"] for m in at])
        err_inc[d] = e - base_err if e is not None and base_err is not None else None
    return {"max_force_survived_n": survived, "displacement_m_at_132n": disp, "error_increase_m_at_132n": err_inc}


def write_summary(run_dir: str | Path) -> dict:
    run_dir = Path(run_dir)
    prov = json.loads((run_dir / "provenance.json").read_text())
    rows = list(ResultsTable(run_dir / "results.jsonl", read_only=True).rows())
    oracles_path = run_dir / "oracles.json"
    oracles = json.loads(oracles_path.read_text()) if oracles_path.exists() else None
    summary = summarize(prov["config"]["experiment"], rows, oracles)
    atomic_write_json(run_dir / "summary.json", summary)
    return summary
