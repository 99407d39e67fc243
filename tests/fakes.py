"""Fake inputs shared by tests that drive controllers without a simulator."""

from dataclasses import replace

import numpy as np

from pedibench.core.state import RobotState


def standing_state(robot, **changes) -> RobotState:
    """The robot standing still in its nominal pose at the nominal base height; ``changes`` override fields."""
    s = RobotState(
        time_s=0.0,
        base_pos_world=np.array([0.0, 0.0, robot.nominal_base_height_m]),
        base_quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        base_linvel_world=np.zeros(3),
        base_angvel_base=np.zeros(3),
        joint_pos_rad=robot.nominal_joint_pos_rad.copy(),
        joint_vel_rad_s=np.zeros(12),
        joint_torque_nm=np.zeros(12),
        foot_pos_world=robot.foot_positions(robot.nominal_pin_q()),
        foot_contact=np.ones(4, bool),
    )
    return replace(s, **changes)
