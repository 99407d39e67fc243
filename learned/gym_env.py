"""The paper's pedipulation MDP as Gymnasium environments (the ``[gym]`` extra).

Both classes wrap ``learned/env.py``'s ``PedipulationEnv``, the batched MuJoCo
env the shipped policy was trained in: the same model, resets, pushes, foot
forces, curriculum, observations (``learned/observations.py``) and rewards
(``learned/rewards.py``) run underneath, nothing is re-implemented here.

- ``PedipulationGymEnv``: one world, ``gymnasium.Env``.
- ``PedipulationVectorEnv``: N worlds stepped in one ``mujoco.rollout`` call,
  ``gymnasium.vector.VectorEnv`` with ``AutoresetMode.SAME_STEP`` (a world whose
  episode ends starts its next one in the same ``step``; the last observation of
  the old episode is in ``info["final_obs"]``, masked by ``info["_final_obs"]``).

Spaces: observation ``Box(-inf, inf, (n_obs,), float32)`` in the order of
docs/policy_contract.md; action ``Box(-3, 3, (n_joints,), float32)``, joint position
offsets from the three-leg stance, ``q_target = stance + 0.5 * a`` (the env's
``action_scale`` and ``action_clip``). Reward: the paper's weighted terms times
dt. ``terminated``: base on the ground, tilted past 60 degrees or a non-finite
state; ``truncated``: the 12 s episode is over.

Registration is explicit (Gymnasium 1.x has no plugin entry-point group any more,
and DESIGN.md asks for no import side effects)::

    import gymnasium
    from pedibench.learned.gym_env import register_envs
    register_envs()
    env = gymnasium.make("pedibench/Pedipulation-v0", robot="anymal_c")
    envs = gymnasium.make_vec("pedibench/Pedipulation-v0", num_envs=64, vectorization_mode="vector_entry_point")

Keyword arguments: ``robot`` (a pedibench robot name), ``config`` (an
``EnvConfig``) and any ``EnvConfig`` field by name (e.g. ``obs_noise=False``).
``policy_metadata()`` returns the contract's metadata for a policy trained here,
so that it comes back to the benchmark as ``onnx:PATH`` (examples/gym_outside_policy_onnx.py).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from pedibench.core.errors import PedibenchError
from pedibench.robots.model import load_robot
from pedibench.robots.spec import DEFAULT_ROBOT

from .env import EnvConfig, PedipulationEnv
from .observations import obs_dim
from .policy import policy_meta

ENV_ID = "pedibench/Pedipulation-v0"
_FIELDS = {f.name for f in dataclasses.fields(EnvConfig)}


def _config(config: EnvConfig | None, num_envs: int, overrides: dict[str, Any]) -> EnvConfig:
    bad = sorted(set(overrides) - _FIELDS)
    if bad or "num_envs" in overrides:
        raise PedibenchError(
            f"{ENV_ID}: unknown option(s) {bad or ['num_envs']} (num_envs is the vector env's argument); "
            f"valid: robot, config, {', '.join(sorted(_FIELDS - {'num_envs'}))}"
        )
    return dataclasses.replace(config or EnvConfig(), num_envs=num_envs, **overrides)


def _spaces(cfg: EnvConfig, n_act: int) -> tuple[spaces.Box, spaces.Box]:
    obs = spaces.Box(-np.inf, np.inf, (obs_dim(n_act),), np.float32)
    act = spaces.Box(-cfg.action_clip, cfg.action_clip, (n_act,), np.float32)
    return obs, act


def _final_observations(env: PedipulationEnv, ids: np.ndarray, target_before: np.ndarray, action, rng) -> np.ndarray:
    """Observations (len(ids), n_obs) of the worlds ``ids`` as their episodes ended, before ``step`` reset them.

    ``step`` resets a finished world before it returns; its last physics state is still in
    ``state_out[:, -1]``, its target was the one before the step (a finished world draws no new
    command) and its last action the clipped ``action``. The env's own observation function is
    evaluated on those, with the observation noise drawn from ``rng`` (not the env's generator,
    so every trajectory stays the one ``PedipulationEnv`` produces).
    """
    saved = env.state, env.target_world, env.last_action, env.rng
    try:
        env.state = env.state_out[:, -1].copy()
        env.target_world = target_before
        env.last_action = np.clip(np.asarray(action, float), -env.cfg.action_clip, env.cfg.action_clip)
        env.rng = rng
        return env.observe()[ids]
    finally:
        env.state, env.target_world, env.last_action, env.rng = saved


def _final_obs_rng(seed: int | None) -> np.random.Generator:
    """The noise generator of ``final_obs``: seeded from the reset seed, drawing nothing from the env's own."""
    return np.random.default_rng(None if seed is None else (seed, 0x6F627331))


class _Metadata:
    """``policy_metadata`` shared by both classes."""

    inner: PedipulationEnv

    def policy_metadata(self, hidden_dims: tuple[int, ...] = (), provenance: dict | None = None) -> dict:
        """docs/policy_contract.md's metadata for a policy trained in this env (JSON types).

        Write it into the ONNX model (``metadata_props['pedibench_policy']``) or next to it as
        ``PATH.json``; then ``pedibench run EXPERIMENT -c onnx:PATH`` runs the policy in the benchmark.
        """
        e = self.inner
        return policy_meta(
            e.cfg, e.robot, e.default_joint_pos, e.torque_ff, hidden_dims, provenance or {"trained_in": ENV_ID}
        )


class PedipulationGymEnv(_Metadata, gymnasium.Env):
    """One pedipulation world (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, robot: str = DEFAULT_ROBOT, config: EnvConfig | None = None, **overrides: Any):
        overrides.setdefault("nthread", 1)  # one world: no thread pool to share it over
        cfg = _config(config, 1, overrides)
        # No episodes yet: gymnasium's reset() draws them, with its own generator.
        self.inner = PedipulationEnv(cfg, robot=load_robot(robot), reset_now=False)
        self.observation_space, self.action_space = _spaces(cfg, self.inner.num_actions)
        self._autoreset_done = False  # the inner env already began the next episode
        self._final_rng = np.random.default_rng(0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise PedibenchError(f"{ENV_ID}: reset takes no options, got {sorted(options)}")
        if self.inner.rng is not self.np_random:
            # The env's randomness is gymnasium's generator (seeded by reset(seed=...)).
            self.inner.rng = self.np_random
            self._final_rng = _final_obs_rng(seed)
            self._autoreset_done = False
        if seed is not None or not self._autoreset_done:
            self.inner.reset()
        self._autoreset_done = False
        return self.inner.obs[0].astype(np.float32), {}

    def step(self, action):
        e = self.inner
        a = np.asarray(action, float).reshape(1, -1)
        target_before = e.target_world.copy()
        obs, reward, terminated, truncated, info = e.step(a)
        te, tr = bool(terminated[0]), bool(truncated[0])
        if te or tr:
            obs = _final_observations(e, np.array([0]), target_before, a, self._final_rng)
            self._autoreset_done = True
        out_info = {
            "err_m": float(info["err_m"][0]),
            "level": int(info["level"]),
            "terms": {k: float(v[0]) for k, v in info["terms"].items()},
        }
        return obs[0].astype(np.float32), float(reward[0]), te, tr, out_info

    def close(self):
        self.inner.close()


class PedipulationVectorEnv(_Metadata, VectorEnv):
    """``num_envs`` pedipulation worlds in one batched MuJoCo rollout (see the module docstring)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self, num_envs: int = 16, robot: str = DEFAULT_ROBOT, config: EnvConfig | None = None, **overrides: Any
    ):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise PedibenchError(f"{ENV_ID}: num_envs {num_envs!r} must be an integer >= 1")
        overrides.pop("render_mode", None)
        cfg = _config(config, num_envs, overrides)
        # No episodes yet: gymnasium's reset() draws them, with its own generator.
        self.inner = PedipulationEnv(cfg, robot=load_robot(robot), reset_now=False)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(cfg, self.inner.num_actions)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self._final_rng = np.random.default_rng(0)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options:
            raise PedibenchError(f"{ENV_ID}: reset takes no options, got {sorted(options)}")
        if self.inner.rng is not self.np_random:
            self.inner.rng = self.np_random
            self._final_rng = _final_obs_rng(seed)
        obs = self.inner.reset()
        return obs.astype(np.float32), {}

    def step(self, actions):
        e = self.inner
        a = np.asarray(actions, float).reshape(self.num_envs, -1)
        target_before = e.target_world.copy()
        obs, reward, terminated, truncated, info = e.step(a)
        done = np.flatnonzero(terminated | truncated)
        infos: dict[str, Any] = {"err_m": info["err_m"].copy(), "level": np.full(self.num_envs, info["level"])}
        if len(done):
            final = np.zeros((self.num_envs, self.inner.num_obs), np.float32)
            final[done] = _final_observations(e, done, target_before, a, self._final_rng)
            mask = np.zeros(self.num_envs, bool)
            mask[done] = True
            infos["final_obs"], infos["_final_obs"] = final, mask
        return obs.astype(np.float32), reward.copy(), terminated.copy(), truncated.copy(), infos

    def close_extras(self, **kwargs: Any) -> None:
        self.inner.close()


def register_envs() -> None:
    """Register ``pedibench/Pedipulation-v0`` (single and vector entry points) with gymnasium; idempotent."""
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point=f"{__name__}:PedipulationGymEnv",
        vector_entry_point=f"{__name__}:PedipulationVectorEnv",
        disable_env_checker=False,
    )
