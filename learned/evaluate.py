"""Evaluate a policy (.npz, or a training checkpoint .pt) in the core simulator.

Close-range box of the benchmark (control frame, m): x [0.45, 0.75],
y [-0.45, -0.05], z [-0.35, -0.15]; flat ground, 400 Hz physics, 50 Hz policy,
6 s episodes (the first 1 s is the controller's scripted stance prelude);
error = swing foot frame to target distance averaged over the last 0.2 s.

    python -m pedibench.learned.evaluate [--policy learned/policy.npz | --checkpoint X.pt] [--n 30]
    python -m pedibench.learned.evaluate --select 'runs/scratch/model_*.pt' --seed 100

    python -m pedibench.learned.evaluate --trained-box-split results/far_range_tracking/results.jsonl

``--trained-box-split`` splits a harness results table of the ``learned`` controller into the targets
inside the curriculum box the policy was trained at and those outside it.
``--select`` scores every matching checkpoint on the same targets, drawn with seed 100 unless
``--seed`` says otherwise: not the benchmark's 0, so choosing a checkpoint does not peek at the
reported numbers.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

CLOSE_RANGE_LOW = (0.45, -0.45, -0.35)
CLOSE_RANGE_HIGH = (0.75, -0.05, -0.15)


def evaluate(
    policy_path: str | Path,
    n: int = 30,
    seed: int = 0,
    duration_s: float = 6.0,
    low=CLOSE_RANGE_LOW,
    high=CLOSE_RANGE_HIGH,
    terrain: str = "flat",
) -> dict:
    """Summary dict: mean/median/p90 final error (m) over non-fallen episodes, falls, per-episode rows."""
    from pedibench.harness.episode import EpisodeSpec, episode_metrics, run_episode
    from pedibench.sim.world import Simulator, TerrainConfig, WorldConfig

    from .controller import make_learned

    world = WorldConfig(terrain=TerrainConfig(kind=terrain))
    sim = Simulator(world)
    robot = sim.robot
    ctrl = make_learned(robot, str(policy_path))
    targets = np.random.default_rng(seed).uniform(low, high, (n, 3))
    stance = tuple(i for i in range(len(robot.spec.legs)) if i != robot.spec.swing_index)
    rows = []
    for i, tgt in enumerate(targets):
        spec = EpisodeSpec(
            world=world,
            duration_s=duration_s,
            targets=((0.0, (float(tgt[0]), float(tgt[1]), float(tgt[2]))),),
            target_frame="control",
            seed=seed + i,
            settle_s=2.0,
        )
        rec = run_episode(sim, ctrl, spec)
        m = episode_metrics(rec, spec, stance)
        rows.append({"target_control_m": tgt.tolist(), **{k: m[k] for k in ("final_error_m", "fallen", "stance_kept")}})
    errs = np.array([r["final_error_m"] for r in rows if not r["fallen"]])
    falls = sum(r["fallen"] for r in rows)
    return {
        "n": n,
        "falls": int(falls),
        "fall_rate": falls / n,
        "mean_error_m": float(errs.mean()) if len(errs) else float("nan"),
        "median_error_m": float(np.median(errs)) if len(errs) else float("nan"),
        "p90_error_m": float(np.percentile(errs, 90)) if len(errs) else float("nan"),
        "within_0.05_m": float(np.mean(errs <= 0.05)) if len(errs) else 0.0,
        "stance_kept_rate": float(np.mean([r["stance_kept"] for r in rows])),
        "rows": rows,
    }


def evaluate_in_training_env(policy_path: str | Path, n: int = 30, seed: int = 0, duration_s: float = 5.0) -> dict:
    """Same targets, but in the *training* env (its solver settings, start in the stance, no prelude).

    Flat ground (terrain scale 0), no pushes, no foot force, no observation noise, deterministic
    policy. The targets are the close-range box in the benchmark's control frame (nominal base),
    converted to the training frame (stance base at reset). Comparing with ``evaluate`` separates
    the policy's own error from the sim-to-sim and prelude effects.
    """
    from .env import EnvConfig, PedipulationEnv
    from .policy import NumpyPolicy

    pol = NumpyPolicy.load(policy_path)
    env = PedipulationEnv(
        EnvConfig(num_envs=n, obs_noise=False, foot_force_max_n=0.0, init_joint_noise_rad=0.0), reset_now=False
    )
    env.terrain_scale, env.push_scale = 0.0, 0.0  # flat and unpushed from the first episodes on
    obs = env.reset(seed)
    targets = np.random.default_rng(seed).uniform(CLOSE_RANGE_LOW, CLOSE_RANGE_HIGH, (n, 3))
    from pedibench.sim.world import Simulator, WorldConfig

    nominal_base = Simulator(WorldConfig()).reset().base_pos_world  # the benchmark's control-frame origin
    offset = nominal_base - env.stance.base_pos_world  # control-frame origin relative to the stance base
    c, s_ = np.cos(env.frame_yaw), np.sin(env.frame_yaw)
    p = targets + offset
    env.target_world = env.frame_origin + np.c_[c * p[:, 0] - s_ * p[:, 1], s_ * p[:, 0] + c * p[:, 1], p[:, 2]]
    obs = env.observe()
    errs, fell = [], np.zeros(n, bool)
    steps = int(round(duration_s / env.cfg.policy_dt_s))
    for k in range(steps):
        obs, _, term, _, info = env.step(pol(obs))
        fell |= term
        if k >= steps - 10:
            errs.append(info["err_m"])
    env.close()
    e = np.mean(errs, axis=0)[~fell]
    return {
        "n": n,
        "falls": int(fell.sum()),
        "mean_error_m": float(e.mean()) if len(e) else float("nan"),
        "median_error_m": float(np.median(e)) if len(e) else float("nan"),
        "p90_error_m": float(np.percentile(e, 90)) if len(e) else float("nan"),
    }


def select_checkpoints(paths: list[Path], n: int = 30, seed: int = 100, duration_s: float = 6.0) -> list[dict]:
    """Close-range score of each checkpoint on one validation target set, in iteration order.

    Scores of neighbouring checkpoints differ by several centimetres (PPO noise), so the shipped
    policy is chosen on these validation targets, never on the benchmark's own (seed 0).
    """
    from .export_policy import export_checkpoint

    tmp = Path(tempfile.mkdtemp())
    rows = []
    for path in paths:
        pol = export_checkpoint(path, tmp / "policy.npz")
        res = evaluate(tmp / "policy.npz", n, seed, duration_s)
        prov = pol.meta.raw["provenance"]
        rows.append(
            {
                "checkpoint": str(path),
                "iteration": prov["iteration"],
                "curriculum_level": prov["curriculum_level"],
                **{k: res[k] for k in ("mean_error_m", "median_error_m", "p90_error_m", "falls")},
            }
        )
    return sorted(rows, key=lambda r: r["iteration"])


def trained_box_split(results_path: str | Path, policy_path: str | Path, controller: str = "learned") -> dict:
    """Final errors of ``controller``'s rows, split by whether the target lies in the policy's trained box.

    Harness targets are in the control frame (nominal four-leg base); the curriculum boxes are in
    the training frame (three-leg stance base). Both are z-up with the same heading, so the target
    moves by the difference of the two base positions.
    """
    from pedibench.control.stance import three_leg_stance
    from pedibench.harness.results import ResultsTable
    from pedibench.robots.model import load_robot
    from pedibench.robots.spec import DEFAULT_ROBOT
    from pedibench.sim.world import Simulator, WorldConfig

    from .curriculum import CurriculumConfig
    from .policy import NumpyPolicy

    meta = NumpyPolicy.load(policy_path).meta.raw
    level = int(meta["provenance"]["curriculum_level"])
    box = CurriculumConfig().box(level)
    robot = load_robot(meta.get("robot", DEFAULT_ROBOT))
    st = three_leg_stance(robot, meta["start"]["lift_m"], meta["start"]["margin_m"])
    offset = Simulator(WorldConfig()).reset().base_pos_world - st.base_pos_world
    groups: dict[str, list[dict]] = {"inside": [], "outside": []}
    for row in ResultsTable(results_path, read_only=True).rows():
        if row["key"]["controller"] != controller or row.get("error"):
            continue
        p = np.asarray(row["target"]) + offset
        inside = bool(np.all(p >= box.lo) and np.all(p <= box.hi))
        groups["inside" if inside else "outside"].append(row["metrics"])
    out: dict = {"curriculum_level": level, "trained_box_lo": box.lo, "trained_box_hi": box.hi}
    for name, ms in groups.items():
        errs = [m["final_error_m"] for m in ms if not m["fallen"]]
        out[name] = {
            "n": len(ms),
            "fall_rate": float(np.mean([m["fallen"] for m in ms])) if ms else float("nan"),
            "mean_error_m": float(np.mean(errs)) if errs else float("nan"),
            "median_error_m": float(np.median(errs)) if errs else float("nan"),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pedibench.learned.evaluate", description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--policy", default=None, help="policy .npz (default: the shipped learned/policy.npz)")
    g.add_argument("--checkpoint", default=None, help="training checkpoint .pt (exported to a temporary .npz)")
    g.add_argument("--select", default=None, metavar="GLOB", help="score every checkpoint matching GLOB")
    p.add_argument(
        "--trained-box-split", default=None, metavar="RESULTS", help="split a results.jsonl by the trained box"
    )
    p.add_argument("--n", type=int, default=30)
    p.add_argument("--seed", type=int, default=None, help="target seed (default 0; 100 with --select)")
    p.add_argument("--duration", type=float, default=6.0)
    p.add_argument("--terrain", default="flat", choices=["flat", "rough"])
    p.add_argument("--json", default=None, help="write the summary here")
    p.add_argument("--train-env", action="store_true", help="evaluate in the training env instead (see docstring)")
    a = p.parse_args(argv)
    from .export_policy import export_checkpoint
    from .policy import DEFAULT_POLICY_PATH

    if a.trained_box_split:
        res = trained_box_split(a.trained_box_split, DEFAULT_POLICY_PATH if a.policy is None else a.policy)
        print(json.dumps(res, indent=1))
        return 0
    if a.select:
        import glob

        paths = [Path(p) for p in glob.glob(a.select)]
        if not paths:
            raise SystemExit(f"--select: no checkpoint matches {a.select!r}")
        rows = select_checkpoints(paths, a.n, 100 if a.seed is None else a.seed, a.duration)
        for r in rows:
            print(
                f"it {r['iteration']:5d} level {r['curriculum_level']} mean {r['mean_error_m']:.4f} "
                f"median {r['median_error_m']:.4f} p90 {r['p90_error_m']:.4f} falls {r['falls']}"
            )
        if a.json:
            Path(a.json).write_text(json.dumps(rows, indent=1))
        return 0
    path = a.policy or DEFAULT_POLICY_PATH
    a.seed = 0 if a.seed is None else a.seed
    if a.checkpoint:
        path = Path(tempfile.mkdtemp()) / "policy.npz"
        export_checkpoint(a.checkpoint, path)
    if a.train_env:
        res = evaluate_in_training_env(path, a.n, a.seed, a.duration - 1.0)
    else:
        res = evaluate(path, a.n, a.seed, a.duration, terrain=a.terrain)
    short = {k: v for k, v in res.items() if k != "rows"}
    print(json.dumps(short, indent=1))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
