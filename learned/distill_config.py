"""A DAgger run's settings (``DistillConfig``) and the benchmark boxes and seed the distillation uses."""

from __future__ import annotations

from dataclasses import dataclass

from pedibench.core.errors import PedibenchError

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
    # Teacher and contract settings (lab/README.md: the 50 Hz imitation needs both widened for high targets)
    teacher_foot_fade_m: float = 0.05  # mpc_wbc's reach QP (WbcConfig.foot_fade_m; 0.05 is its default)
    action_clip: float = 3.0  # the student's |a| limit, stored in its policy file (the PPO env's is 3)
    # False: the teacher runs at every physics step (400 Hz) and labels at the 50 Hz instants; True: it is
    # called only at the 50 Hz instants, so its clock, filters and integrators step with the held command
    teacher_at_policy_rate: bool = False
    # Label filters (lab/README.md, "Label filters and noise"): drop the labels of teacher calls whose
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
