"""Scoring distilled (or PPO) candidates on validation targets and pushes, the pre-fixed selection rules and
``select``, which picks a candidate from the score files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from pedibench.core.errors import PedibenchError

from .distill_config import BENCHMARK_SEED


# ------------------------------------------------------------------ evaluation
def _refuse_benchmark_seed(seeds) -> None:
    if BENCHMARK_SEED in seeds:
        raise PedibenchError("distill: scoring on the benchmark's seed 0 would peek at the reported numbers")


def _run_policy(policy_path, episodes):
    """Run the policy file on each (scenario, index, spec, target) of ``episodes``, in order; yields
    (simulator, record, episode metrics). One simulator per scenario name (same world and disturbances)."""
    from pedibench.harness.episode import episode_metrics, run_episode
    from pedibench.sim.world import Simulator

    from .controller import make_learned

    sims: dict = {}
    for sc, _i, spec, _p in episodes:
        sim = sims.get(sc.name) or sims.setdefault(sc.name, Simulator(spec.world, spec.disturbances))
        rec = run_episode(sim, make_learned(sim.robot, str(policy_path)), spec)
        stance = tuple(i for i in range(len(sim.robot.spec.legs)) if i != sim.robot.spec.swing_index)
        yield sim, rec, episode_metrics(rec, spec, stance)


def evaluate_candidate(
    policy_path, seeds=(7, 8), quick: bool = False, experiments=("close_range_tracking", "far_range_tracking")
) -> dict:
    """Validation scores of a policy file in the pedibench harness (flat scenario of each experiment).

    Per experiment: mean final error of the episodes that did not fall, fall rate, stance-kept
    rate; far range also: mean horizontal distance walked (start to end of the base), and the
    share of walking samples (base speed > 0.1 m/s, after the experiment's settle time) with RF
    off the ground (three-legged gait).
    """
    from pedibench.harness.experiment import load_experiment

    _refuse_benchmark_seed(seeds)
    out = {}
    for name in experiments:
        exp = load_experiment(name, quick=quick)
        rows = []
        episodes = [(seed, e) for seed in seeds for e in _flat(exp, seed)]
        runs = _run_policy(policy_path, [e for _, e in episodes])
        for (seed, (_sc, _i, spec, _p)), (sim, rec, m) in zip(episodes, runs, strict=True):
            swing = sim.robot.spec.swing_index
            v = np.linalg.norm(np.diff(rec.base_pos_world[:, :2], axis=0), axis=1) / np.diff(rec.t_s)
            walking = (v > 0.1) & (rec.t_s[1:] >= spec.settle_s)  # after the settle time (the prelude's shift)
            rows.append(
                {
                    "seed": seed,
                    "final_error_m": m["final_error_m"],
                    "fallen": m["fallen"],
                    "stance_kept": m["stance_kept"],
                    "walked_m": float(np.linalg.norm(rec.base_pos_world[-1, :2] - rec.base_pos_world[0, :2])),
                    "walking_samples": int(walking.sum()),
                    "rf_air_walking": int((~rec.foot_contact[1:, swing] & walking).sum()),
                }
            )
        ok = [r for r in rows if not r["fallen"]]
        n_walk = sum(r["walking_samples"] for r in rows)
        out[name] = {
            "n": len(rows),
            "mean_error_m": float(np.mean([r["final_error_m"] for r in ok])) if ok else float("nan"),
            "median_error_m": float(np.median([r["final_error_m"] for r in ok])) if ok else float("nan"),
            "fall_rate": sum(r["fallen"] for r in rows) / len(rows),
            "stance_kept_rate": float(np.mean([r["stance_kept"] for r in rows])),
            "walked_m_mean": float(np.mean([r["walked_m"] for r in rows])),
            "rf_air_while_walking": sum(r["rf_air_walking"] for r in rows) / n_walk if n_walk else float("nan"),
        }
    return out


VALIDATION_PUSH = Path(__file__).with_name("validation") / "push_132n.toml"
PUSH_AXIS_X = "px"  # the validation file's +x push: the one whose base displacement the selection bounds (0.1 m)


def evaluate_pushes(policy_path, seeds=(7, 8), experiment=VALIDATION_PUSH) -> dict:
    """Validation pushes of a policy file: every scenario of ``experiment`` (132 N in 8 directions, flat).

    Returns the episodes' fall rate, the mean final error of those that stood, the mean base displacement
    (from just before the push) of the +x pushes that stood (NaN if none stood), and the fallen scenarios.
    """
    from pedibench.harness.experiment import load_experiment
    from pedibench.robots.model import load_robot

    _refuse_benchmark_seed(seeds)
    exp = load_experiment(str(experiment))
    robot = load_robot(exp.robot)
    episodes = [e for seed in seeds for e in exp.episodes(robot, seed)]
    rows = [
        {"scenario": sc.name, **{k: m[k] for k in ("fallen", "final_error_m", "base_displacement_m")}}
        for (sc, _i, _spec, _p), (_sim, _rec, m) in zip(episodes, _run_policy(policy_path, episodes), strict=True)
    ]
    ok = [r for r in rows if not r["fallen"]]
    px = [r["base_displacement_m"] for r in ok if r["scenario"] == PUSH_AXIS_X]
    return {
        "n": len(rows),
        "fall_rate": sum(r["fallen"] for r in rows) / len(rows),
        "mean_error_m": float(np.mean([r["final_error_m"] for r in ok])) if ok else float("nan"),
        "px_displacement_m_mean": float(np.mean(px)) if px else float("nan"),
        "fallen_scenarios": sorted({r["scenario"] for r in rows if r["fallen"]}),
    }


def _flat(exp, seed: int):
    """The experiment's episodes of its first (flat) scenario, robot from the experiment."""
    from pedibench.robots.model import load_robot

    robot = load_robot(exp.robot)
    first = exp.scenarios[0].name
    return [e for e in exp.episodes(robot, seed) if e[0].name == first]


def checkpoint_score(scores: dict) -> float:
    """The selection rule (fixed before scoring, lab/README.md): far mean + close mean + 1 m x fall rate.

    The fall rate is over both experiments' episodes; an experiment with every episode fallen scores inf.
    """
    close, far = scores["close_range_tracking"], scores["far_range_tracking"]
    n = close["n"] + far["n"]
    falls = (close["fall_rate"] * close["n"] + far["fall_rate"] * far["n"]) / n
    if not (np.isfinite(close["mean_error_m"]) and np.isfinite(far["mean_error_m"])):
        return float("inf")
    return float(far["mean_error_m"] + close["mean_error_m"] + 1.0 * falls)


# The selection's targets: the scales of the segment-4 rule (``target_score``).
CLOSE_TARGET_M, FAR_TARGET_M, FALL_RATE_TARGET = 0.037, 0.08, 0.02


def target_score(scores: dict) -> float:
    """The segment-4 rule (fixed before scoring, lab/README.md): each figure in multiples of its issue-12
    target, summed: close mean / 0.037 m + far mean / 0.08 m + (close fall rate + far fall rate) / 0.02.

    Unlike ``checkpoint_score`` a centimetre of close-range error weighs as much as 2.2 cm of far-range error,
    and one far fall in 80 episodes (0.6) as much as 5 cm of far mean; inf when every episode of one fell.
    """
    close, far = scores["close_range_tracking"], scores["far_range_tracking"]
    if not (np.isfinite(close["mean_error_m"]) and np.isfinite(far["mean_error_m"])):
        return float("inf")
    return float(
        close["mean_error_m"] / CLOSE_TARGET_M
        + far["mean_error_m"] / FAR_TARGET_M
        + (close["fall_rate"] + far["fall_rate"]) / FALL_RATE_TARGET
    )


PUSH_DISPLACEMENT_TARGET_M = 0.1  # <= 0.1 m of base displacement at 132 N along +x


def target_push_score(scores: dict) -> float:
    """The segment-5 rule (fixed before scoring, lab/README.md): ``target_score`` plus the validation
    pushes in multiples of their targets: push fall rate / 0.02 + mean +x displacement / 0.1 m.

    The displacement is over the +x pushes that stood (0 if none stood: their falls are counted already).
    """
    push = scores["validation_push"]
    disp = push["px_displacement_m_mean"]
    disp_term = disp / PUSH_DISPLACEMENT_TARGET_M if np.isfinite(disp) else 0.0
    return target_score(scores) + push["fall_rate"] / FALL_RATE_TARGET + disp_term


RULES = {"sum": checkpoint_score, "targets": target_score, "targets_push": target_push_score}
RULE_TEXT = {
    "sum": "score = far mean error + close mean error + 1 m x fall rate (all episodes of both), flat scenario "
    "of far_range_tracking (40) and close_range_tracking (100), validation seeds 7 and 8; lowest wins, ties "
    "to the later round (lab/README.md)",
    "targets": "score = close mean / 0.037 m + far mean / 0.08 m + (close fall rate + far fall rate) / 0.02, "
    "flat scenario of far_range_tracking (40) and close_range_tracking (100), validation seeds 7 and 8; "
    "lowest wins, ties to the later iteration (lab/README.md, segment 4)",
    "targets_push": "score = close mean / 0.037 m + far mean / 0.08 m + (close + far + push fall rate) / 0.02 "
    "+ mean +x push displacement / 0.1 m; flat close_range_tracking (100), far_range_tracking (40) and "
    "learned/validation/push_132n.toml (32) per seed pair; a policy scored on several seed pairs gets the mean "
    "of its scores; lowest wins, ties to the later iteration (lab/README.md, segment 5)",
}


def _finite_or_none(x):
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    return x


def _selection_entry(r: dict, rule: str) -> dict:
    """One evaluate row's score by ``rule`` and its figures, as ``select`` lists them."""
    c, f = r["close_range_tracking"], r["far_range_tracking"]
    e = {
        "policy": r["policy"],
        "score": RULES[rule](r),
        "seeds": r["seeds"],
        "close_mean_error_m": c["mean_error_m"],
        "close_fall_rate": c["fall_rate"],
        "close_stance_kept_rate": c["stance_kept_rate"],
        "far_mean_error_m": f["mean_error_m"],
        "far_median_error_m": f["median_error_m"],
        "far_fall_rate": f["fall_rate"],
        "far_stance_kept_rate": f["stance_kept_rate"],
        "far_walked_m_mean": f["walked_m_mean"],
        "far_rf_air_while_walking": f["rf_air_while_walking"],
        "eval_wall_s": r.get("wall_s"),
    }
    if "validation_push" in r:
        e["push"] = r["validation_push"]
    return e


def select(
    scores_jsonl: str | Path | list,
    out_dir: str | Path,
    candidates_under: str | tuple[str, ...] = "checkpoints/distill/",
    npz_name: str = "distill.npz",
    json_name: str = "selection.json",
    rule: str = "sum",
) -> dict:
    """Apply the checkpoint rule to the rows of ``evaluate --json``; write ``json_name`` and ``npz_name``.

    ``scores_jsonl``: one file or a list of files (their rows together). Rows whose policy path contains
    ``candidates_under`` (or any of a tuple of them) are candidates (lowest ``checkpoint_score``
    wins, ties to the later round); the others are listed as references. Non-finite numbers are
    written as null (an experiment whose episodes all fell has no mean error). ``rule``: a key of ``RULES``.
    """
    import shutil

    if rule not in RULES:
        raise PedibenchError(f"distill select: unknown rule {rule!r}; known: {sorted(RULES)}")

    files = [scores_jsonl] if isinstance(scores_jsonl, (str, Path)) else list(scores_jsonl)
    under = (candidates_under,) if isinstance(candidates_under, str) else tuple(candidates_under)
    rows = [json.loads(line) for f in files for line in Path(f).read_text().splitlines() if line.strip()]
    by_policy: dict[str, list[dict]] = {}
    for r in rows:  # a policy scored on several seed pairs (e.g. the finalists of segment 5) is one entry
        by_policy.setdefault(r["policy"], []).append(r)
    cands: list[dict] = []
    refs: list[dict] = []
    for policy, group in by_policy.items():
        seed_sets = [tuple(g["seeds"]) for g in group]
        if len(set(seed_sets)) < len(seed_sets):
            raise PedibenchError(
                f"distill select: {policy} is scored twice on the same seeds {seed_sets} (the same rows in two "
                "files, or a file overwritten between runs): each seed set may count once"
            )
        if len(group) == 1:
            e = _selection_entry(group[0], rule)
        else:  # a policy scored on several seed sets (segment 5's finalists): the mean score, each set's figures
            pairs = [_selection_entry(g, rule) for g in group]
            e = {"policy": policy, "score": float(np.mean([x["score"] for x in pairs])), "seeds": list(seed_sets)}
            e["per_seed_pair"] = pairs
        (cands if any(u in e["policy"] for u in under) else refs).append(e)
    if not cands:
        raise PedibenchError(f"distill select: no candidate under {candidates_under!r} in {scores_jsonl}")

    def key(e):
        digits = re.search(r"(\d+)$", Path(e["policy"]).stem)  # round_007, seg4_it5600: the trailing number
        rnd = int(digits.group(1)) if digits else -1
        return (e["score"] if np.isfinite(e["score"]) else np.inf, -rnd)

    best = min(cands, key=key)
    out_dir = Path(out_dir)
    shutil.copyfile(best["policy"], out_dir / npz_name)
    sel = {
        "rule": RULE_TEXT[rule],
        "selected": best["policy"],
        "copied_to": str(out_dir / npz_name),
        "note": "null: not defined (every episode of that experiment fell: no mean error, the score is infinite)",
        "candidates": cands,
        "references_not_candidates": refs,
    }
    (out_dir / json_name).write_text(json.dumps(_finite_or_none(sel), indent=1))
    return sel
