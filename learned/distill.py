"""Teacher-student distillation of ``mpc_wbc`` into the learned policy (DAgger), in the core ``Simulator``.

The teacher (``baselines/mpc_wbc.py``) is a 400 Hz torque controller; the student is the policy of
the shipped contract: 48 observations (``observations.observation_from_state``) -> action ``a``
(12,), joint PD target ``q_default + 0.5 * clip(a, +-3)`` with kp 400 / kd 10 and the constant
stance feed-forward ``torque_ff_nm``, held for 20 ms, after the scripted 1.0 s stance transition.

Label conversion (``torque_to_action``): the PD target that makes the simulator's joint drive
produce exactly the teacher's torque at the label instant,

    q_t = q + (tau_teacher - tau_ff + kd * qd) / kp,    a* = (q_t - q_default) / 0.5,

so ``kp (q_t - q) - kd qd + tau_ff == tau_teacher`` there; it is held for the 20 ms policy step
(zero-order hold). learned/README.md ("Teacher-student distillation") reports how far this 50 Hz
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
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pedibench.core.errors import PedibenchError

from .observations import obs_dim, observation_from_state

CLOSE_BOX_CONTROL_M = ((0.45, -0.45, -0.35), (0.75, -0.05, -0.15))  # experiments/close_range_tracking.toml
FAR_BOX_CONTROL_M = ((0.0, -1.35, -0.64), (2.2, 1.35, 0.66))  # experiments/far_range_tracking.toml
BENCHMARK_SEED = 0  # the seed the benchmark reports with: never used for data or selection here


@dataclass(frozen=True)
class DistillConfig:
    """One DAgger run. Durations in s (including the 1 s stance prelude), learning rate per Adam step."""

    rounds: int = 8
    episodes_per_round: int = 12
    far_fraction: float = 0.67  # share of episodes with a far-range target (the rest close range)
    close_duration_s: float = 6.0
    far_duration_s: float = 10.0
    beta_zero_round: int = 4  # beta = max(0, 1 - round / beta_zero_round): teacher-only in round 0
    seed: int = 1000  # data seeds: seed + round (targets, mixture); evaluation uses 7, 8
    hidden_dims: tuple[int, ...] = (256, 128, 128)
    epochs: int = 40
    batch_size: int = 512
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    # Teacher and contract settings (learned/README.md: the 50 Hz imitation needs both widened for high targets)
    teacher_foot_fade_m: float = 0.05  # mpc_wbc's reach QP (WbcConfig.foot_fade_m; 0.05 is its default)
    action_clip: float = 3.0  # the student's |a| limit, stored in its policy file (the PPO env's is 3)
    # False: the teacher runs at every physics step (400 Hz) and labels at the 50 Hz instants; True: it is
    # called only at the 50 Hz instants, so its clock, filters and integrators step with the held command
    teacher_at_policy_rate: bool = False
    # Label filters (learned/README.md, "Label filters and noise"): drop the labels of teacher calls whose
    # QP failed (answered by its safe hold) and of the last ``drop_before_fall_s`` s before a fall.
    # Dropped samples stay in data_NNN.npz (mask ``keep``) but are not fitted.
    drop_failed_qp: bool = False
    drop_before_fall_s: float = 0.0
    # DART: on the steps that execute the teacher's action, N(0, dart_noise_std^2) (action units, per
    # joint) is added to the executed action; the label stays the teacher's clean action
    dart_noise_std: float = 0.0

    def __post_init__(self):
        if self.seed == BENCHMARK_SEED:
            raise PedibenchError("distill: seed 0 is the benchmark's; pick a validation seed")
        if not (self.rounds >= 1 and self.episodes_per_round >= 1 and 0.0 <= self.far_fraction <= 1.0):
            raise PedibenchError(f"distill: invalid config {self}")
        if not (self.teacher_foot_fade_m > 0 and self.action_clip > 0):
            raise PedibenchError(f"distill: teacher_foot_fade_m and action_clip must be > 0 ({self})")
        if not (self.drop_before_fall_s >= 0 and self.dart_noise_std >= 0):
            raise PedibenchError(f"distill: drop_before_fall_s and dart_noise_std must be >= 0 ({self})")
        if self.beta_zero_round < 1:
            raise PedibenchError(f"distill: beta_zero_round must be >= 1, got {self.beta_zero_round}")

    def beta(self, round_idx: int) -> float:
        """Probability of executing the teacher's action at a step of round ``round_idx``."""
        return max(0.0, 1.0 - round_idx / self.beta_zero_round)


# ------------------------------------------------------------------ label conversion
def applied_torque_nm(cmd, joint_pos_rad, joint_vel_rad_s, kp, kd) -> np.ndarray:
    """(12,) joint torque the simulator's drive produces for ``JointCommand`` ``cmd`` at this state.

    Mirrors ``Simulator.apply``: PD ``kp (q_t - q) - kd qd`` when a position target is given (plus
    ``kd qd_t`` for a velocity target), plus the feed-forward torque.
    """
    q, qd = np.asarray(joint_pos_rad, float), np.asarray(joint_vel_rad_s, float)
    tau = np.zeros(len(q)) if cmd.torque_ff_nm is None else np.asarray(cmd.torque_ff_nm, float).copy()
    if cmd.joint_pos_target_rad is not None:
        tau += kp * (np.asarray(cmd.joint_pos_target_rad, float) - q) - kd * qd
        if cmd.joint_vel_target_rad_s is not None:
            tau += kd * np.asarray(cmd.joint_vel_target_rad_s, float)
    return tau


def torque_to_action(tau_nm, joint_pos_rad, joint_vel_rad_s, default_joint_pos_rad, torque_ff_nm, kp, kd, scale):
    """(12,) raw (unclipped) action whose PD target reproduces ``tau_nm`` at this state (module doc)."""
    q_t = (
        np.asarray(joint_pos_rad, float)
        + (np.asarray(tau_nm, float) - np.asarray(torque_ff_nm, float) + kd * np.asarray(joint_vel_rad_s, float)) / kp
    )
    return (q_t - np.asarray(default_joint_pos_rad, float)) / scale


# ------------------------------------------------------------------ student construction
def student_meta(robot, hidden_dims, provenance: dict, action_clip: float | None = None) -> dict:
    """Policy-file metadata of a student: the training env's contract (learned.env.EnvConfig),
    with the action clip ``action_clip`` if given."""
    from pedibench.control.stance import three_leg_stance
    from pedibench.control.stand import static_stance_torques

    from .env import EnvConfig
    from .policy import policy_meta

    env_cfg = EnvConfig()
    st = three_leg_stance(robot, env_cfg.stance_lift_m, env_cfg.stance_margin_m)
    ff = static_stance_torques(robot, st.q_pin, st.stance_legs)
    meta = policy_meta(env_cfg, robot, st.joint_pos_rad, ff, list(hidden_dims), provenance)
    if action_clip is not None:
        meta["action"]["clip"] = float(action_clip)
    return meta


def _torch_mlp(hidden_dims, n_in: int, n_out: int):
    import torch

    layers, d = [], n_in
    for h in hidden_dims:
        layers += [torch.nn.Linear(d, h), torch.nn.ELU()]
        d = h
    layers.append(torch.nn.Linear(d, n_out))
    return torch.nn.Sequential(*layers)


def fit_student(obs, labels, meta: dict, cfg: DistillConfig, seed: int, init=None):
    """(NumpyPolicy, per-epoch mean MSE list): the MLP fitted to ``labels`` (N, 12) on ``obs`` (N, 48).

    The normaliser is the data's mean/std (stored like rsl_rl's, applied as (x - mean) / (std + eps)).
    ``init``: a NumpyPolicy of the same shape to warm-start from (its normaliser is replaced).
    Deterministic for a given ``seed`` (1 torch thread).
    """
    import torch

    from .policy import NumpyPolicy

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(int(seed))
    torch.manual_seed(int(seed))
    obs = np.asarray(obs, np.float64)
    mean, std = obs.mean(0), obs.std(0)
    eps = float(meta.get("normalizer_eps", 1e-2))
    x = torch.as_tensor((obs - mean) / (std + eps), dtype=torch.float32)
    y = torch.as_tensor(np.asarray(labels), dtype=torch.float32)
    net = _torch_mlp(cfg.hidden_dims, x.shape[1], y.shape[1])
    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    if init is not None:
        if len(init.weights) != len(lin):
            raise PedibenchError(f"distill: warm start has {len(init.weights)} layers, the student {len(lin)}")
        with torch.no_grad():
            # the warm start saw the old normaliser: fold the change into the first layer so it
            # computes the same function of the raw observation
            W0, b0 = init.weights[0]
            s_old, s_new = init.obs_std + init.eps, std + eps
            W = W0 * (s_new / s_old)[None, :]
            b = b0 + W0 @ ((mean - init.obs_mean) / s_old)
            for k, m in enumerate(lin):
                Wk, bk = (W, b) if k == 0 else init.weights[k]
                m.weight.copy_(torch.as_tensor(Wk, dtype=torch.float32))
                m.bias.copy_(torch.as_tensor(bk, dtype=torch.float32))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    n = x.shape[0]
    losses = []
    for _ in range(cfg.epochs):
        perm = torch.randperm(n, generator=g)
        total = 0.0
        for i in range(0, n, cfg.batch_size):
            idx = perm[i : i + cfg.batch_size]
            loss = torch.mean((net(x[idx]) - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / n)
    weights = [(m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for m in lin]
    pol = NumpyPolicy(weights, mean, std, meta)
    return pol, losses


# ------------------------------------------------------------------ rollouts
@dataclass
class EpisodeData:
    obs: np.ndarray  # (K, 48)
    labels: np.ndarray  # (K, 12) clipped teacher actions
    label_qp_failed: np.ndarray  # (K,) bool: the teacher call that gave this label had a failed QP
    executed: np.ndarray  # (K, 12) the action executed at each step (teacher's + DART noise, or student's)
    fallen: bool
    final_error_m: float
    teacher_share: float  # share of steps that executed the teacher's action
    teacher_qp_failed: int  # teacher calls (400 Hz) whose QP failed (answered by its safe hold)
    teacher_error: str | None  # the teacher raised this: the episode ended there

    def keep_mask(self, drop_failed_qp: bool, drop_before_fall_steps: int) -> np.ndarray:
        """(K,) bool: the samples to fit (the label filters of ``DistillConfig``)."""
        keep = np.ones(len(self.obs), bool)
        if drop_failed_qp:
            keep &= ~self.label_qp_failed
        if self.fallen and drop_before_fall_steps > 0:
            keep[max(0, len(keep) - drop_before_fall_steps) :] = False
        return keep


class DaggerRollout:
    """Episodes in the core world: the student's 1 s stance prelude, then a teacher/student mixture."""

    def __init__(
        self,
        world=None,
        teacher_foot_fade_m: float = 0.05,
        action_clip: float = 3.0,
        teacher_at_policy_rate: bool = False,
    ):
        from pedibench.control.stance import stance_transition
        from pedibench.sim.world import Simulator, WorldConfig

        from .env import EnvConfig

        self.sim = Simulator(world or WorldConfig())
        self.robot = self.sim.robot
        env_cfg = EnvConfig()
        self.meta = student_meta(self.robot, (256, 128, 128), {}, action_clip)
        self.teacher_foot_fade_m = float(teacher_foot_fade_m)
        self.teacher_at_policy_rate = bool(teacher_at_policy_rate)
        self.default = np.asarray(self.meta["default_joint_pos_rad"], float)
        self.ff = np.asarray(self.meta["torque_ff_nm"], float)
        self.scale = float(self.meta["action"]["scale"])
        self.clip = float(self.meta["action"]["clip"])
        start = self.meta["start"]
        self.transition = stance_transition(
            self.robot, start["lift_m"], start["margin_m"], start["transition_shift_s"], start["transition_lift_s"]
        )
        self.kp, self.kd = self.sim.kp, self.sim.kd
        self.policy_dt_s = env_cfg.policy_dt_s

    def episode(
        self,
        target_control_m,
        duration_s: float,
        beta: float,
        student,
        rng,
        seed: int,
        noise_std: float = 0.0,
        noise_rng=None,
    ) -> EpisodeData:
        """One episode; ``student`` (obs -> action) may be None when ``beta == 1``.

        ``noise_std`` > 0 (DART): a teacher-driven step executes ``clip(label + N(0, noise_std^2))``,
        drawn from ``noise_rng``; the label (and the mixture draw from ``rng``) are unchanged.
        """
        from pedibench.baselines.mpc_wbc import MpcWbcConfig, MpcWbcController

        from pedibench.core.frames import ControlFrame
        from pedibench.core.state import JointCommand
        from pedibench.sim.world import steps_per_period

        sim, robot = self.sim, self.robot
        state = sim.reset(seed=seed)
        target_world = ControlFrame.lock(state).to_world(np.asarray(target_control_m, float))
        n_sub = steps_per_period(sim.cfg.physics_dt_s, self.policy_dt_s)
        n_pre = int(round(self.transition.duration_s / self.policy_dt_s))
        for k in range(n_pre):  # the learned controller's prelude, at its 50 Hz
            q, tau = self.transition.at(k * self.policy_dt_s)
            sim.apply(JointCommand(joint_pos_target_rad=q, torque_ff_nm=tau))
            sim.step(n_sub)
        base = MpcWbcConfig()
        reach = dataclasses.replace(base.wbc_reach, foot_fade_m=self.teacher_foot_fade_m)
        teacher = MpcWbcController(robot, dataclasses.replace(base, wbc_reach=reach))
        state = sim.state()
        teacher.reset(robot, state)
        target_teacher = teacher.frame.from_world(target_world)
        n_steps = int(round((duration_s - self.transition.duration_s) / self.policy_dt_s))
        obs_l, lab_l, fail_l, exe_l = [], [], [], []
        last = np.zeros(len(self.default))
        fallen, n_teacher, n_fail, teacher_error = False, 0, 0, None
        for _ in range(n_steps):
            state = sim.state()
            if sim.fallen():
                fallen = True
                break
            obs = observation_from_state(state, target_world, last, self.default)
            try:
                cmd = teacher.compute(state, target_teacher)
            except PedibenchError as exc:  # e.g. no stance plan on the feet where the student put them
                teacher_error = str(exc)
                break
            failed = bool((cmd.info or {}).get("qp_failed"))
            n_fail += int(failed)
            tau = applied_torque_nm(cmd, state.joint_pos_rad, state.joint_vel_rad_s, self.kp, self.kd)
            label = np.clip(
                torque_to_action(
                    tau, state.joint_pos_rad, state.joint_vel_rad_s, self.default, self.ff, self.kp, self.kd, self.scale
                ),
                -self.clip,
                self.clip,
            )
            obs_l.append(obs)
            lab_l.append(label)
            fail_l.append(failed)
            use_teacher = beta >= 1.0 or rng.random() < beta
            if use_teacher and noise_std > 0:
                a = np.clip(label + noise_rng.normal(0.0, noise_std, len(label)), -self.clip, self.clip)
            elif use_teacher:
                a = label
            else:
                a = np.clip(np.asarray(student(obs), float), -self.clip, self.clip)
            exe_l.append(a)
            n_teacher += int(use_teacher)
            last = a
            sim.apply(JointCommand(joint_pos_target_rad=self.default + self.scale * a, torque_ff_nm=self.ff))
            if self.teacher_at_policy_rate:
                sim.step(n_sub)
                continue
            sim.step(1)
            for _ in range(n_sub - 1):  # the teacher keeps its own 400 Hz clock on the true state
                try:
                    sub = teacher.compute(sim.state(), target_teacher)
                except PedibenchError as exc:
                    teacher_error = str(exc)
                    break
                n_fail += int(bool((sub.info or {}).get("qp_failed")))
                sim.step(1)
            if teacher_error is not None:  # the episode ends with the labels so far
                break
        state = sim.state()
        fallen = fallen or sim.fallen()
        err = float(np.linalg.norm(state.foot_pos_world[robot.spec.swing_index] - target_world))
        k = len(obs_l)
        return EpisodeData(
            np.array(obs_l).reshape(k, obs_dim(robot.spec.n_joints)),
            np.array(lab_l).reshape(k, len(self.default)),
            np.array(fail_l, bool).reshape(k),
            np.array(exe_l).reshape(k, len(self.default)),
            fallen,
            err,
            n_teacher / max(k, 1),
            n_fail,
            teacher_error,
        )


def round_targets(cfg: DistillConfig, round_idx: int) -> list[tuple[np.ndarray, float]]:
    """(target (3,) m control frame, duration s) of every episode of a round."""
    rng = np.random.default_rng([cfg.seed, round_idx, 0])
    n_far = int(round(cfg.far_fraction * cfg.episodes_per_round))
    out = []
    for i in range(cfg.episodes_per_round):
        far = i < n_far
        low, high = FAR_BOX_CONTROL_M if far else CLOSE_BOX_CONTROL_M
        out.append((rng.uniform(low, high), cfg.far_duration_s if far else cfg.close_duration_s))
    return out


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
PUSH_AXIS_X = "px"  # the validation file's +x push: the one whose displacement issue 12 bounds (0.1 m)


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
    """The selection rule (fixed before scoring, learned/README.md): far mean + close mean + 1 m x fall rate.

    The fall rate is over both experiments' episodes; an experiment with every episode fallen scores inf.
    """
    close, far = scores["close_range_tracking"], scores["far_range_tracking"]
    n = close["n"] + far["n"]
    falls = (close["fall_rate"] * close["n"] + far["fall_rate"] * far["n"]) / n
    if not (np.isfinite(close["mean_error_m"]) and np.isfinite(far["mean_error_m"])):
        return float("inf")
    return float(far["mean_error_m"] + close["mean_error_m"] + 1.0 * falls)


# Issue 12's targets: the scales of the segment-4 rule (``target_score``).
CLOSE_TARGET_M, FAR_TARGET_M, FALL_RATE_TARGET = 0.037, 0.08, 0.02


def target_score(scores: dict) -> float:
    """The segment-4 rule (fixed before scoring, learned/README.md): each figure in multiples of its issue-12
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


PUSH_DISPLACEMENT_TARGET_M = 0.1  # issue 12: <= 0.1 m of base displacement at 132 N along +x


def target_push_score(scores: dict) -> float:
    """The segment-5 rule (fixed before scoring, learned/README.md): ``target_score`` plus the validation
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
    "to the later round (learned/README.md)",
    "targets": "score = close mean / 0.037 m + far mean / 0.08 m + (close fall rate + far fall rate) / 0.02, "
    "flat scenario of far_range_tracking (40) and close_range_tracking (100), validation seeds 7 and 8; "
    "lowest wins, ties to the later iteration (learned/README.md, segment 4)",
    "targets_push": "score = close mean / 0.037 m + far mean / 0.08 m + (close + far + push fall rate) / 0.02 "
    "+ mean +x push displacement / 0.1 m; flat close_range_tracking (100), far_range_tracking (40) and "
    "learned/validation/push_132n.toml (32) per seed pair; a policy scored on several seed pairs gets the mean "
    "of its scores; lowest wins, ties to the later iteration (learned/README.md, segment 5)",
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
    c.add_argument(
        "--candidates-under", nargs="+", default=["distill/"], help="policy paths containing any of these"
    )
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
