"""What a controller sees (``RobotState``) and what it returns (``JointCommand``).

Joint vectors are (n_joints,) in ``RobotSpec.joint_names`` order (leg-major, legs
in ``RobotSpec.legs`` order). Quaternions are w, x, y, z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def quat_to_rotation(quat_wxyz: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat_wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True)
class RobotState:
    """Ground-truth robot state at one instant.

    Attributes:
        time_s: simulation time.
        base_pos_world: (3,) m.
        base_quat_wxyz: (4,) orientation, base to world.
        base_linvel_world: (3,) m/s.
        base_angvel_base: (3,) rad/s, base frame (what an IMU measures).
        joint_pos_rad, joint_vel_rad_s, joint_torque_nm: (n_joints,).
        foot_pos_world: (n_legs, 3) m, foot frames in leg order.
        foot_contact: (n_legs,) bool, foot touches the ground.
    """

    time_s: float
    base_pos_world: np.ndarray
    base_quat_wxyz: np.ndarray
    base_linvel_world: np.ndarray
    base_angvel_base: np.ndarray
    joint_pos_rad: np.ndarray
    joint_vel_rad_s: np.ndarray
    joint_torque_nm: np.ndarray
    foot_pos_world: np.ndarray
    foot_contact: np.ndarray
    base_rotation: np.ndarray | None = None  # (3, 3) cache of the quaternion's matrix, if the source has it

    @property
    def rotation_base_to_world(self) -> np.ndarray:
        """(3, 3) base-to-world rotation."""
        return self.base_rotation if self.base_rotation is not None else quat_to_rotation(self.base_quat_wxyz)

    @property
    def base_linvel_base(self) -> np.ndarray:
        return self.rotation_base_to_world.T @ self.base_linvel_world

    @property
    def projected_gravity_base(self) -> np.ndarray:
        """(3,) unit gravity direction in the base frame ((0, 0, -1) when level)."""
        return self.rotation_base_to_world.T @ np.array([0.0, 0.0, -1.0])

    def foot_pos_base(self) -> np.ndarray:
        """(n_legs, 3) m, feet in the base frame."""
        return (self.foot_pos_world - self.base_pos_world) @ self.rotation_base_to_world


@dataclass(frozen=True)
class EstimatedState(RobotState):
    """A ``RobotState`` an estimator built from measurements (not the simulator's truth): a controller
    that differentiates it may want to know (``is_estimate``). Defined here, beside ``RobotState``, so that a
    controller can ask without importing the fidelity layer that builds it."""


def is_estimate(state: RobotState) -> bool:
    """Whether ``state`` is an estimate from measurements (a non-ideal profile) rather than exact."""
    return isinstance(state, EstimatedState)


@dataclass(frozen=True)
class JointCommand:
    """A controller's output; any field may be None.

    The simulator applies, per joint and at every physics step,
    ``tau = kp (q_target - q) + kd (qd_target - qd) + tau_ff``, clipped to the
    effort limit. With ``joint_pos_target_rad`` None the PD is off and only
    ``torque_ff_nm`` acts (a torque controller).
    """

    joint_pos_target_rad: np.ndarray | None = None
    joint_vel_target_rad_s: np.ndarray | None = None
    torque_ff_nm: np.ndarray | None = None
    info: dict | None = None  # per-call diagnostics (e.g. {"unreachable": True, "qp_failed": True})
