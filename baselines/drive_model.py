"""The joints' passive torques as the whole-body controllers model them: viscous damping and Coulomb friction.

A torque-controlled joint loses ``d qd + f sign(qd)`` between the motor and the link. Inverse dynamics that
leaves it out commands too little torque wherever a joint moves, and an observer that reads the residual of
``M qdd + h - tau`` sees the lost torque as an external force (on the base, at the swing foot). A real robot's
controller carries the identified values of its drives; ``IDENTIFIED`` holds them per robot, and the
whole-body QP adds ``passive_torque_nm`` to its nonlinear effects (``wbc_problem.WholeBodyQP.drive``), so
the torque read-out, the torque-limit rows and the observer's residual all include it.

Which drive a controller assumes is its ``drive_model`` setting (``DRIVE_MODELS``):

- ``"auto"`` (the default): the identified values when the controller's state is an estimate
  (``core.state.is_estimate``: the robot as it is, with sensors and drives), ideal joints when it is exact.
  The benchmark's ``ideal`` profile stands for the exact simulator, exact state and ideal joints together;
- ``"identified"``: always the identified values; ``"off"``: always ideal joints (no compensation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pedibench.core.errors import OptionRangeError, UnknownNameError
from pedibench.core.state import RobotState, is_estimate
from pedibench.robots.model import RobotModel

DRIVE_MODELS = ("auto", "identified", "off")


@dataclass(frozen=True)
class JointDriveModel:
    """Per-joint passive torque ``d qd + f tanh(qd / v_f)`` (N m) at joint velocity ``qd`` (rad/s).

    The Coulomb term is smoothed over ``friction_smoothing_rad_s``: a sign of a noisy velocity near rest
    would chatter by 2 f at the control rate, and at rest the friction holds the joint anyway.
    """

    damping_nm_s_per_rad: float = 0.0
    friction_nm: float = 0.0
    friction_smoothing_rad_s: float = 0.05

    def __post_init__(self):
        for name in ("damping_nm_s_per_rad", "friction_nm", "friction_smoothing_rad_s"):
            v = getattr(self, name)
            smoothing = name == "friction_smoothing_rad_s"
            if not np.isfinite(v) or v < 0 or (smoothing and v == 0):
                raise OptionRangeError(f"joint drive {name}", v, "finite and > 0" if smoothing else "finite and >= 0")

    @property
    def is_ideal(self) -> bool:
        return self.damping_nm_s_per_rad == 0.0 and self.friction_nm == 0.0

    def passive_torque_nm(self, joint_vel_rad_s: np.ndarray) -> np.ndarray:
        """(n,) N m that the joints lose at velocities (n,) rad/s (opposing the motion)."""
        qd = np.asarray(joint_vel_rad_s, float)
        return self.damping_nm_s_per_rad * qd + self.friction_nm * np.tanh(qd / self.friction_smoothing_rad_s)


# Identified drive parameters per robot (``RobotSpec.name``). ANYmal C: the joint damping and friction of the
# MuJoCo Menagerie model anybotics_anymal_c (a tuned model, the values the `realistic` profile's drives
# have; docs/realism.md). A robot without an entry is modelled with ideal joints.
IDENTIFIED: dict[str, JointDriveModel] = {
    "anymal_c": JointDriveModel(damping_nm_s_per_rad=1.0, friction_nm=0.1),
}


def identified_drive(robot: RobotModel) -> JointDriveModel | None:
    """The identified drive of ``robot``, None where none is known (ideal joints)."""
    drive = IDENTIFIED.get(robot.spec.name)
    return None if drive is None or drive.is_ideal else drive


def check_drive_model(setting: str, controller: str) -> None:
    """Raise ``UnknownNameError`` unless ``setting`` is one of ``DRIVE_MODELS``."""
    if setting not in DRIVE_MODELS:
        raise UnknownNameError(f"{controller} drive_model", setting, list(DRIVE_MODELS))


def drive_for(setting: str, robot: RobotModel, state: RobotState) -> JointDriveModel | None:
    """The drive a controller with ``drive_model=setting`` assumes for an episode that starts at ``state``
    (None: ideal joints). ``"auto"``: identified on an estimated state, ideal on an exact one.

    The setting is a ``WbcConfig``'s, checked when the config was built (``wbc_config.check_ranges``); one that
    bypassed that would read as "identified" here, so ``check_drive_model`` refuses it with the same error."""
    check_drive_model(setting, "wbc_qp")
    if setting == "off" or (setting == "auto" and not is_estimate(state)):
        return None
    return identified_drive(robot)
