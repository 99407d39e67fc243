"""The paper's three command frames.

- ``world``: inertial, used in training.
- ``control``: locked to the base position and heading when a controller
  starts (gravity-aligned: z up), the frame an operator gives targets in.
- ``base``: attached to the moving base; what a policy observes.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from pedibench.core.errors import UnknownNameError
from pedibench.core.state import RobotState


class Frame(enum.StrEnum):
    WORLD = "world"
    CONTROL = "control"
    BASE = "base"

    @classmethod
    def parse(cls, name: str) -> Frame:
        try:
            return cls(name)
        except ValueError:
            raise UnknownNameError("frame", name, [f.value for f in cls]) from None


def yaw_rotation(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class ControlFrame:
    """Pose of the control frame in the world: origin (3,) m and yaw rad."""

    origin_world: np.ndarray
    yaw_rad: float

    @classmethod
    def lock(cls, state: RobotState) -> ControlFrame:
        R = state.rotation_base_to_world
        return cls(np.array(state.base_pos_world, dtype=float), float(np.arctan2(R[1, 0], R[0, 0])))

    @property
    def rotation_control_to_world(self) -> np.ndarray:
        return yaw_rotation(self.yaw_rad)

    def to_world(self, p_control: np.ndarray) -> np.ndarray:
        return self.origin_world + self.rotation_control_to_world @ p_control

    def from_world(self, p_world: np.ndarray) -> np.ndarray:
        return self.rotation_control_to_world.T @ (p_world - self.origin_world)


def world_to_base(p_world: np.ndarray, state: RobotState) -> np.ndarray:
    """A world point (3,) m expressed in the current base frame."""
    return state.rotation_base_to_world.T @ (np.asarray(p_world) - state.base_pos_world)


def express(p_world: np.ndarray, frame: Frame, state: RobotState, control: ControlFrame) -> np.ndarray:
    """A world target expressed in the frame a controller declared."""
    if frame is Frame.WORLD:
        return np.asarray(p_world, dtype=float)
    if frame is Frame.CONTROL:
        return control.from_world(p_world)
    return world_to_base(p_world, state)
