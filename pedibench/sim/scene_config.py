"""Task-scene definitions, without MuJoCo: each kind's parameters and their defaults, how a parameter
scales with the robot, and ``SceneConfig``, one episode's concrete scene (kind, object pose, frames).

The harness (scripts, scores) and the figures (success thresholds) read these; the MuJoCo builders and the
per-step object logic are ``scene_objects.py``, which re-exports these names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Per kind: every parameter with its default (SI units in the name), for ANYmal C. The [scene] table of an
# experiment may override any of them; nothing else. ``SceneConfig.p`` scales them to the robot by unit.
SCENE_PARAMS: dict[str, dict[str, float]] = {
    "button_press": {
        "height_m": 1.25,  # button centre above the ground (the paper's demo)
        "click_depth_m": 0.005,  # travel at which the button clicks
        "travel_m": 0.012,  # travel to the end stop
        "stiffness_n_m": 400.0,  # return spring
        "force_limit_n": 40.0,  # success: the peak robot-button/wall contact force stays below this
        # 1: the script aims the foot frame as for a shank pointing up at the button (a high button,
        # reached with the body pitched up); 0: as for a shank pointing forward at it (a low button)
        "shank_up": 0.0,
        "press_hold_s": 1.0,  # the script holds the press this long before drawing back
    },
    "door_push": {
        "handle_height_m": 0.28,  # handle pivot above the ground (within the foot's reach from above)
        "width_m": 0.7,
        "hinge_stiffness_nm_rad": 4.0,  # door closer spring
        "hinge_damping_nms_rad": 2.0,
        "handle_stiffness_nm_rad": 0.8,
        "latch_deg": 20.0,  # the latch releases when the handle passes this angle
        "open_deg": 30.0,  # success: door opened this far after the latch released
        "push_radius_m": 0.25,  # where the script presses the handle and pushes, from the hinge
    },
    "box_push": {
        "mass_kg": 2.6,  # the paper's box
        "side_m": 0.24,
        "height_m": 0.24,
        "friction": 0.4,  # box-ground sliding friction
        "out_of_path_m": 0.3,  # success: moved this far sideways, out of the robot's path (world -y)
    },
    "fridge_pull": {
        "width_m": 0.3,  # door width, hinge to free edge (a narrow door: wider ones swing into the robot)
        "thickness_m": 0.06,
        "hinge_stiffness_nm_rad": 2.0,
        "hinge_damping_nms_rad": 1.0,
        "seal_torque_nm": 2.0,  # the magnetic seal: a preloaded spring holds the closed door shut
        "friction": 0.8,  # foot-door sliding friction: all the foot can pull with
        "pull_height_m": 0.25,  # where the foot presses on the free edge's side face
        "open_deg": 30.0,  # success: door opened this far
    },
    "door_walk_through": {  # a push door in a wall, wide enough to walk through (the paper's task A)
        "handle_height_m": 0.28,
        "width_m": 0.9,  # ANYmal C is 0.53 m wide: it fits through the door once it is opened past ~70 deg
        "hinge_stiffness_nm_rad": 4.0,
        "hinge_damping_nms_rad": 2.0,
        "handle_stiffness_nm_rad": 0.8,
        "latch_deg": 20.0,
        "open_deg": 60.0,  # success: the door was opened this far ...
        "past_m": 0.5,  # ... and the base ends this far past the door plane
        "push_radius_m": 0.33,  # where the script presses the handle and pushes, from the hinge
        "hold_deg": 80.0,  # the script then pushes the door this far open and holds it there while walking
        "wall_m": 1.5,  # the wall on either side of the doorway (no way around it)
    },
    "backpack_transport": {
        "mass_kg": 2.0,  # the paper's backpack
        "backpack_side_m": 0.14,
        "box_inner_m": 0.44,  # container inner side
        "box_height_m": 0.2,  # rim height above the ground
        "carry_height_m": 0.25,  # the target: this far above the rim, over the container centre
    },
}
SCENE_KINDS = tuple(SCENE_PARAMS)
DOOR_KINDS = ("door_push", "door_walk_through")  # a latched door on a hinge, opened through its lever handle


def unit_scale(name: str, length_scale: float, mass_scale: float) -> float:
    """Factor that scales the parameter ``name`` (its unit is in the name) from ANYmal C to a robot
    ``length_scale`` times its size and ``mass_scale`` times its mass (time unscaled)."""
    L, M = length_scale, mass_scale
    if name.endswith("_n_m"):  # linear spring: force per length
        return M / L
    if name.endswith(("_nm", "_nm_rad", "_nms_rad")):  # torques, torsion springs and dampers
        return M * L
    if name.endswith("_m"):
        return L
    if name.endswith(("_kg", "_n")):
        return M
    return 1.0  # angles (_deg) and friction coefficients


@dataclass(frozen=True)
class SceneConfig:
    """One episode's scene: kind, object pose (world frame, m / rad), parameters (``SCENE_PARAMS``).

    ``length_scale`` / ``mass_scale`` (the robot's, ``RobotSpec``) scale the parameters (``p``) and the
    objects' fixed dimensions and masses; the pose is given already scaled."""

    kind: str
    x_m: float
    y_m: float
    yaw_rad: float = 0.0
    params: tuple[tuple[str, float], ...] = ()
    length_scale: float = 1.0
    mass_scale: float = 1.0

    def __post_init__(self):
        if self.kind not in SCENE_PARAMS:
            raise ValueError(f"scene kind {self.kind!r}; valid: {', '.join(SCENE_KINDS)}")
        unknown = {k for k, _ in self.params} - set(SCENE_PARAMS[self.kind])
        if unknown:
            raise ValueError(f"unknown {self.kind} parameter(s) {sorted(unknown)}")

    def p(self, name: str) -> float:
        """A parameter's value (the override, else the default), scaled to the robot by its unit."""
        v = dict(self.params).get(name, SCENE_PARAMS[self.kind][name])
        return v * unit_scale(name, self.length_scale, self.mass_scale)

    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_world(self, p_obj) -> np.ndarray:
        """(…, 3) points in the object frame -> world frame."""
        return np.asarray(p_obj, float) @ self.rotation().T + np.array([self.x_m, self.y_m, 0.0])

    def quat_wxyz(self) -> list[float]:
        return [math.cos(self.yaw_rad / 2), 0.0, 0.0, math.sin(self.yaw_rad / 2)]
