"""The training env's settings (``EnvConfig``) and the checks that a snapshot fits them.

Kept apart from ``env.py`` so that the env's parts (``randomisation``, ``curriculum``) and the tools that only
read a config (policy metadata, distillation) import the settings without the env.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field

import mujoco

from pedibench.core.errors import PedibenchError
from pedibench.sim.world import TerrainConfig

from .curriculum import CurriculumConfig
from .rewards import REWARD_WEIGHTS


@dataclass(frozen=True)
class EnvConfig:
    """Training env settings; times in s, forces in N, angles in rad."""

    num_envs: int = 512
    physics_dt_s: float = 0.005
    decimation: int = 4
    episode_s: float = 12.0
    command_resample_s: float = 6.0
    push_interval_s: float = 3.0
    push_max_lin_m_s: float = 0.6
    push_max_ang_rad_s: float = 0.6
    foot_force_max_n: float = 12.0
    # constant horizontal base force (randomisation.draw_base_force); 0: none (the paper has none)
    base_force_max_n: float = 0.0
    base_force_share: float = 0.5
    # speed (m/s) that earns the full approach term (rewards.base_approach / hip_approach; segment 5: 0.25)
    approach_speed_m_s: float = 0.5
    friction_range: tuple[float, float] = (0.4, 1.25)
    # 14 m: a robot spawned 3 m off-centre still has ground under every target of the final box
    # (2.2 m ahead, 1.5 m aside) plus 1 m; the height field is the only ground there is.
    terrain: TerrainConfig = field(default_factory=lambda: TerrainConfig(kind="rough", size_m=14.0, seed=0))
    spawn_half_extent_m: float = 3.0  # base spawn xy uniform in +-this
    stance_lift_m: float = 0.08
    stance_margin_m: float = 0.06
    init_joint_noise_rad: float = 0.03
    action_scale: float = 0.5
    action_clip: float = 3.0
    obs_noise: bool = True
    stance_feedforward: bool = True
    max_tilt_cos: float = 0.5  # terminate when the base z axis is more than 60 deg from vertical
    nthread: int = 2
    cone: int = int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
    impratio: float = 1.0
    solver_iterations: int = 10
    noslip_iterations: int = 3
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    reward_weights: tuple[tuple[str, float], ...] = tuple(REWARD_WEIGHTS.items())

    @property
    def policy_dt_s(self) -> float:
        return self.physics_dt_s * self.decimation

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_s / self.policy_dt_s))


def with_defaults(snap_config: dict) -> dict:
    """A snapshot's config with every field it lacks (top level, or one level down in a nested config such
    as ``curriculum``) set to EnvConfig's default: a field added after the snapshot was written keeps the
    old behaviour by its default, so older checkpoints still resume exactly."""
    defaults = json.loads(json.dumps(dataclasses.asdict(EnvConfig()), default=str))
    out = {**defaults, **snap_config}
    for k, v in defaults.items():
        if isinstance(v, dict) and isinstance(out[k], dict):
            out[k] = {**v, **out[k]}
    return out


class EnvSnapshotError(PedibenchError, ValueError):
    """An env snapshot (e.g. a checkpoint's) that does not fit this env; ``reasons`` lists why."""

    def __init__(self, reasons: list[str]):
        self.reasons = list(reasons)
        super().__init__("env snapshot does not fit this env: " + "; ".join(self.reasons))


# Penalties that exploration noise drives up; train.py ramps their weight from 10 % to 100 %.
SMOOTHNESS_TERMS = ("joint_vel", "joint_acc", "torque", "action_rate")
