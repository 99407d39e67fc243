"""The command curriculum of the training env: command boxes, the level gate and start-box replay.

Foot-target commands are drawn uniformly from the current level's box, in the
episode's control frame (origin: base at reset, x: heading, z up); a fixed
share keeps coming from the level-0 box (replay, not in the paper). The mean
end-of-command error of the commands drawn at the current level decides when
the box grows (the paper's gate). ``learned/env.py`` turns the control-frame
commands into world targets and reports the finished commands' errors here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REPLAY_LEVEL = -1  # ``command_level`` of a command drawn from the level-0 box by replay


@dataclass(frozen=True)
class CommandBox:
    """Axis-aligned box (m) in the episode's control frame (origin: base at reset, x: heading, z up)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class CurriculumConfig:
    """Level 0 box, growth per level and the final box (control frame, m).

    Level 0 covers the lifted swing foot of the three-leg stance (control-frame
    z ~ -0.46) and the benchmark's close-range box (which, seen from the
    stance base, is shifted by the stance's base offset of ~(-0.035, 0.056) m). Each level grows the box
    by 0.2 m forward and 0.2 m to each side (the paper), and 0.1 m up, clipped
    to the final box (the paper's 2.2 x 3.0 x 1.3 m).
    """

    start: CommandBox = CommandBox((0.35, -0.52, -0.47), (0.80, -0.02, -0.12))
    grow_lo: tuple[float, float, float] = (-0.05, -0.2, 0.0)
    grow_hi: tuple[float, float, float] = (0.2, 0.2, 0.1)
    final: CommandBox = CommandBox((0.0, -1.5, -0.47), (2.2, 1.5, 0.83))
    advance_below_m: float = 0.06  # mean end-of-command error that moves one level up (paper)
    min_commands: int = 256  # finished commands averaged before a level decision
    start_box_share: float = 0.3  # share of commands always drawn from the level-0 box (not in the paper)
    # Range replay (not in the paper): a current-level command comes from the box of a level drawn
    # uniformly in 0..level, so every range keeps being trained as the box grows.
    range_replay: bool = False
    # With range replay, the share of the current-level commands that come from the current level's box
    # itself instead of a replayed level (not in the paper; segment 7's lever): uniform replay over 0..10
    # (with 30 % from the level-0 box) draws only ~6 % of all commands from the final box the benchmark's
    # far range samples. 0: off.
    current_box_share: float = 0.0

    def __post_init__(self):
        if not 0.0 <= self.current_box_share <= 1.0 or (self.current_box_share and not self.range_replay):
            raise ValueError(f"current_box_share {self.current_box_share}: a share in [0, 1], with range_replay")

    def box(self, level: int) -> CommandBox:
        lo = np.maximum(np.add(self.start.lo, np.multiply(level, self.grow_lo)), self.final.lo)
        hi = np.minimum(np.add(self.start.hi, np.multiply(level, self.grow_hi)), self.final.hi)
        return CommandBox(tuple(lo.tolist()), tuple(hi.tolist()))

    @property
    def max_level(self) -> int:
        lvl = 0
        while self.box(lvl) != self.box(lvl + 1):
            lvl += 1
        return lvl


class Curriculum:
    """The evolving curriculum of ``num_envs`` worlds: the level, each world's command level, the error buffer.

    ``command_level[i]``: the level world i's current command was drawn at, ``REPLAY_LEVEL`` for a
    replayed level-0 command. Only commands of the current level count toward the next one.
    """

    def __init__(self, cfg: CurriculumConfig, num_envs: int):
        self.cfg = cfg
        self.level = 0
        self.command_level = np.zeros(num_envs, dtype=np.int64)
        self.finished_errors: list[float] = []

    def sample(self, rng: np.random.Generator, ids: np.ndarray) -> np.ndarray:
        """(len(ids), 3) control-frame commands (m) for worlds ``ids``; records their levels."""
        c = self.cfg
        start = c.box(0)
        if c.range_replay:
            levels = rng.integers(0, self.level + 1, len(ids))
            if c.current_box_share > 0.0:  # no extra draw when off: older runs resume bit for bit
                levels[rng.random(len(ids)) < c.current_box_share] = self.level
            boxes = [c.box(lvl) for lvl in range(self.level + 1)]
            lo = np.array([b.lo for b in boxes])[levels]
            hi = np.array([b.hi for b in boxes])[levels]
        else:
            box = c.box(self.level)
            lo, hi = np.asarray(box.lo), np.asarray(box.hi)
        p_c = rng.uniform(lo, hi, (len(ids), 3))
        replay = rng.random(len(ids)) < c.start_box_share
        p_c[replay] = rng.uniform(start.lo, start.hi, (int(replay.sum()), 3))
        self.command_level[ids] = np.where(replay, REPLAY_LEVEL, self.level)
        return p_c

    def finish_commands(self, err_m: np.ndarray, finished: np.ndarray) -> None:
        """Keep the end errors (m) of the commands that just finished (bool mask) and were drawn at this level."""
        counted = finished & (self.command_level == self.level)
        self.finished_errors.extend(err_m[counted].tolist())

    def update(self, info: dict) -> None:
        """The level gate: after ``min_commands`` finished commands, one level up if their mean error is low.

        Writes ``info["level"]`` (the level before the decision) and, at a decision,
        ``info["command_end_err_m"]``.
        """
        c = self.cfg
        info["level"] = self.level
        if len(self.finished_errors) < c.min_commands:
            return
        mean_err = float(np.mean(self.finished_errors))
        self.finished_errors = []
        info["command_end_err_m"] = mean_err
        if mean_err < c.advance_below_m and self.level < c.max_level:
            self.level += 1
