"""Teacher-student distillation of ``mpc_wbc`` into the learned policy (DAgger), in the core ``Simulator``.

The teacher (``baselines/mpc_wbc.py``) is a 400 Hz torque controller; the student is the policy of
the shipped contract: 48 observations (``observations.observation_from_state``) -> action ``a``
(12,), joint PD target ``q_default + 0.5 * clip(a, +-3)`` with kp 400 / kd 10 and the constant
stance feed-forward ``torque_ff_nm``, held for 20 ms, after the scripted 1.0 s stance transition.

Label conversion (``torque_to_action``): the PD target that makes the simulator's joint drive
produce exactly the teacher's torque at the label instant,

    q_t = q + (tau_teacher - tau_ff + kd * qd) / kp,    a* = (q_t - q_default) / 0.5,

so ``kp (q_t - q) - kd qd + tau_ff == tau_teacher`` there; it is held for the 20 ms policy step
(zero-order hold). lab/README.md ("Teacher-student distillation") reports how far this 50 Hz
imitation of the teacher gets, and the variants that did worse.

DAgger (``run``): every round rolls out episodes in which each 50 Hz step executes the teacher's
converted action with probability ``beta`` (1 in round 0, falling linearly to 0) and the student's
otherwise; the teacher runs at every physics step on the true state (so its gait clock, MPC and
reach phases advance as in its own loop) and labels every visited state; the data are aggregated
and the MLP (256-128-128 ELU, the PPO actor's shape) is fitted by MSE to the clipped labels, warm
started from the previous round. Targets come from the close-range and far-range experiment boxes,
drawn with seeds derived from ``DistillConfig.seed`` (never the benchmark's seed 0).

Label filters and DART (``DistillConfig.drop_failed_qp``, ``drop_before_fall_s``, ``dart_noise_std``;
all off by default, so older runs resume unchanged): labels of teacher calls whose QP failed and of
the last steps before a fall are kept in the round's data file but masked out of the fit (``keep``);
with DART noise a teacher-driven step executes the teacher's action plus Gaussian noise while the
label stays the clean teacher action, so the data hold the teacher's recoveries from perturbed states.

Resume: each round writes ``round_NNN.npz`` (the student, the shipped policy format) and
``data_NNN.npz`` (that round's samples) into the output folder, plus ``state.json``. A round's
rollouts depend only on (config, round index, previous student), and its training only on the
aggregated data, the previous student's weights and a per-round torch seed, so a resumed run
reproduces an uninterrupted one bit for bit (tested).

    python -m pedibench.learned.distill run --out runs/distill --rounds 8
    python -m pedibench.learned.distill evaluate runs/distill/round_007.npz --seeds 7 8
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from pedibench.core.errors import PedibenchError

# The parts live in distill_config, distill_student, distill_rollout and distill_select; their names stay
# importable from here (``pedibench.learned.distill.select`` and so on).
from .distill_config import BENCHMARK_SEED, CLOSE_BOX_CONTROL_M, FAR_BOX_CONTROL_M, DistillConfig
from .distill_rollout import DaggerRollout, EpisodeData, round_targets
from .distill_select import (
    PUSH_AXIS_X,
    PUSH_DISPLACEMENT_TARGET_M,
    RULE_TEXT,
    RULES,
    VALIDATION_PUSH,
    checkpoint_score,
    evaluate_candidate,
    evaluate_pushes,
    select,
    target_push_score,
    target_score,
)
from .distill_student import applied_torque_nm, fit_student, student_meta, torque_to_action

__all__ = [
    "BENCHMARK_SEED",
    "CLOSE_BOX_CONTROL_M",
    "FAR_BOX_CONTROL_M",
    "PUSH_AXIS_X",
    "PUSH_DISPLACEMENT_TARGET_M",
    "RULES",
    "RULE_TEXT",
    "VALIDATION_PUSH",
    "DaggerRollout",
    "DistillConfig",
    "EpisodeData",
    "PedibenchError",
    "applied_torque_nm",
    "checkpoint_score",
    "evaluate_candidate",
    "evaluate_pushes",
    "fit_student",
    "main",
    "round_targets",
    "run",
    "select",
    "student_meta",
    "target_push_score",
    "target_score",
    "torque_to_action",
]


# ------------------------------------------------------------------ the DAgger loop
def cfg_defaults() -> dict:
    """``DistillConfig``'s defaults as stored in ``state.json``."""
    d = dataclasses.asdict(DistillConfig())
    d["hidden_dims"] = list(d["hidden_dims"])
    return d


def _round_paths(out: Path, r: int) -> tuple[Path, Path]:
    return out / f"round_{r:03d}.npz", out / f"data_{r:03d}.npz"


def run(cfg: DistillConfig, out: str | Path, log=print) -> Path:
    """DAgger for ``cfg.rounds`` rounds into folder ``out``; resumes after the last finished round there.

    Returns the path of the last round's student. A folder written with another config is refused.
    """
    from .policy import NumpyPolicy

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / "state.json"
    cfg_dict = dataclasses.asdict(cfg)
    cfg_dict["hidden_dims"] = list(cfg.hidden_dims)
    done = 0
    history: list[dict] = []
    if state_path.exists():
        st = json.loads(state_path.read_text())
        # a field added after the run was written ran with its default
        old = {**cfg_defaults(), **st["config"]}
        if {k: v for k, v in old.items() if k != "rounds"} != {k: v for k, v in cfg_dict.items() if k != "rounds"}:
            raise PedibenchError(f"distill: {out} holds a run with config {old}, not {cfg_dict}")
        done, history = int(st["rounds_done"]), list(st["history"])
        log(f"resuming after round {done - 1} from {out}")
    roll = DaggerRollout(
        teacher_foot_fade_m=cfg.teacher_foot_fade_m,
        action_clip=cfg.action_clip,
        teacher_at_policy_rate=cfg.teacher_at_policy_rate,
    )
    student = NumpyPolicy.load(_round_paths(out, done - 1)[0], roll.robot.joint_names) if done else None
    data_obs, data_lab = [], []
    for r in range(done):
        with np.load(_round_paths(out, r)[1]) as z:  # data written before the filters existed: keep all
            keep = z["keep"] if "keep" in z.files else np.ones(len(z["obs"]), bool)
            data_obs.append(z["obs"][keep])
            data_lab.append(z["labels"][keep])
    n_cut = int(round(cfg.drop_before_fall_s / roll.policy_dt_s))
    for r in range(done, cfg.rounds):
        t0 = time.perf_counter()
        beta = cfg.beta(r)
        rng = np.random.default_rng([cfg.seed, r, 1])
        noise_rng = np.random.default_rng([cfg.seed, r, 2])
        eps = []
        for i, (target, dur) in enumerate(round_targets(cfg, r)):
            eps.append(
                roll.episode(
                    target,
                    dur,
                    beta,
                    student,
                    rng,
                    seed=cfg.seed + 1000 * r + i,
                    noise_std=cfg.dart_noise_std,
                    noise_rng=noise_rng,
                )
            )
        obs = np.concatenate([e.obs for e in eps]).astype(np.float32)
        lab = np.concatenate([e.labels for e in eps]).astype(np.float32)
        keep = np.concatenate([e.keep_mask(cfg.drop_failed_qp, n_cut) for e in eps]).astype(bool)
        np.savez_compressed(_round_paths(out, r)[1], obs=obs, labels=lab, keep=keep)
        data_obs.append(obs[keep])
        data_lab.append(lab[keep])
        t_roll = time.perf_counter() - t0
        n_far = int(round(cfg.far_fraction * cfg.episodes_per_round))
        prov = {
            "method": "dagger_mpc_wbc",
            "round": r,
            "samples": int(sum(len(o) for o in data_obs)),
            "config": cfg_dict,
        }
        if prov["samples"] == 0:
            raise PedibenchError(f"distill: round {r} has no samples left to fit (label filters of {cfg})")
        meta = student_meta(roll.robot, cfg.hidden_dims, prov, cfg.action_clip)
        pol, losses = fit_student(
            np.concatenate(data_obs), np.concatenate(data_lab), meta, cfg, seed=cfg.seed * 100 + r, init=student
        )
        path = _round_paths(out, r)[0]
        pol.save(path)
        student = NumpyPolicy.load(path, roll.robot.joint_names)  # the float32 weights the next round runs
        row = {
            "round": r,
            "beta": beta,
            "samples_round": int(len(obs)),
            "samples_total": prov["samples"],  # the fitted (kept) samples of all rounds so far
            "dropped_qp_failed": int(sum(int(e.label_qp_failed.sum()) for e in eps)) if cfg.drop_failed_qp else 0,
            "dropped_round": int(len(obs) - keep.sum()),
            "falls": int(sum(e.fallen for e in eps)),
            "far_error_m_mean": float(np.mean([e.final_error_m for e in eps[:n_far]])) if n_far else None,
            "close_error_m_mean": float(np.mean([e.final_error_m for e in eps[n_far:]])) if n_far < len(eps) else None,
            "teacher_share": float(np.mean([e.teacher_share for e in eps])),
            "teacher_qp_failed_calls": int(sum(e.teacher_qp_failed for e in eps)),
            "teacher_errors": sum(e.teacher_error is not None for e in eps),
            "mse_first": losses[0],
            "mse_last": losses[-1],
            "rollout_s": round(t_roll, 1),
            "fit_s": round(time.perf_counter() - t0 - t_roll, 1),
        }
        history.append(row)
        state_path.write_text(json.dumps({"config": cfg_dict, "rounds_done": r + 1, "history": history}, indent=1))
        log(json.dumps(row))
    return _round_paths(out, cfg.rounds - 1)[0]


# ------------------------------------------------------------------ command line
def _parse_bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pedibench.learned.distill", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="DAgger rounds (resumes in --out)")
    r.add_argument("--out", default="runs/distill")
    for f in dataclasses.fields(DistillConfig):
        if f.name == "hidden_dims":
            continue
        kind = _parse_bool if isinstance(f.default, bool) else type(f.default)
        r.add_argument("--" + f.name.replace("_", "-"), type=kind, default=f.default)
    e = sub.add_parser("evaluate", help="validation scores of policy files")
    e.add_argument("policies", nargs="+")
    e.add_argument("--seeds", type=int, nargs="+", default=[7, 8])
    e.add_argument("--quick", action="store_true")
    e.add_argument("--json", default=None, help="append one JSON line per policy here")
    e.add_argument(
        "--pushes",
        action="store_true",
        help="also the validation pushes (learned/validation/push_132n.toml; one size: --quick does not shorten it)",
    )
    c = sub.add_parser("select", help="apply the checkpoint rule to evaluate --json rows")
    c.add_argument("scores", nargs="+", help="evaluate --json files (their rows together)")
    c.add_argument("--out-dir", default="runs/candidates")
    c.add_argument("--candidates-under", nargs="+", default=["distill/"], help="policy paths containing any of these")
    c.add_argument("--npz-name", default="distill.npz", help="the winner is copied to OUT_DIR/NPZ_NAME")
    c.add_argument("--json-name", default="selection.json")
    c.add_argument(
        "--rule",
        choices=sorted(RULES),
        default="sum",
        help="sum: runs a-g, segments 2-3; targets: segment 4; targets_push: segment 5",
    )
    a = p.parse_args(argv)
    if a.cmd == "select":
        sel = select(a.scores, a.out_dir, a.candidates_under, a.npz_name, a.json_name, a.rule)
        print(f"selected {sel['selected']} -> {sel['copied_to']}")
        return 0
    if a.cmd == "run":
        cfg = DistillConfig(
            **{f.name: getattr(a, f.name) for f in dataclasses.fields(DistillConfig) if f.name != "hidden_dims"}
        )
        print(run(cfg, a.out))
        return 0
    for path in a.policies:
        t0 = time.perf_counter()
        s = evaluate_candidate(path, tuple(a.seeds), a.quick)
        if a.pushes:
            s["validation_push"] = evaluate_pushes(path, tuple(a.seeds))
        row = {
            "policy": path,
            "seeds": a.seeds,
            "quick": a.quick,
            "score": checkpoint_score(s),
            **s,
            "wall_s": round(time.perf_counter() - t0, 1),
        }
        print(json.dumps(row))
        if a.json:
            with open(a.json, "a") as fh:
                fh.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
