"""``stand``: hold the nominal pose with PD and a static gravity feed-forward.

The feed-forward is computed once at the nominal pose: the minimum-norm
contact forces that carry the robot's weight on four feet, mapped to joint
torques. With it the PD only corrects deviations, so the pose holds within
millimetres instead of sagging by the weight over kp.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pedibench.core.errors import PedibenchError
from pedibench.core.frames import Frame
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import RobotModel


def static_stance_torques(robot: RobotModel, q_pin: np.ndarray, stance_feet: tuple[int, ...]) -> np.ndarray:
    """(n_joints,) joint torques that hold ``q_pin`` statically on the given feet (leg indices).

    Solves the base rows of ``g(q) = J_c^T f`` for minimum-norm foot forces f,
    then returns the joint rows ``g_j - J_j^T f`` in pedibench joint order. With no stance feet (a
    flight phase, a robot in the air) there are no foot forces: the joints' own gravity torques.
    """
    m = robot.pin_model
    data = m.createData()
    g = pin.computeGeneralizedGravity(m, data, q_pin)
    if not stance_feet:
        return robot.joints_from_pin_v(g)
    pin.computeJointJacobians(m, data, q_pin)
    pin.updateFramePlacements(m, data)
    J = np.vstack(
        [pin.getFrameJacobian(m, data, robot.foot_frame_ids[i], pin.LOCAL_WORLD_ALIGNED)[:3] for i in stance_feet]
    )
    f = np.linalg.lstsq(J[:, :6].T, g[:6], rcond=None)[0]
    tau = g - J.T @ f
    return robot.joints_from_pin_v(tau)


class StandController:
    name = "stand"
    target_frame = Frame.BASE
    control_dt_s: float | None = 0.02

    def __init__(self, robot: RobotModel):
        self._q_nominal = robot.nominal_joint_pos_rad.copy()
        self._tau_ff = static_stance_torques(robot, robot.nominal_pin_q(), tuple(range(robot.spec.n_legs)))
        self._cmd = JointCommand(joint_pos_target_rad=self._q_nominal, torque_ff_nm=self._tau_ff)

    def reset(self, robot: RobotModel, state: RobotState) -> None:
        pass

    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand:
        return self._cmd


def make_stand(robot: RobotModel, arg: str | None = None) -> StandController:
    """Factory; ``stand`` has no settings, so any (``stand:foo=1``) is refused rather than ignored."""
    if arg:
        raise PedibenchError(f"controller stand takes no settings, got {arg!r}")
    return StandController(robot)
