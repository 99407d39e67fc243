"""``pedibench train``: PPO (rsl_rl) on the vectorised MuJoCo pedipulation env, on the CPU.

Uses rsl_rl's ``PPO`` algorithm and ``MLPModel`` actor/critic with the Isaac
Lab port's hyperparameters; the loop around them is ours so that the CSV log
carries every reward term, the tracking error, the curriculum level and the
throughput, and so that checkpoints also hold the curriculum state.

Checkpoints (``<log-dir>/model_<it>.pt`` every ``--save-interval`` iterations,
``<log-dir>/latest.pt`` after every iteration) are resumable with ``--resume
PATH``; the CSV (``<log-dir>/progress.csv``) is appended to. A checkpoint holds
the envs' state and every RNG state, so a resumed run with the same
``--num-envs`` continues bit-for-bit as if it had never stopped. Export to the shipped policy with ``python -m
pedibench.learned.export_policy CHECKPOINT``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import signal
import time
from pathlib import Path

import numpy as np

from .policy import RUNS_DIR


def ppo_config(num_steps_per_env: int = 24, hidden_dims=(256, 128, 128), init_std: float = 0.3) -> dict:
    """rsl_rl train cfg; PPO numbers from the Isaac Lab port (REFERENCE.md)."""
    return {
        "num_steps_per_env": num_steps_per_env,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},  # actor and critic see the same obs (paper)
        "algorithm": {
            "class_name": "rsl_rl.algorithms.PPO",
            "num_learning_epochs": 5,
            "num_mini_batches": 4,
            "clip_param": 0.2,
            "gamma": 0.99,
            "lam": 0.95,
            "value_loss_coef": 1.0,
            "entropy_coef": 0.004,
            "learning_rate": 1e-4,
            "max_grad_norm": 1.0,
            "use_clipped_value_loss": True,
            "schedule": "adaptive",
            "desired_kl": 0.01,
        },
        "actor": {
            "class_name": "rsl_rl.models.MLPModel",
            "hidden_dims": list(hidden_dims),
            "activation": "elu",
            "obs_normalization": True,
            "distribution_cfg": {"class_name": "rsl_rl.modules.GaussianDistribution", "init_std": init_std},
        },
        "critic": {
            "class_name": "rsl_rl.models.MLPModel",
            "hidden_dims": list(hidden_dims),
            "activation": "elu",
            "obs_normalization": True,
        },
        "multi_gpu": None,
    }


class TorchVecEnv:
    """rsl_rl ``VecEnv`` adapter around the numpy ``PedipulationEnv``."""

    def __init__(self, env):
        import torch
        from tensordict import TensorDict

        self._torch, self._td = torch, TensorDict
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.cfg.episode_steps
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg = dataclasses.asdict(env.cfg)

    def _wrap(self, obs: np.ndarray):
        t = self._torch.from_numpy(obs.astype(np.float32))
        return self._td({"policy": t}, batch_size=[self.num_envs])

    def get_observations(self):
        return self._wrap(self.env.obs)

    def step(self, actions):
        obs, rew, term, tout, info = self.env.step(actions.numpy().astype(np.float64))
        torch = self._torch
        dones = torch.from_numpy(term | tout).to(torch.long)
        extras = {"time_outs": torch.from_numpy(tout).to(torch.float32), "info": info}
        self.episode_length_buf = torch.from_numpy(self.env.episode_step.copy())
        return self._wrap(obs), torch.from_numpy(rew.astype(np.float32)), dones, extras


def _save(
    path: Path, alg, it: int, env, args_dict: dict, total_steps: int, wall_s: float, std_set: dict | None = None
) -> None:
    import torch

    d = alg.save()
    d.update(
        {
            "action_std_set": std_set,  # where this lineage's last --set-action-std started a branch
            "iter": it,
            "curriculum_level": env.level,
            "total_steps": total_steps,
            "wall_s": wall_s,
            "args": args_dict,
            "env_cfg": json.loads(json.dumps(dataclasses.asdict(env.cfg), default=str)),
            "env_snapshot": env.snapshot(),
            "torch_rng_state": torch.get_rng_state(),
        }
    )
    tmp = path.with_suffix(".tmp")
    torch.save(d, tmp)
    os.replace(tmp, path)


def _trim_log(csv_path: Path, start_it: int) -> list[str] | None:
    """Existing log header (None if no log); drops rows of iterations >= ``start_it``.

    Those rows come from a run that went on past the checkpoint being resumed (a crash after the
    row was written, or an older checkpoint resumed into the same folder); the resume re-logs them.
    """
    if not csv_path.exists():
        return None
    with open(csv_path, newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames, list(reader)
    if not fields:
        return None
    kept = [r for r in rows if int(r["iter"]) < start_it]
    if len(kept) != len(rows):
        tmp = csv_path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields)
            w.writeheader()
            w.writerows(kept)
        os.replace(tmp, csv_path)
    return list(fields)


def _apply_ramps(env, it: int, args) -> None:
    """Push size, terrain roughness and smoothness-penalty weights at iteration ``it`` (README, difference 6)."""
    ramp = min(1.0, it / max(1, args.push_ramp_iters))
    env.push_scale = 0.25 + 0.75 * ramp
    env.terrain_scale = ramp
    env.penalty_scale = 0.1 + 0.9 * min(1.0, it / max(1, args.penalty_ramp_iters))


def load_policy_into_actor(alg, policy, count: int) -> None:
    """Set the PPO actor's MLP and observation normaliser to a policy file's (``NumpyPolicy``).

    A warm start (``--init-from``, e.g. the distilled student of learned/distill.py): the actor's
    mean action then equals ``policy(obs)``. The critic keeps its fresh MLP but gets the same
    normaliser. ``count`` is the sample count the normalisers carry on, so the first PPO batches
    update the statistics gently instead of replacing them. Raises ``PolicyFileError`` when the
    shapes or the normaliser epsilon differ from the actor's.
    """
    import torch

    from pedibench.core.errors import PolicyFileError

    actor = alg.get_policy()
    sd = actor.state_dict()
    lin = sorted({int(k.split(".")[1]) for k in sd if k.startswith("mlp.") and k.endswith(".weight")})
    where = "--init-from"
    if len(lin) != len(policy.weights):
        raise PolicyFileError(where, f"{len(policy.weights)} layers, the actor has {len(lin)}")
    for i, (W, b) in zip(lin, policy.weights, strict=True):
        if tuple(sd[f"mlp.{i}.weight"].shape) != W.shape or tuple(sd[f"mlp.{i}.bias"].shape) != b.shape:
            raise PolicyFileError(
                where, f"layer mlp.{i} is {W.shape}, the actor's {tuple(sd[f'mlp.{i}.weight'].shape)}"
            )
        sd[f"mlp.{i}.weight"] = torch.as_tensor(W, dtype=torch.float32)
        sd[f"mlp.{i}.bias"] = torch.as_tensor(b, dtype=torch.float32)
    norm = {
        "_mean": torch.as_tensor(policy.obs_mean, dtype=torch.float32)[None],
        "_std": torch.as_tensor(policy.obs_std, dtype=torch.float32)[None],
        "_var": torch.as_tensor(policy.obs_std**2, dtype=torch.float32)[None],
        "count": torch.tensor(int(count), dtype=torch.long),
    }
    for model in (actor, getattr(alg, "critic", None)):
        normaliser = getattr(model, "obs_normalizer", None)
        if model is None or normaliser is None:
            continue
        if abs(float(normaliser.eps) - policy.eps) > 1e-12:
            raise PolicyFileError(where, f"normaliser eps {policy.eps}, the actor's {normaliser.eps}")
        if model is actor:
            sd.update({f"obs_normalizer.{k}": v for k, v in norm.items()})
        else:
            msd = model.state_dict()
            msd.update({f"obs_normalizer.{k}": v for k, v in norm.items()})
            model.load_state_dict(msd, strict=True)
    actor.load_state_dict(sd, strict=True)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pedibench train",
        description="Train the RF-foot tracking policy with PPO (rsl_rl) in MuJoCo on the CPU. "
        "Writes progress.csv and resumable checkpoints to --log-dir.",
    )
    p.add_argument(
        "--iterations", type=int, default=None, help="PPO iterations to run, on top of a resumed run (default 4000)"
    )
    p.add_argument("--num-envs", type=int, default=512, help="parallel MuJoCo worlds")
    p.add_argument("--resume", type=str, default=None, help="checkpoint (.pt) to continue from")
    p.add_argument(
        "--init-from",
        type=str,
        default=None,
        help="policy file (.npz) whose actor weights and observation normaliser start a fresh run "
        "(e.g. the distilled student, learned/distill.py); not with --resume",
    )
    p.add_argument(
        "--init-count",
        type=int,
        default=100_000,
        help="with --init-from: the sample count the loaded normaliser carries on with",
    )
    p.add_argument("--log-dir", type=str, default=str(RUNS_DIR / "pedipulation"), help="output folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save-interval", type=int, default=50, help="iterations between checkpoints")
    p.add_argument(
        "--threads",
        type=int,
        default=os.cpu_count() or 1,
        help="MuJoCo rollout threads (default: all cores; results do not depend on it)",
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch threads; 1 by default: on a shared 2-core machine 2 threads made the PPO update 4-12x slower",
    )
    p.add_argument(
        "--push-ramp-iters",
        type=int,
        default=800,
        help="iterations over which pushes (from 1/4) and terrain roughness (from 0) grow to full size",
    )
    p.add_argument(
        "--penalty-ramp-iters",
        type=int,
        default=1000,
        help="iterations over which the smoothness penalties grow from 10%% to the paper's weights",
    )
    p.add_argument("--curriculum-level", type=int, default=None, help="override the curriculum level (e.g. on resume)")
    p.add_argument(
        "--range-replay",
        action="store_true",
        help="draw each current-level command from the box of a level chosen uniformly in 0..level "
        "(curriculum.CurriculumConfig.range_replay; not in the paper)",
    )
    p.add_argument(
        "--current-box-share",
        type=float,
        default=0.0,
        help="with --range-replay: share of the commands drawn from the current level's box instead of a "
        "replayed level (curriculum.CurriculumConfig.current_box_share; not in the paper)",
    )
    p.add_argument(
        "--approach-weight",
        type=float,
        default=0.0,
        help="weight of the base-approach reward (rewards.base_approach; not in the paper); 0: not used",
    )
    p.add_argument(
        "--hip-approach-weight",
        type=float,
        default=0.0,
        help="weight of the hip-approach reward (rewards.hip_approach: the approach term at the swing hip, "
        "0.7 m radius; not in the paper); 0: not used",
    )
    p.add_argument(
        "--heading-weight",
        type=float,
        default=0.0,
        help="weight of the heading term (rewards.target_heading: face a target out of the hip's reach; "
        "not in the paper); 0: not used",
    )
    p.add_argument(
        "--lateral-speed-weight",
        type=float,
        default=0.0,
        help="weight (negative: a penalty) of the squared sideways base speed (m^2/s^2) while the target is out "
        "of the hip's reach (term 'lateral_speed', rewards.lateral_speed_sq; not in the paper); 0: not used",
    )
    p.add_argument(
        "--termination-weight",
        type=float,
        default=None,
        help="weight of the termination penalty instead of the paper's -80 (times dt, like every term; "
        "not in the paper)",
    )
    p.add_argument(
        "--base-force-max-n",
        type=float,
        default=0.0,
        help="constant horizontal base force in half of the episodes, magnitude uniform up to this (N), from a "
        "random step in the episode's first half (EnvConfig.base_force_max_n; not in the paper); 0: none",
    )
    p.add_argument(
        "--approach-speed-m-s",
        type=float,
        default=0.5,
        help="speed toward the target that earns the full approach term (EnvConfig.approach_speed_m_s; "
        "not in the paper)",
    )
    p.add_argument(
        "--entropy-coef",
        type=float,
        default=None,
        help="PPO entropy coefficient instead of the port's 0.004 (not in the paper)",
    )
    p.add_argument(
        "--set-action-std",
        type=float,
        default=None,
        help="set the policy's exploration std (every joint) to this after loading --resume / --init-from: "
        "once, at the start of a branch (a resume of that branch omits it; not in the paper)",
    )
    p.add_argument("--quick", action="store_true", help="smoke test: 32 envs, 8 steps each, 2 iterations by default")
    return p


def reward_weights(args: argparse.Namespace) -> dict[str, float]:
    """The paper's weights with the command line's optional terms and overrides (each documented in
    learned/README.md's list of differences)."""
    from .rewards import REWARD_WEIGHTS  # numpy only, but the env stack stays off the import path of --help

    return (
        dict(REWARD_WEIGHTS)
        | ({"base_approach": args.approach_weight} if args.approach_weight else {})
        | ({"hip_approach": args.hip_approach_weight} if args.hip_approach_weight else {})
        | ({"target_heading": args.heading_weight} if args.heading_weight else {})
        | ({"lateral_speed": args.lateral_speed_weight} if args.lateral_speed_weight else {})
        | ({"termination": args.termination_weight} if args.termination_weight is not None else {})
    )


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        import torch
        from rsl_rl.algorithms import PPO
    except ImportError as e:  # pragma: no cover - depends on the optional extra
        raise SystemExit(f"training needs the optional extra: pip install 'pedibench[train]' ({e})") from None

    from .curriculum import CurriculumConfig
    from .env import EnvConfig, PedipulationEnv

    if args.init_from and args.resume:
        raise SystemExit("--init-from starts a fresh run; a --resume checkpoint already holds its actor")
    if args.set_action_std is not None and not (args.set_action_std > 0.0 and (args.resume or args.init_from)):
        raise SystemExit(
            f"--set-action-std {args.set_action_std}: a std > 0 that starts a branch (needs --resume or --init-from)"
        )
    try:  # CurriculumConfig holds the check; here it is reported in the flags' names
        curriculum = CurriculumConfig(range_replay=args.range_replay, current_box_share=args.current_box_share)
    except ValueError as e:
        raise SystemExit(f"--current-box-share {args.current_box_share}: a share in [0, 1], with --range-replay") from e
    if args.quick:
        args.num_envs, args.save_interval = 32, 1
    if args.iterations is None:
        args.iterations = 2 if args.quick else 4000
    old_threads = torch.get_num_threads()
    torch.set_num_threads(args.torch_threads)
    torch.manual_seed(args.seed)
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    weights = reward_weights(args)
    env_cfg = EnvConfig(
        num_envs=args.num_envs,
        nthread=args.threads,
        curriculum=curriculum,
        reward_weights=tuple(weights.items()),
        base_force_max_n=args.base_force_max_n,
        approach_speed_m_s=args.approach_speed_m_s,
    )
    env = PedipulationEnv(env_cfg, seed=args.seed, reset_now=False)
    _apply_ramps(env, 0, args)
    env.reset(args.seed)  # after the ramps: the first episodes already see iteration 0's terrain and pushes
    venv = TorchVecEnv(env)
    cfg = ppo_config(num_steps_per_env=8 if args.quick else 24)
    if args.entropy_coef is not None:
        cfg["algorithm"]["entropy_coef"] = args.entropy_coef
    alg = PPO.construct_algorithm(venv.get_observations(), venv, cfg, "cpu")
    # Near-zero initial action mean: the untrained policy then holds the start stance instead of
    # kicking every joint by up to ~0.3 rad (an exploration aid; see README).
    with torch.no_grad():
        last = alg.get_policy().mlp[-1]
        last.weight.mul_(0.01)
        last.bias.zero_()
    if args.init_from:
        from .policy import NumpyPolicy

        load_policy_into_actor(alg, NumpyPolicy.load(args.init_from, env.robot.joint_names), args.init_count)
        print(f"actor and normaliser from {args.init_from}", flush=True)
    start_it, total_steps, wall0 = 0, 0, 0.0
    std_set = None
    if args.resume:
        if not Path(args.resume).is_file():
            raise SystemExit(f"--resume {args.resume}: no such checkpoint file")
        ck = torch.load(args.resume, weights_only=False, map_location="cpu")
        alg.load(ck, None, strict=True)
        ck_args = ck.get("args", {})
        std_set = ck.get("action_std_set")
        if args.set_action_std is not None and std_set and Path(std_set["log_dir"]).resolve() == log_dir.resolve():
            raise SystemExit(
                f"{args.resume}: this branch set its std when it started; its resume omits --set-action-std"
            )
        if args.entropy_coef is None and ck_args.get("entropy_coef") is not None:
            # a branch's entropy coefficient carries on through its resumes (else it would fall back to the port's)
            args.entropy_coef = cfg["algorithm"]["entropy_coef"] = alg.entropy_coef = float(ck_args["entropy_coef"])
            print(f"entropy coefficient {args.entropy_coef} from the checkpoint", flush=True)
        start_it = int(ck["iter"]) + 1
        env.level = int(ck.get("curriculum_level", 0))
        total_steps = int(ck.get("total_steps", 0))
        wall0 = float(ck.get("wall_s", 0.0))
        snap = ck.get("env_snapshot")
        if snap is not None and "config" not in snap:
            # Snapshots written before they carried their config (e.g. the committed latest.pt): the
            # checkpoint's env_cfg is the same record, thread count included.
            snap = {**snap, "config": {k: v for k, v in ck["env_cfg"].items() if k != "nthread"}}
        why = env.snapshot_mismatch(snap) if snap is not None else ["no env snapshot"]
        if not why:
            env.restore(snap)
            torch.set_rng_state(ck["torch_rng_state"])
        how = "exact (env state and RNGs restored)" if not why else "fresh episodes: " + "; ".join(why)
        print(f"resumed {args.resume}: iteration {start_it}, level {env.level}, {total_steps} steps, {how}", flush=True)
    if args.set_action_std is not None:
        with torch.no_grad():  # the scalar-std parameterisation of ppo_config's GaussianDistribution
            alg.get_policy().distribution.std_param.fill_(args.set_action_std)
        std_set = {"std": args.set_action_std, "iter": start_it, "log_dir": str(log_dir)}
        print(f"action std set to {args.set_action_std}", flush=True)
    if args.curriculum_level is not None:
        env.level = args.curriculum_level
    args_dict = vars(args)
    (log_dir / "config.json").write_text(
        json.dumps({"args": args_dict, "ppo": cfg, "env": dataclasses.asdict(env.cfg)}, indent=1, default=str)
    )
    csv_path = log_dir / "progress.csv"
    if not args.resume and (csv_path.exists() or (log_dir / "latest.pt").exists()):
        raise SystemExit(f"{log_dir} holds another run (progress.csv / latest.pt): --resume it or use a new --log-dir")
    fields = _trim_log(csv_path, start_it)
    writer = None
    stop = {"flag": False}
    old_handler = signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    obs = venv.get_observations()
    alg.train_mode()
    t_start = time.time()
    it = start_it - 1
    try:
        for it in range(start_it, start_it + args.iterations):
            _apply_ramps(env, it, args)
            t0 = time.time()
            ep_terms: dict[str, list] = {}
            ep_len, errs, falls, dones_n, cmd_err = [], [], 0, 0, []
            with torch.inference_mode():
                for _ in range(cfg["num_steps_per_env"]):
                    actions = alg.act(obs)
                    obs, rew, dones, extras = venv.step(actions)
                    alg.process_env_step(obs, rew, dones, extras)
                    info = extras["info"]
                    errs.append(float(info["err_m"].mean()))
                    falls += int(info["terms"]["termination"].sum())
                    dones_n += int(dones.sum())
                    for k, v in info["episode"].items():
                        ep_terms.setdefault(k, []).extend(v.tolist())
                    ep_len.extend(info["episode_len"].tolist())
                    if "command_end_err_m" in info:
                        cmd_err.append(info["command_end_err_m"])
                t1 = time.time()
                alg.compute_returns(obs)
            losses = alg.update()
            t2 = time.time()
            n_steps = cfg["num_steps_per_env"] * env.num_envs
            total_steps += n_steps
            row = {
                "iter": it,
                "total_steps": total_steps,
                "wall_s": round(wall0 + time.time() - t_start, 1),
                "steps_per_s": round(n_steps / (t2 - t0), 1),
                "collect_steps_per_s": round(n_steps / (t1 - t0), 1),
                "learn_s": round(t2 - t1, 3),
                "level": env.level,
                "push_scale": round(env.push_scale, 3),
                "terrain_scale": round(env.terrain_scale, 3),
                "penalty_scale": round(env.penalty_scale, 3),
                "err_mean_m": round(float(np.mean(errs)), 4),
                "command_end_err_m": round(cmd_err[-1], 4) if cmd_err else "",
                "falls_per_step": falls / n_steps,
                "episodes_done": dones_n,
                "ep_len_mean": round(float(np.mean(ep_len)), 1) if ep_len else "",
                "lr": alg.learning_rate,
                "action_std": round(float(alg.get_policy().output_std.detach().mean()), 4),
            }
            row.update({f"loss_{k}": round(float(v), 5) for k, v in losses.items()})
            for k in env.weights:
                row[f"ep_{k}"] = round(float(np.mean(ep_terms[k])), 4) if ep_terms.get(k) else ""
            if writer is None:
                new = fields is None
                fields = fields or list(row)
                if set(row) - set(fields):
                    print(f"progress.csv: its header lacks {sorted(set(row) - set(fields))}; not logged", flush=True)
                fh = open(csv_path, "a", newline="")
                writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
                if new:
                    writer.writeheader()
            writer.writerow(row)
            fh.flush()
            print(
                f"it {it} steps {total_steps} {row['steps_per_s']}/s err {row['err_mean_m']} "
                f"cmd_end {row['command_end_err_m']} lvl {env.level} falls/step {row['falls_per_step']:.2e} "
                f"std {row['action_std']} lr {alg.learning_rate:.2e}",
                flush=True,
            )
            # latest.pt after every iteration: a crash or SIGTERM loses at most the iteration in progress.
            wall = wall0 + time.time() - t_start
            _save(log_dir / "latest.pt", alg, it, env, args_dict, total_steps, wall, std_set)
            if it % args.save_interval == 0:
                _save(log_dir / f"model_{it}.pt", alg, it, env, args_dict, total_steps, wall, std_set)
            if stop["flag"]:
                break
    finally:
        env.close()
        signal.signal(signal.SIGTERM, old_handler)
        torch.set_num_threads(old_threads)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
