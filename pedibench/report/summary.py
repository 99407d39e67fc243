"""Summaries computed from results rows alone (never from the simulator).

``summarize`` gives the common per-controller figures and adds the extras of
the experiment's kind; ``write_summary`` stores ``summary.json`` atomically.

Every figure a user compares carries a 95 % interval beside it (``X_ci95: [lo, hi]``):
a seeded BCa bootstrap for error statistics, Wilson for rates (``pedibench.report.stats``).

Terrain: rows are grouped by the ``terrain`` of their scenario (looked up by the base
scenario name, the part before the first "/", in the resolved definition; "flat" when
absent). ``by_terrain`` holds the same figures per terrain. The top-level figures cover
every row when the experiment has one terrain (so flat-only summaries are unchanged), and
the flat rows only when it mixes flat with other terrains, so they stay comparable with
flat-only runs; ``headline_terrain`` says which.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from pedibench.core.errors import read_json
from pedibench.harness.gait_trace import gait_figures
from pedibench.harness.metrics import percentile_summary
from pedibench.harness.results import ResultsTable, atomic_write_json
from pedibench.report.stats import N_BOOT, SEED, bootstrap_ci, wilson_ci

PUSH_REFERENCE_N = 132.0  # the largest push in the paper
PAPER_PAYLOAD_KG = 2.0  # the paper's backpack at the foot (Sec. IV-A)
# An episode whose estimated base was once this far (3-D) from the true one: its controller acted on a state
# that was not the robot's (a filter integrating the IMU alone drifts metres); counted apart in the summaries
ESTIMATE_LOST_M = 0.5
DEFAULT_TERRAIN = "flat"
_ERROR_STATS = {"mean": "mean_error_m", "median": "median_error_m", "p90": "p90_error_m"}


def _ci(values, stat: str) -> list[float] | None:
    ci = bootstrap_ci(values, stat)
    return list(ci) if ci else None


def _wilson(k: int, n: int) -> list[float] | None:
    ci = wilson_ci(k, n)
    return list(ci) if ci else None


def _base(rows: list[dict], error_stats: tuple[str, ...] = ("mean", "median", "p90")) -> dict:
    """The common figures of a set of rows; ``error_stats`` get a bootstrap interval."""
    ok = [r for r in rows if r.get("metrics")]
    diverged = [r for r in rows if is_diverged(r)]
    m = [r["metrics"] for r in ok]
    standing = [x for x in m if not x["fallen"]]
    err_values = np.array([x["final_error_m"] for x in standing if x["final_error_m"] is not None], float)
    errs = percentile_summary(err_values)
    n = len(m)
    n_fallen = sum(bool(x["fallen"]) for x in m)
    n_kept = sum(bool(x["stance_kept"] and not x["fallen"]) for x in m)
    info: dict[str, int] = defaultdict(int)
    for x in m:
        for k, v in (x.get("info_counts") or {}).items():
            info[k] += v
    out = {
        "n_episodes": n,
        "n_failed_episodes": len(rows) - len(ok) - len(diverged),  # raised an exception
        "n_diverged_episodes": len(diverged),  # simulation or controller output diverged (harness.divergence)
        "mean_error_m": errs["mean"],
        "median_error_m": errs["median"],
        "p90_error_m": errs["p90"],
        "fall_rate": n_fallen / n if n else None,
        "stance_kept_rate": n_kept / n if n else None,
        "base_displacement_m_mean": _mean([x["base_displacement_m"] for x in standing]),
        "stance_foot_slip_m_max": _max([x["stance_foot_slip_m"] for x in standing]),
        "base_height_change_m_max": _max([x["base_height_change_m"] for x in standing]),
        "compute_us_median": _median([x["compute_us_median"] for x in m]),
        "info_counts": dict(info),
        "errors": sorted({r["error"] for r in rows if r.get("error") and not is_diverged(r)})[:5],
        "diverged": [diverged_entry(r) for r in diverged][:MAX_DIVERGED_LISTED],
        "n_fallen": n_fallen,
        "fall_rate_ci95": _wilson(n_fallen, n),
        "stance_kept_rate_ci95": _wilson(n_kept, n),
    }
    for stat in error_stats:
        out[f"{_ERROR_STATS[stat]}_ci95"] = _ci(err_values, stat)
    heights = [x["estimator_height_error_max_m"] for x in m if "estimator_height_error_max_m" in x]
    if heights:  # rows under an estimating profile: each episode's largest base-height error, over all episodes
        out["estimator_height_error_max_m_max"] = float(np.max(heights))
        out["estimator_height_error_max_m_median"] = float(np.median(heights))
    estimated = [r for r in ok if "estimator_base_error_max_m" in r["metrics"]]  # rows under an estimating profile
    lost = [r for r in estimated if r["metrics"]["estimator_base_error_max_m"] > ESTIMATE_LOST_M]
    if estimated:
        out["n_estimate_lost"] = len(lost)
        out["estimate_lost"] = [
            {
                "scenario": r["key"]["scenario"],
                "episode": r["key"]["episode"],
                "seed": r["key"]["seed"],
                "base_error_max_m": r["metrics"]["estimator_base_error_max_m"],
            }
            for r in lost
        ][:MAX_DIVERGED_LISTED]
    return out


MAX_DIVERGED_LISTED = 20


def is_diverged(row: dict) -> bool:
    """The episode's simulation or controller diverged (pedibench.harness.divergence): not data."""
    return row.get("status") == "diverged"


def diverged_entry(row: dict) -> dict:
    """Where and why one episode diverged: its scenario, episode, seed, time (s) and reason."""
    k, d = row["key"], row.get("divergence") or {}
    return {
        "scenario": k["scenario"],
        "episode": k["episode"],
        "seed": k["seed"],
        "time_s": d.get("time_s"),
        "reason": d.get("reason"),
        "detail": d.get("detail"),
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


MIN_STEPS = 2  # touchdowns of every stance foot for an episode to count as stepping (walking)
# ... of which at least one lands this far from where the foot stood before (its previous foothold,
# or its start): a foot that bounces or re-touches in place on rough ground does not step
MIN_STEP_M = 0.03


def row_trace(row: dict) -> dict | None:
    """A row's ``trace`` (pedibench.harness.episode.episode_trace), None for rows stored before traces existed."""
    tr = row.get("trace")
    return tr if tr and tr.get("t_s") else None


def stepped(row: dict) -> bool | None:
    """Every stance foot touched down at least MIN_STEPS times, once at least MIN_STEP_M from where it
    stood before (the robot stepped, at any time of the episode, the settle time included); None for
    a row without a trace."""
    tr = row_trace(row)
    if tr is None:
        return None
    swing = tr.get("swing_leg")
    start = tr.get("feet_xy_start_m")

    def moved(leg: int, td: list) -> bool:
        if start is None:  # rows traced before the start footprint was kept: the count alone
            return True
        xy = np.array([start[leg], *(p[1:3] for p in td)], float)
        return bool(np.any(np.linalg.norm(np.diff(xy, axis=0), axis=1) >= MIN_STEP_M))

    return all(len(td) >= MIN_STEPS and moved(leg, td) for leg, td in enumerate(tr["touchdown"]) if leg != swing)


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


def scenario_terrains(experiment: dict) -> dict[str, str]:
    """Base scenario name -> terrain kind, from the resolved definition."""
    return {sc["name"]: sc.get("terrain", DEFAULT_TERRAIN) for sc in experiment.get("scenario", [])}


def row_terrain(row: dict, terrains: dict[str, str]) -> str:
    """A row's terrain; swept scenarios are named ``BASE/...`` after their base scenario."""
    return terrains.get(row["key"]["scenario"].split("/")[0], DEFAULT_TERRAIN)


def summarize(experiment: dict, rows: list[dict], oracles: dict | None) -> dict:
    """``experiment``: the resolved definition (``provenance.json['config']['experiment']``)."""
    name, kind = experiment["name"], experiment["kind"]
    terrains = scenario_terrains(experiment)
    present = sorted({row_terrain(r, terrains) for r in rows})
    headline = present[0] if len(present) == 1 else DEFAULT_TERRAIN if DEFAULT_TERRAIN in present else "all"
    by_ctrl: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_ctrl[r["key"]["controller"]].append(r)
    out = {
        "experiment": name,
        "kind": kind,
        "paper": experiment.get("paper", {}),
        "headline_terrain": headline,
        "controllers": {},
    }
    vol = _box_volume(experiment)
    layers = oracle_masks(oracles)
    for ctrl, rs in sorted(by_ctrl.items()):
        top = rs if len(present) <= 1 else _terrain_rows(rs, headline, terrains)
        s = _figures(experiment, top, layers, vol)
        groups = {t: _terrain_rows(rs, t, terrains) for t in present}
        s["by_terrain"] = {t: _figures(experiment, g, layers, vol, episodes=_episodes(g)) for t, g in groups.items()}
        out["controllers"][ctrl] = s
    if kind == "workspace" and layers:
        out["oracles"] = {k: _oracle(v, sorted(v, key=_pair_order), vol) for k, v in layers.items()}
        if len(present) > 1:
            out["oracles_by_terrain"] = {
                t: {k: _oracle(v, _episodes(_terrain_rows(rows, t, terrains)), vol) for k, v in layers.items()}
                for t in present
            }
    return out


def _terrain_rows(rows: list[dict], terrain: str, terrains: dict[str, str]) -> list[dict]:
    if terrain == "all":
        return list(rows)
    return [r for r in rows if row_terrain(r, terrains) == terrain]


def _episodes(rows: list[dict]) -> list[tuple[int, int]]:
    """The (seed, episode) targets of ``rows``."""
    return sorted({(r["key"]["seed"], r["key"]["episode"]) for r in rows})


def oracle_masks(oracles: dict | None) -> dict[str, dict[tuple, bool]]:
    """Per oracle layer: reachable or not, by (seed, episode) of the target.

    A file of one seed (no ``by_seed``) is keyed (None, episode): its table holds that seed only.
    """
    if not oracles:
        return {}
    if "by_seed" in oracles:
        out: dict[str, dict[tuple, bool]] = defaultdict(dict)
        for sd, blk in oracles["by_seed"].items():
            for k, v in blk["layers"].items():
                out[k].update({(int(sd), e): bool(x) for e, x in enumerate(v)})
        return dict(out)
    return {k: {(None, e): bool(x) for e, x in enumerate(v)} for k, v in oracles.get("layers", {}).items()}


def _pair_order(key: tuple) -> tuple:
    return (-1 if key[0] is None else key[0], key[1])


def _reachable(mask: dict[tuple, bool], seed: int, episode: int) -> bool | None:
    return mask.get((seed, episode), mask.get((None, episode)))


def _oracle(mask: dict[tuple, bool], keys, vol: float | None) -> dict:
    m = [v for v in (_reachable(mask, *k) for k in keys) if v is not None]
    n, k = len(m), int(sum(m))
    return {
        "n_samples": n,
        "n_reached": k,
        "reached_fraction": k / n if n else None,
        "reached_fraction_ci95": _wilson(k, n),
        "volume_m3": vol * k / n if vol and n else None,
    }


def _figures(experiment: dict, rs: list[dict], layers: dict, vol: float | None, episodes=None) -> dict:
    """Every figure of one controller over the rows ``rs`` (all of one terrain, or the headline set).

    ``episodes``: the target indices the oracle fractions are taken over (default: every target).
    """
    kind = experiment["kind"]
    tol = experiment.get("reach_tol_m", 0.05)
    step_time = float(experiment.get("targets", {}).get("step_time_s", 0.0))
    s = _base(rs)
    if kind == "workspace":
        n_reached = sum(reached(r, tol) for r in rs)
        frac_ci = wilson_ci(n_reached, len(rs))
        if any(row_trace(r) is not None for r in rs):
            # stance_kept is checked from settle_s on: a controller that walks in the settle time (mpc_wbc)
            # passes it; this counts those reaches apart, so a three-legged workspace is not overstated.
            s["n_reached_stepping"] = sum(bool(reached(r, tol) and stepped(r)) for r in rs)
        s.update(
            n_samples=len(rs),
            n_reached=n_reached,
            reached_fraction=n_reached / len(rs) if rs else None,
            reached_fraction_ci95=list(frac_ci) if frac_ci else None,
            volume_m3=vol * n_reached / len(rs) if vol and rs else None,
            volume_m3_ci95=[vol * frac_ci[0], vol * frac_ci[1]] if vol and frac_ci else None,
        )
    if "fixed_base_ik" in layers and kind in ("tracking", "workspace"):
        mask = layers["fixed_base_ik"]
        sub = [r for r in rs if r.get("target") is not None and _reachable(mask, r["key"]["seed"], r["key"]["episode"])]
        b = _base(sub)
        keys = sorted(mask, key=_pair_order) if episodes is None else episodes
        scope = [v for v in (_reachable(mask, *k) for k in keys) if v is not None]
        s.update(
            reachable_fraction=float(np.mean(scope)) if scope else None,
            reachable_fraction_ci95=_wilson(int(sum(scope)), len(scope)),
            reachable_mean_error_m=b["mean_error_m"],
            reachable_median_error_m=b["median_error_m"],
            reachable_p90_error_m=b["p90_error_m"],
            reachable_n_episodes=b["n_episodes"],
            reachable_mean_error_m_ci95=b["mean_error_m_ci95"],
            reachable_median_error_m_ci95=b["median_error_m_ci95"],
            reachable_p90_error_m_ci95=b["p90_error_m_ci95"],
        )
    if kind == "tracking":
        # What the legs did (walked how far, swing foot up or down while walking), over the stood episodes,
        # from t = 0: mpc_wbc starts walking inside the settle time.
        stood = [row_trace(r) for r in rs if r.get("metrics") and not r["metrics"]["fallen"]]
        s.update(gait_figures([tr for tr in stood if tr is not None]))
    if kind == "loco":
        s.update(loco_figures(rs, tol))
    if kind == "disturbance":
        s.update(_disturbance(rs, push_reference_n(experiment)))
    if kind == "scene":
        s.update(scene_figures(rs))
    if kind == "slippery":
        m = [r["metrics"] for r in rs if r.get("metrics")]
        n_up = sum(not x["fallen"] for x in m)
        s.update(
            standing_rate=1.0 - s["fall_rate"] if s["fall_rate"] is not None else None,
            standing_rate_ci95=_wilson(n_up, len(m)),
            stance_foot_slip_m_mean=_mean([x["stance_foot_slip_m"] for x in m if not x["fallen"]]),
        )
    if kind in ("payload", "slippery", "disturbance"):
        s["by_param"] = _by_param(rs)
    if kind == "step_response":
        one_scenario = len({r["key"]["scenario"] for r in rs}) <= 1
        s["by_target"] = {
            (str(r["key"]["episode"]) if one_scenario else f"{r['key']['scenario']}:{r['key']['episode']}"): {
                "final_error_m": r["metrics"]["final_error_m"] if r.get("metrics") else None,
                "settling_time_s": _settling_time(r, tol, step_time),
            }
            for r in rs
        }
        s["by_episode"] = _step_by_episode(rs, tol, step_time)
    seeds = sorted({r["key"]["seed"] for r in rs})
    if len(seeds) > 1:
        s.update(_seed_spread(rs, seeds, kind, tol))
    return s


def _step_by_episode(rs: list[dict], tol: float, step_time_s: float) -> dict:
    """Step-response targets pooled over scenarios (e.g. several terrain seeds)."""
    out = {}
    for e in sorted({r["key"]["episode"] for r in rs}):  # a listed target: the same in every seed and terrain
        g = [r for r in rs if r["key"]["episode"] == e]
        st = [_settling_time(r, tol, step_time_s) for r in g]
        settled = [t for t in st if t is not None]
        out[str(e)] = {
            "n_episodes": len(g),
            "n_settled": len(settled),
            "settling_time_s_median": _median(settled),
            "settling_time_s_max": _max(settled) if len(settled) == len(g) else None,
            "final_error_m_mean": _mean([r["metrics"]["final_error_m"] for r in g if r.get("metrics")]),
            "n_fallen": sum(bool(r.get("metrics") and r["metrics"]["fallen"]) for r in g),
        }
    return out


def _seed_spread(rs: list[dict], seeds: list[int], kind: str, tol: float) -> dict:
    """Rows of several sampling seeds are pooled above; here each seed alone and the spread between them."""
    by_seed = {}
    for sd in seeds:
        g = [r for r in rs if r["key"]["seed"] == sd]
        b = _base(g, error_stats=())
        d = {"n_episodes": b["n_episodes"], "mean_error_m": b["mean_error_m"], "fall_rate": b["fall_rate"]}
        if kind == "workspace":
            d["reached_fraction"] = sum(reached(r, tol) for r in g) / len(g) if g else None
        by_seed[str(sd)] = d
    spread: dict[str, object] = {"n_seeds": len(seeds)}
    for k in ("mean_error_m", "fall_rate", "reached_fraction"):
        v = [x[k] for x in by_seed.values() if x.get(k) is not None and np.isfinite(x[k])]
        if len(v) > 1:
            spread[f"{k}_sd"] = float(np.std(v, ddof=1))
            spread[f"{k}_range"] = [float(min(v)), float(max(v))]
    return {"by_seed": by_seed, "seed_spread": spread}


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
            for kk, v in _base(g, error_stats=("mean",)).items()
            if kk
            in (
                "n_episodes",
                "mean_error_m",
                "mean_error_m_ci95",
                "fall_rate",
                "fall_rate_ci95",
                "stance_kept_rate",
                "base_displacement_m_mean",
                "stance_foot_slip_m_max",
                "estimator_height_error_max_m_max",
                "estimator_height_error_max_m_median",
            )
        }
        for k, g in sorted(groups.items())
    }


def payload_figures(controller_summary: dict, payload_kg: float) -> dict:
    """One controller's ``by_param`` block of a payload table at ``payload_kg`` (within 1 %), {} where the sweep
    has no such mass (the masses are the experiment's, scaled to the robot: 2 kg is 0.62 kg on Go2)."""
    for label, block in (controller_summary.get("by_param") or {}).items():
        # the label is _by_param's: "k=v" per parameter, comma-joined ("-" for none)
        params = dict(p.partition("=")[::2] for p in label.split(","))
        value = params.get("payload_kg")
        if value is not None and abs(float(value) - payload_kg) <= 0.01 * max(payload_kg, 1e-9):
            return block
    return {}


def scene_figures(rs: list[dict]) -> dict:
    """Task scenes: success rate (Wilson interval), time to success and peak robot-object force.

    ``time_to_success_s``: median over the successful episodes (s from the episode start);
    ``peak_force_n``: median over episodes of each episode's peak contact force, ``peak_force_n_max``
    the largest. A failed (raising) episode counts as an unsuccessful attempt.
    """
    m = [r.get("metrics") or {} for r in rs]
    n, k = len(m), sum(bool(x.get("success")) for x in m)
    times = [x["time_to_success_s"] for x in m if x.get("success") and x.get("time_to_success_s") is not None]
    peaks = [x.get("peak_force_n") for x in m]
    out = {
        "n_success": k,
        "success_rate": k / n if n else None,
        "success_rate_ci95": _wilson(k, n),
        "time_to_success_s": _median(times),
        "time_to_success_s_max": _max(times),
        "peak_force_n": _median(peaks),
        "peak_force_n_max": _max(peaks),
    }
    if any("carried_without_touch" in x for x in m):  # backpack_transport: carried with the foot up throughout
        kc = sum(bool(x.get("carried_without_touch")) for x in m)
        out.update(
            n_carried_without_touch=kc,
            carried_without_touch_rate=kc / n,
            carried_without_touch_rate_ci95=_wilson(kc, n),
        )
    if any("door_open_max_deg" in x for x in m):  # door_walk_through: how far the door opened, the base got
        for key in ("door_open_max_deg", "base_past_door_m"):
            out[f"{key}_median"] = _median([x.get(key) for x in m])
    return out


LOCO_MEANS = ("moving_error_mean_m", "moving_error_rms_m", "lag_s", "swing_ground_contact_s", "distance_walked_m")


def loco_success(m: dict, tol_m: float) -> bool:
    """A moving-target episode succeeds when the robot stood, the final error is at most ``tol_m`` and the
    swing foot never touched anything after its first lift-off (docs/metrics.md)."""
    return bool(
        not m["fallen"]
        and m.get("final_error_m") is not None
        and m["final_error_m"] <= tol_m
        and m.get("swing_contact_after_lift_s") == 0.0
    )


def _ratio_ci(num: np.ndarray, den: np.ndarray) -> list[float] | None:
    """Percentile bootstrap (over episodes) of sum(num) / sum(den); None for fewer than two episodes."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    if len(num) < 2 or den.sum() <= 0:
        return None
    idx = np.random.default_rng(SEED).integers(0, len(num), size=(N_BOOT, len(num)))
    d = den[idx].sum(axis=1)
    r = num[idx].sum(axis=1)[d > 0] / d[d > 0]
    return [float(np.percentile(r, 2.5)), float(np.percentile(r, 97.5))] if len(r) else None


def loco_figures(rs: list[dict], tol_m: float) -> dict:
    """Moving targets (kind ``loco``), over the episodes that stood: means of the per-episode loco metrics
    with bootstrap intervals, the pooled share of walking time with the swing foot in the air (and how many
    walking episodes did so on four legs, gait_trace.FOUR_LEGGED_AIR_SHARE), steps, and the success rate
    over every episode (``loco_success``, Wilson)."""
    from pedibench.harness.gait_trace import FOUR_LEGGED_AIR_SHARE, MIN_WALKING_S

    m = [r["metrics"] for r in rs if r.get("metrics")]
    stood = [x for x in m if not x["fallen"] and x.get("moving_error_mean_m") is not None]
    out: dict = {}
    for k in LOCO_MEANS:
        v = np.array([x[k] for x in stood if x.get(k) is not None], float)
        out[f"{k}_mean"] = float(np.nanmean(v)) if len(v) and np.isfinite(v).any() else None
        out[f"{k}_mean_ci95"] = _ci(v, "mean")
    steps = np.array([x["n_steps"] for x in stood], float)
    out["n_steps_mean"] = float(steps.mean()) if len(steps) else None
    out["n_steps_mean_ci95"] = _ci(steps, "mean")
    walk = np.array([x["walking_s"] for x in stood], float)
    air = np.array([x["swing_air_while_walking_s"] for x in stood], float)
    enough = len(walk) and walk.sum() >= MIN_WALKING_S * len(walk)
    out["walking_s_mean"] = float(walk.mean()) if len(walk) else None
    out["swing_air_share"] = float(air.sum() / walk.sum()) if enough else None
    out["swing_air_share_ci95"] = _ratio_ci(air, walk) if enough else None
    walked = walk >= MIN_WALKING_S
    out["n_walked_episodes"] = int(walked.sum())
    out["n_four_legged_episodes"] = int(np.sum(walked & (air < FOUR_LEGGED_AIR_SHARE * walk)))
    n_ok = sum(loco_success(x, tol_m) for x in m)
    out.update(n_success=n_ok, success_rate=n_ok / len(m) if m else None, success_rate_ci95=_wilson(n_ok, len(m)))
    return out


def push_reference_n(experiment: dict) -> float:
    """The paper's 132 N push on the experiment's robot: forces scale with its ``mass_scale``, computed
    as the experiment parser scales the file's forces, so the product is the rows' ``force_n`` exactly."""
    from pedibench.robots.spec import DEFAULT_ROBOT, get_robot_spec

    return PUSH_REFERENCE_N * get_robot_spec(experiment.get("robot", DEFAULT_ROBOT)).mass_scale


def _disturbance(rs: list[dict], reference_n: float = PUSH_REFERENCE_N) -> dict:
    """Per direction: largest force with no fall below it, and the figures at the paper's 132 N
    (``reference_n``: that push scaled to the robot; the keys keep the paper's name)."""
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
        at = [r["metrics"] for r in by_f.get(reference_n, []) if r.get("metrics") and not r["metrics"]["fallen"]]
        disp[d] = _mean([m["base_displacement_m"] for m in at])
        e = _mean([m["final_error_m"] for m in at])
        err_inc[d] = e - base_err if e is not None and base_err is not None else None
    return {"max_force_survived_n": survived, "displacement_m_at_132n": disp, "error_increase_m_at_132n": err_inc}


def write_summary(run_dir: str | Path) -> dict:
    run_dir = Path(run_dir)
    prov = read_json(run_dir / "provenance.json")
    rows = list(ResultsTable(run_dir / "results.jsonl", read_only=True).rows())
    oracles_path = run_dir / "oracles.json"
    oracles = read_json(oracles_path) if oracles_path.exists() else None
    summary = summarize(prov["config"]["experiment"], rows, oracles)
    atomic_write_json(run_dir / "summary.json", summary)
    return summary
