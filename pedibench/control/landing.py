"""Blind touchdown: put every foot on the ground before a controller plans its stance.

A robot spawned over rough ground lands with its nominal joint angles on feet
at different heights: it tilts, and on the paper's terrain (±8 cm on a 0.2 m
grid) one foot often hangs in the air. A controller that then plans its three-
leg stance from the nominal, flat footprint plans for ground that is not there.

``Landing`` is the first phase of every model-based controller here. It holds
the joints with PD plus the static gravity feed-forward of the measured
posture and, once the drop is over, extends each leg whose foot reports no
contact straight down (world z, by its 3x3 foot Jacobian) until it touches.
It ends when all feet are in contact and the base has come to rest, or after
``max_s``. Only the robot's own state is read (joint angles, base pose, foot
contact flags): no height map, as the paper's blind policy. ``feet_world``
then says where the ground actually is under each foot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pedibench.control.stand import static_stance_torques
from pedibench.core.errors import PedibenchError
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import RobotModel


@dataclass(frozen=True)
class LandingConfig:
    min_hold_s: float = 0.15  # drop and first impacts: no probing before this
    max_s: float = 1.5  # give up waiting; the controller plans with the feet as they are
    probe_speed_m_s: float = 0.2  # a foot without contact moves down this fast
    max_probe_m: float = 0.15  # at most this far below where it hung (> the terrain's 16 cm range)
    rest_speed_m_s: float = 0.03  # base speed below which the robot counts as at rest
    rest_s: float = 0.05  # ... for this long, with every foot in contact

    def __post_init__(self):
        if not (0 <= self.min_hold_s < self.max_s and self.probe_speed_m_s > 0 and self.max_probe_m >= 0):
            raise PedibenchError(f"invalid landing settings: {self}")


class Landing:
    """Hold, then probe down with feet that have no contact, until all feet stand (see module doc)."""

    def __init__(self, robot: RobotModel, cfg: LandingConfig | None = None):
        self.robot = robot
        self.cfg = cfg or LandingConfig()
        self._data = robot.pin_model.createData()
        spec = robot.spec
        self._leg_cols = [robot.pin_v_index[list(spec.leg_joint_indices(leg))] for leg in spec.legs]
        self._leg_joints = [list(spec.leg_joint_indices(leg)) for leg in spec.legs]

    def reset(self, state: RobotState, joint_pos_rad: np.ndarray | None = None) -> None:
        """Start at ``state`` holding ``joint_pos_rad`` (n_joints,) (default: the nominal pose)."""
        r = self.robot
        self.t0_s = state.time_s
        self.t_prev_s = state.time_s
        self.q_hold_rad = (r.nominal_joint_pos_rad if joint_pos_rad is None else np.asarray(joint_pos_rad)).copy()
        self.probed_m = np.zeros(len(r.spec.legs))
        self.rest_since_s: float | None = None
        self.done = False
        self.feet_world: np.ndarray | None = None  # (n_legs, 3) m where the feet stood at the end
        self.duration_s = 0.0

    def command(self, state: RobotState) -> JointCommand:
        """The command for ``state``; sets ``done`` (and ``feet_world``) when the robot stands."""
        cfg, r = self.cfg, self.robot
        t = state.time_s - self.t0_s
        dt = max(0.0, state.time_s - self.t_prev_s)
        self.t_prev_s = state.time_s
        contact = np.asarray(state.foot_contact, bool)
        q_pin = r.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
        if t >= cfg.min_hold_s and not contact.all():
            m, d = r.pin_model, self._data
            pin.computeJointJacobians(m, d, q_pin)
            pin.updateFramePlacements(m, d)
            for leg in np.nonzero(~contact)[0]:
                step = min(cfg.probe_speed_m_s * dt, cfg.max_probe_m - self.probed_m[leg])
                if step <= 0:
                    continue
                J = pin.getFrameJacobian(m, d, r.foot_frame_ids[leg], pin.LOCAL_WORLD_ALIGNED)[:3, self._leg_cols[leg]]
                self.q_hold_rad[self._leg_joints[leg]] += np.linalg.lstsq(J, [0.0, 0.0, -step], rcond=None)[0]
                self.probed_m[leg] += step
        speed = float(np.linalg.norm(state.base_linvel_world))
        if contact.all() and speed < cfg.rest_speed_m_s and t >= cfg.min_hold_s:
            if self.rest_since_s is None:
                self.rest_since_s = t
        else:
            self.rest_since_s = None
        if (self.rest_since_s is not None and t - self.rest_since_s >= cfg.rest_s) or t >= cfg.max_s:
            self.done = True
            self.feet_world = np.asarray(state.foot_pos_world, float).copy()
            self.duration_s = t
        feet_down = tuple(int(i) for i in np.nonzero(contact)[0]) or tuple(range(len(r.spec.legs)))
        if len(feet_down) < 2:
            feet_down = tuple(range(len(r.spec.legs)))  # mid-drop: hold the pose as if standing
        tau = static_stance_torques(r, q_pin, feet_down)
        return JointCommand(joint_pos_target_rad=self.q_hold_rad.copy(), torque_ff_nm=tau, info={"phase": "landing"})
