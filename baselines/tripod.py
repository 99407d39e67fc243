"""Walking on three legs for ``mpc_wbc``: the footprint, the lifted foot's reference, and when to do it.

While ``mpc_wbc`` walks on three legs (``baselines/gait.py``'s ``walk3`` or ``hop3`` schedule, the
pedipulating foot lifted), the foot is a task of the whole-body QP in the world frame:

- ``three_leg_footprint``: the nominal foot offsets of the three stance legs moved so that their
  triangle's incentre lies under the CoM, as after ``wbc_qp``'s CoM shift. The gait's Raibert
  footholds place the stance feet around the base path with these offsets, so the CoM walks over
  the middle of its support instead of over the edge the lifted foot left.
- ``FootReference``: the goal (the target clamped to what the leg reaches from where the base is,
  ``wbc_qp``'s own clamp) filtered to what the leg can follow: a critically damped second-order
  filter (``omega_rad_s``) with its velocity and acceleration limited. A target that jumps or runs
  away from the walking robot gives a reference that the foot task can track.
- ``LevelLegReach``: that goal kept where the leg reaches it within its joint limits with the trunk
  level. Beyond them (a target high and far outward: the hip's abduction at its end stop) the foot
  task got the rest of the way by rolling the trunk toward the foot, and the rolled trunk reached
  farther still: a hold on three legs rolled 14 degrees in 0.7 s and fell (``teleop_tracking``).
- ``walk_on_three_legs``: the mode rule (``MpcWbcConfig.three_legs``); ``weigh_first`` and
  ``walk_on_three_legs_after_weighing``: a far target given while a reach is starting, before the
  foot is up, waits for the lift to tell whether the foot carries a load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pedibench.baselines.gait import SwingRef
from pedibench.baselines.leg_ik import LegChain

from pedibench.core.errors import UnknownNameError
from pedibench.robots.model import RobotModel

# MpcWbcConfig.three_legs: "off" (four-legged stop-walk-reach only), "auto" (walk on three legs when
# the foot is already up or carries a load; a standing start walks on four), "always" (a standing
# start lifts the foot first, then walks on three)
THREE_LEG_POLICIES = ("off", "auto", "always")


def three_leg_footprint(nominal_feet_xy: np.ndarray, com_shift_xy: np.ndarray) -> np.ndarray:
    """(n_legs, 2) foot offsets from the base (heading frame) for walking on three legs.

    ``nominal_feet_xy``: the four-legged nominal offsets; ``com_shift_xy``: how far the base moves
    from the four-legged stance to put the CoM over the three-leg triangle's incentre (``wbc_qp``'s
    shift). Relative to the shifted base the feet stand that much the other way.
    """
    return np.asarray(nominal_feet_xy, float) - np.asarray(com_shift_xy, float)[None, :]


@dataclass(frozen=True)
class FootFilterConfig:
    """Bandwidth (rad/s) and limits (m/s, m/s^2) of the lifted foot's reference."""

    omega_rad_s: float = 6.0  # wbc_qp's swing reference bandwidth
    v_max_m_s: float = 1.0
    a_max_m_s2: float = 6.0

    def __post_init__(self):
        if min(self.omega_rad_s, self.v_max_m_s, self.a_max_m_s2) <= 0:
            raise ValueError(f"foot filter {self}: every value must be > 0")


class FootReference:
    """World-frame reference of the lifted foot: a limited critically damped filter toward its goal."""

    def __init__(self, cfg: FootFilterConfig):
        self.cfg = cfg
        self.pos = np.zeros(3)
        self.vel = np.zeros(3)

    def reset(self, pos_world: np.ndarray, vel_world: np.ndarray | None = None) -> None:
        self.pos = np.array(pos_world, float)
        self.vel = np.zeros(3) if vel_world is None else np.array(vel_world, float)

    def update(self, goal_world: np.ndarray, dt_s: float, goal_vel_world: np.ndarray | None = None) -> SwingRef:
        """Advance by ``dt_s`` toward ``goal_world`` (3,) moving at ``goal_vel_world`` (3,) m/s (None: still);
        returns position, velocity, acceleration."""
        c = self.cfg
        w = c.omega_rad_s
        dv = -self.vel if goal_vel_world is None else np.asarray(goal_vel_world, float) - self.vel
        acc = w * w * (np.asarray(goal_world, float) - self.pos) + 2.0 * w * dv
        n = float(np.linalg.norm(acc))
        if n > c.a_max_m_s2:
            acc *= c.a_max_m_s2 / n
        vel = self.vel + dt_s * acc
        n = float(np.linalg.norm(vel))
        if n > c.v_max_m_s:
            vel *= c.v_max_m_s / n
            acc = (vel - self.vel) / dt_s if dt_s > 0 else acc
        self.pos = self.pos + dt_s * vel
        self.vel = vel
        return SwingRef(self.pos.copy(), self.vel.copy(), acc)


class LevelLegReach:
    """The lifted leg's goal, kept where the hip's abduction (HAA) reaches it with the trunk's roll limited.

    The leg's knee and hip flexion (HFE, KFE) turn about parallel axes, so the foot stays in a plane at a
    fixed distance ``d`` from the HAA axis, and the abduction angle that puts the foot at a point follows
    from the point and the foot's side of that plane (above or below the axis). A goal that the range less
    ``haa_margin_rad`` reaches on neither side is turned about the HAA axis, on the side above it, to the
    range's nearer end (its distance from the axis and its position along it kept; ``wbc_qp``'s reach
    ball, applied before, may then be left by a few cm). The axis is placed on the base with its heading,
    its pitch and its roll limited to ``roll_max_rad``: a trunk that rolls toward the foot must not widen
    the reach that rolled it. Only while the foot is above the axis (the leg's joints now): below it, a
    reach past the range is made by the body and held (targets across the body, ``teleop_tracking`` flat
    #20: final error 0.003 m without the clamp, 0.24 m with it).
    """

    def __init__(self, robot: RobotModel, haa_margin_rad: float, roll_max_rad: float = 0.0):
        self.roll_max_rad = float(roll_max_rad)
        if not haa_margin_rad >= 0:
            raise ValueError(f"LevelLegReach: haa_margin_rad {haa_margin_rad} must be >= 0")
        self.leg_joints = list(robot.spec.leg_joint_indices(robot.spec.swing_leg))
        q0 = robot.nominal_joint_pos_rad[self.leg_joints].astype(float)
        chain = LegChain.from_pinocchio(robot, robot.spec.swing_leg, q0)
        self._o1, self._W1, self._chain = chain.o1.copy(), chain.W1.copy(), chain.scalar()
        n = chain.P2[:, 2]  # the HFE axis in the HAA joint's frame (z: the HAA axis)
        if abs(float(n[2])) > 1e-6 or abs(abs(float(chain.P3[2, 2])) - 1.0) > 1e-6:
            raise ValueError(
                f"LevelLegReach: leg {robot.spec.swing_leg}'s HFE axis is not normal to its HAA axis, or its KFE "
                "axis not parallel to its HFE axis"
            )
        self._n_angle = math.atan2(float(n[1]), float(n[0]))
        self._n, self._n_perp = n.copy(), np.array([-n[1], n[0], 0.0])
        self._d = float(self._plane_point(q0) @ n)
        self.haa_lo = float(chain.lower_rad[0]) + haa_margin_rad
        self.haa_hi = float(chain.upper_rad[0]) - haa_margin_rad
        if self.haa_lo >= self.haa_hi:
            raise ValueError(f"LevelLegReach: haa_margin_rad {haa_margin_rad} leaves no abduction range")

    def _plane_point(self, leg_q_rad: np.ndarray) -> np.ndarray:
        """The foot in the HAA joint's frame before the HAA rotation (3,) m."""
        _, q2, q3 = (float(v) for v in leg_q_rad)
        foot, *_ = self._chain.fk_jac(0.0, q2, q3)
        return self._W1.T @ (np.asarray(foot) - self._o1)

    def clamp(
        self,
        goal_world: np.ndarray,
        base_pos_world: np.ndarray,
        rotation_base_to_world: np.ndarray,
        leg_q_rad: np.ndarray,
    ) -> np.ndarray:
        """(3,) m, world: ``goal_world``, or the nearest point the abduction range reaches (``leg_q_rad``: (3,) rad)."""
        R = np.asarray(rotation_base_to_world, float)
        yaw = math.atan2(R[1, 0], R[0, 0])
        pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
        roll = min(max(math.atan2(R[2, 1], R[2, 2]), -self.roll_max_rad), self.roll_max_rad)
        cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
        cr, sr = math.cos(roll), math.sin(roll)
        level = np.array(  # Rz(yaw) Ry(pitch) Rx(roll), the roll limited
            [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ]
        )
        goal = np.asarray(goal_world, float)
        p = self._W1.T @ (level.T @ (goal - np.asarray(base_pos_world, float)) - self._o1)  # HAA frame
        r = math.hypot(float(p[0]), float(p[1]))
        if r <= abs(self._d) + 1e-6:
            return goal  # on the HAA axis's own cylinder: no abduction angle; the reach ball decides
        if float(self._plane_point(leg_q_rad) @ self._n_perp) <= 0.0:
            return goal  # the foot below the axis: a reach past the range is made by the body (measured: teleop)
        h = math.sqrt(r * r - self._d * self._d)
        angle = math.atan2(float(p[1]), float(p[0]))
        below = math.remainder(angle - self._n_angle - math.atan2(-h, self._d), math.tau)
        if self.haa_lo <= below <= self.haa_hi:
            return goal  # reached with the foot below the axis (a lower target): nothing to keep it from
        offset = self._n_angle + math.atan2(h, self._d)
        haa = math.remainder(angle - offset, math.tau)
        if self.haa_lo <= haa <= self.haa_hi:
            return goal
        to_lo = abs(math.remainder(haa - self.haa_lo, math.tau))
        to_hi = abs(math.remainder(haa - self.haa_hi, math.tau))
        a = (self.haa_lo if to_lo < to_hi else self.haa_hi) + offset
        p_in = np.array([r * math.cos(a), r * math.sin(a), float(p[2])])
        return np.asarray(base_pos_world, float) + level @ (self._o1 + self._W1 @ p_in)


def walk_on_three_legs(policy: str, foot_up: bool, carrying: bool, standing_start: bool, rough: bool = False) -> bool:
    """The mode rule: walk on three legs (the foot kept up) or put the foot down and walk on four.

    A walk is needed (the target is beyond the reach from here). ``foot_up``: the pedipulating foot
    is off the ground (a reach under way, or already walking on three legs); ``carrying``: it holds a
    load; ``standing_start``: no reach has begun yet (all four feet down); ``rough``: the stance feet
    stand at heights that differ by more than the controller's roughness threshold. With "auto", rough
    ground walks on four: blind three-legged walking fell on the paper's terrain (docs/mpc_wbc.md).
    """
    if policy not in THREE_LEG_POLICIES:
        raise ValueError(f"three_legs={policy!r}: expected one of {', '.join(THREE_LEG_POLICIES)}")
    if policy == "off" or (policy == "auto" and rough):
        return False
    if foot_up or carrying:
        return True
    return policy == "always" and standing_start


def weigh_first(policy: str, reach_begun: bool, foot_up: bool, rough: bool = False) -> bool:
    """True if a walk that is needed now waits until the foot is up, so that the load is known.

    With "auto", a far target that comes while ``wbc_qp``'s reach is under way but before its swing
    (landing, CoM shift: the robot is already shifting onto three legs) does not put the foot back
    down at once: the lift finishes and ``wbc_qp``'s load observer weighs the foot, then
    ``walk_on_three_legs_after_weighing`` decides. Blind to the load, the foot would otherwise trot
    with a bag on it (``backpack_transport``). Not from a standing start (``reach_begun`` False): a lift
    just to weigh would cost every far walk a lift and a put-down. Not on rough ground, which walks on
    four anyway.
    """
    if policy not in THREE_LEG_POLICIES:
        raise UnknownNameError("three_legs policy", policy, THREE_LEG_POLICIES)
    return policy == "auto" and reach_begun and not foot_up and not rough


def walk_on_three_legs_after_weighing(carrying: bool, target_moving: bool) -> bool:
    """The rule once a weighed foot is up: three legs with a load, or to follow a moving target (as from
    any lifted foot); a still target without a load walks on four, as from a standing start."""
    return carrying or target_moving
