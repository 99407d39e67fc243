"""``pedibench bench`` figures for the learned policy.

- ``train_env_steps_per_s``: policy steps/s of the full training env (observations, rewards,
  resets, pushes, curriculum) under random actions.
- ``raw_rollout_steps_per_s``: policy steps/s (``decimation`` physics steps each) of a bare
  ``Rollout.rollout`` over the same models, data and thread pool, measured in the same run.
- ``train_env_vs_raw_ratio``: their ratio (goal >= 0.6).
- ``learned_inference_us_median``: median wall time of one ``learned`` controller
  ``compute`` call (observation + numpy MLP), microseconds.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np


def bench(quick: bool = True) -> dict[str, float]:
    from .env import EnvConfig, PedipulationEnv

    n_envs, n_steps, rounds = (128, 10, 3) if quick else (512, 25, 5)
    env = PedipulationEnv(EnvConfig(num_envs=n_envs), seed=0)
    rng = np.random.default_rng(0)
    env.step(rng.normal(0.0, 0.3, (n_envs, env.num_actions)))  # warm-up
    # Interleaved rounds, best of each: robust to other processes sharing the cores.
    t_env, t_raw = np.inf, np.inf
    for _ in range(rounds):
        actions = rng.normal(0.0, 0.3, (n_steps, n_envs, env.num_actions))
        t0 = time.perf_counter()
        for k in range(n_steps):
            env.step(actions[k])
        t_env = min(t_env, time.perf_counter() - t0)
        state0 = env.state.copy()
        t0 = time.perf_counter()
        for _ in range(n_steps):
            env.pool.rollout_.rollout(
                env.models,
                env.datas,
                env.cfg.decimation,
                env.control_spec,
                state0,
                None,
                env.control,
                env.state_out,
                env.sens_out,
                None,
            )
        t_raw = min(t_raw, time.perf_counter() - t0)
    env.close()
    out = {
        "train_env_steps_per_s": n_envs * n_steps / t_env,
        "raw_rollout_steps_per_s": n_envs * n_steps / t_raw,
    }
    out["train_env_vs_raw_ratio"] = out["train_env_steps_per_s"] / out["raw_rollout_steps_per_s"]
    out["learned_inference_us_median"] = _inference_us(200 if quick else 2000)
    return out


def _inference_us(n_calls: int) -> float:
    from pedibench.control.protocol import make_controller
    from pedibench.sim.world import Simulator, WorldConfig

    sim = Simulator(WorldConfig())
    s = sim.reset()
    ctrl = make_controller("learned", sim.robot)
    ctrl.reset(sim.robot, s)
    # Past the scripted stance prelude, so that every call runs the network.
    later = dataclasses.replace(s, time_s=s.time_s + 5.0)
    target = s.foot_pos_world[1] + np.array([0.1, 0.0, 0.1])
    times = []
    for _ in range(n_calls):
        t0 = time.perf_counter()
        ctrl.compute(later, target)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)
