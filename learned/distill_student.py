"""The student side of the distillation: the teacher's torques converted to policy actions (labels), the
student's policy-file metadata and its MLP fit (torch)."""

from __future__ import annotations

import numpy as np

from pedibench.core.errors import PedibenchError

from .distill_config import DistillConfig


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
