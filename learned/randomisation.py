"""Domain randomisation of the training env: terrain roughness, ground friction, foot force, base pushes.

Each world of ``learned/env.py`` has its own MuJoCo model copy (``mujoco.rollout``
takes one model per world), so friction and the height field are set per world
in those copies. The draws use the env's generator, in the order the env calls
them; that order is part of what makes a seeded run and a resumed one bit-exact.

- terrain: each world's height field is the configured rough terrain times a
  roughness scale (``terrain_scale``, ramped by train.py), set at the world's reset;
- friction: ground friction uniform in ``friction_range``, drawn at reset;
- foot force: a constant force on the swing foot, uniform direction, magnitude
  uniform up to ``foot_force_max_n``, drawn at reset;
- pushes: every ``push_interval_s`` a random base twist (world frame) times ``push_scale``;
- base force (off unless ``base_force_max_n`` > 0; not in the paper): in a share ``base_force_share`` of the
  episodes a constant horizontal force on the base, uniform direction, magnitude uniform up to
  ``base_force_max_n``, from a step uniform in the first half of the episode to its end, drawn at reset
  (``base_disturbance``'s push: a constant force from t = 3 s on).
"""

from __future__ import annotations

import mujoco
import numpy as np

from pedibench.sim.world import ground_height_near, terrain_heights

from .env_config import EnvConfig
from .observations import quat_to_rotation_batch


class DomainRandomisation:
    """The randomised quantities of ``len(models)`` worlds and their draws.

    Args:
        cfg: the env's config (friction, foot force, push and terrain settings).
        models: one model per world; friction and height field are written into them.
        ground_geom: id of the ground geom; hfield_id: the terrain's height field, -1 on flat ground.
    """

    def __init__(
        self,
        cfg: EnvConfig,
        models: list[mujoco.MjModel],
        ground_geom: int,
        hfield_id: int,
        foot_probe_radius_m: float,
    ):
        self.cfg = cfg
        self.foot_probe_radius_m = foot_probe_radius_m  # the robot's (RobotSpec): spawn heights clear its feet
        self.models = models
        self.ground_geom = ground_geom
        self.hfield_id = hfield_id
        n = len(models)
        self.push_scale = 1.0  # multiplies the push size; train.py ramps it up (see README)
        self.terrain_scale = 1.0  # multiplies the terrain heights at each world's next reset; ramped likewise
        self.env_terrain_scale = np.ones(n)  # the scale each world's height field holds now
        self.foot_force_world = np.zeros((n, 3))
        self.base_force_world = np.zeros((n, 3))
        self.base_force_start_step = np.zeros(n, dtype=np.int64)

    # ------------------------------------------------------------------ terrain
    def set_terrain_scale(self, ids: np.ndarray, scales: np.ndarray | None = None) -> None:
        """Scale each world's height field to ``terrain_scale`` (or ``scales``) times the paper's roughness."""
        if self.hfield_id < 0:
            return
        h = terrain_heights(self.cfg.terrain).ravel()
        lo, hi = float(h.min()), float(h.max())
        hi = max(hi, lo + 1e-6)  # as build_world_spec: a zero-amplitude field would divide by zero
        for k, i in enumerate(ids):
            scale = self.terrain_scale if scales is None else float(scales[k])
            if self.env_terrain_scale[i] != scale:
                # build_world_spec's normalisation (geom at z = lo, data in [0, 1] spans hi - lo), so
                # scale 1 rewrites exactly the compiled data and a restored run matches bit for bit.
                data = (scale * h - lo) / (hi - lo)
                m = self.models[i]
                adr = m.hfield_adr[self.hfield_id]
                m.hfield_data[adr : adr + h.size] = data
                self.env_terrain_scale[i] = scale

    def ground_under_feet(self, data: mujoco.MjData, ids: np.ndarray, feet_xy: np.ndarray) -> np.ndarray:
        """(n, k) highest ground (m) near each (n, k, 2) foot point, on each world's own (scaled) terrain.

        ``data`` must have had ``mj_kinematics`` run once (it places the static ground geom for the rays).
        """
        if self.hfield_id < 0:
            return np.zeros(feet_xy.shape[:2])
        r = self.foot_probe_radius_m
        return np.array(
            [
                [ground_height_near(self.models[i], data, self.ground_geom, x, y, r) for x, y in xy]
                for i, xy in zip(ids, feet_xy, strict=True)
            ]
        )

    # ------------------------------------------------------------------ friction and foot force
    def draw_friction(self, rng: np.random.Generator, ids: np.ndarray) -> None:
        mu = rng.uniform(*self.cfg.friction_range, len(ids))
        for k, i in enumerate(ids):
            self.models[i].geom_friction[self.ground_geom, 0] = mu[k]

    def friction(self) -> np.ndarray:
        """(N,) each world's ground friction coefficient."""
        return np.array([m.geom_friction[self.ground_geom, 0] for m in self.models])

    def set_friction(self, mu: np.ndarray) -> None:
        for m, value in zip(self.models, mu, strict=True):
            m.geom_friction[self.ground_geom, 0] = value

    def draw_foot_force(self, rng: np.random.Generator, ids: np.ndarray) -> None:
        d = rng.normal(size=(len(ids), 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        self.foot_force_world[ids] = d * rng.uniform(0, self.cfg.foot_force_max_n, (len(ids), 1))

    def draw_base_force(self, rng: np.random.Generator, ids: np.ndarray, episode_steps: int) -> None:
        """Draws nothing when ``base_force_max_n`` is 0, so runs without it keep their random stream."""
        cfg = self.cfg
        if cfg.base_force_max_n <= 0:
            return
        n = len(ids)
        on = rng.uniform(size=n) < cfg.base_force_share
        heading = rng.uniform(-np.pi, np.pi, n)
        size = rng.uniform(0, cfg.base_force_max_n, n) * on
        self.base_force_world[ids] = np.c_[size * np.cos(heading), size * np.sin(heading), np.zeros(n)]
        self.base_force_start_step[ids] = rng.integers(0, episode_steps // 2, n)

    def base_force_now(self, episode_step: np.ndarray) -> np.ndarray:
        """(N, 3) N, the base force during the coming policy step (zero before its start step)."""
        return self.base_force_world * (episode_step >= self.base_force_start_step)[:, None]

    # ------------------------------------------------------------------ pushes
    def push(
        self,
        rng: np.random.Generator,
        state: np.ndarray,
        episode_step: np.ndarray,
        x_base_quat: slice,
        x_linvel_world: slice,
        x_angvel_base: slice,
    ) -> None:
        """The paper's pushes: every ``push_interval_s`` set a random base twist (world frame) in ``state``.

        ``state`` (N, nstate) is the physics state, its base quaternion, linear (world frame) and
        angular (base frame, as MuJoCo's free joint holds it) velocity at the given columns.
        """
        cfg = self.cfg
        every = int(round(cfg.push_interval_s / cfg.policy_dt_s))
        ids = np.flatnonzero((episode_step > 0) & (episode_step % every == 0))
        if len(ids) == 0 or self.push_scale == 0:  # a zero push would still reset the base twist
            return
        n = len(ids)
        lin = rng.uniform(-1, 1, (n, 3)) * cfg.push_max_lin_m_s * self.push_scale
        ang_w = rng.uniform(-1, 1, (n, 3)) * cfg.push_max_ang_rad_s * self.push_scale
        R = quat_to_rotation_batch(state[ids, x_base_quat])
        state[ids, x_linvel_world] = lin
        state[ids, x_angvel_base] = np.einsum("nji,nj->ni", R, ang_w)
