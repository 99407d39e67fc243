"""A statically stable three-leg stance: the posture from which a foot can be lifted.

From the nominal four-leg stance ANYmal's centre of mass (CoM) projects onto
the LF-RH diagonal, so lifting RF tips the robot. ``three_leg_stance`` solves,
once, for a whole-body configuration (base pose + 12 joints) in which

- LF, LH and RH feet stay exactly at their nominal world positions,
- the RF foot is lifted ``lift_m`` straight up from its nominal position,
- the base is level (roll = pitch = 0; yaw is also kept at 0),
- the CoM ground projection lies inside the LF-LH-RH triangle with at least
  ``margin_m`` to every edge,

using damped least squares on Pinocchio frame and CoM Jacobians, with a
null-space pull toward the nominal joint angles and joint limits clamped.

CoM target choice: the point of the "safe" inner triangle (all points with
margin >= ``margin_m`` + a 5 mm buffer) that is *closest to the nominal CoM
projection*. This is the smallest base shift that gives the requested margin,
so the posture stays close to the nominal one (more joint range left for the
swing leg, smaller transient while shifting). The centroid would be a stronger
choice for margin, but it is ~0.18 m from the nominal CoM and needs a much
larger base shift.

``StanceTransition`` gives the smooth path from the nominal stance into the
posture: first the CoM is shifted with all four feet on the ground (a posture
solved with ``lift_m = 0``), then RF is lifted. Lifting while the CoM is still
near the diagonal would tip the robot.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pedibench.errors import PedibenchError
from pedibench.robot_model import RobotModel, load_robot
from pedibench.stand import static_stance_torques


class StanceSolveError(PedibenchError):
    """The three-leg stance IK did not converge; carries the residual and the last configuration."""

    def __init__(self, robot: str, residual: float, q_pin: np.ndarray, reason: str):
        self.robot = robot
        self.residual = residual
        self.q_pin = q_pin
        super().__init__(f"three-leg stance for {robot}: {reason} (task residual {residual:.3g})")


@dataclass(frozen=True)
class ThreeLegStance:
    """A three-leg posture; world quantities assume the robot started from ``Simulator.reset()``.

    Attributes:
        joint_pos_rad: (12,) rad, pedibench joint order.
        base_pos_world: (3,) m.
        base_quat_wxyz: (4,) base-to-world rotation (level).
        q_pin: (nq,) full Pinocchio configuration of the same posture.
        stance_feet_world: (3, 3) m, LF, LH, RH FOOT frames (= their nominal positions).
        swing_foot_world: (3,) m, RF FOOT frame (nominal + ``lift_m`` in z).
        com_world: (3,) m.
        com_margin_m: signed distance (m) of the CoM ground projection to the nearest
            edge of the LF-LH-RH triangle, > 0 inside.
        stance_legs: leg indices (spec order) of the stance feet, (0, 2, 3) for RF swing.
    """

    joint_pos_rad: np.ndarray
    base_pos_world: np.ndarray
    base_quat_wxyz: np.ndarray
    q_pin: np.ndarray
    stance_feet_world: np.ndarray
    swing_foot_world: np.ndarray
    com_world: np.ndarray
    com_margin_m: float
    stance_legs: tuple[int, ...] = (0, 2, 3)


def support_margin(point_xy: np.ndarray, triangle_xy: np.ndarray) -> float:
    """Signed distance (m) from ``point_xy`` (2,) to the boundary of ``triangle_xy`` (3, 2); > 0 inside.

    Inside, it is the distance to the nearest edge line; outside, minus the
    distance to the triangle.
    """
    p = np.asarray(point_xy, float)
    tri = np.asarray(triangle_xy, float)
    centroid = tri.mean(axis=0)
    signed = []
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        e = b - a
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        if n @ (centroid - a) < 0:  # orient the normal inward, whatever the vertex order
            n = -n
        signed.append(n @ (p - a))
    d_in = min(signed)
    if d_in >= 0:
        return float(d_in)
    # Outside: the true distance is to the nearest edge *segment*.
    dists = []
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        dists.append(np.linalg.norm(p - (a + t * (b - a))))
    return -float(min(dists))


def _closest_point_with_margin(point_xy: np.ndarray, triangle_xy: np.ndarray, margin_m: float) -> np.ndarray:
    """The point closest to ``point_xy`` whose margin in ``triangle_xy`` is >= ``margin_m``.

    The set of such points is the triangle shrunk about its incentre by
    ``(r - margin) / r`` (r = inradius), since every edge moves inward by the margin.
    """
    tri = np.asarray(triangle_xy, float)
    lengths = np.array([np.linalg.norm(tri[(i + 1) % 3] - tri[(i + 2) % 3]) for i in range(3)])  # opposite vertex i
    incentre = (lengths[:, None] * tri).sum(axis=0) / lengths.sum()
    r = support_margin(incentre, tri)
    if margin_m >= r:
        raise PedibenchError(f"margin {margin_m} m not possible: the support triangle's inradius is {r:.3f} m")
    inner = incentre + (tri - incentre) * (r - margin_m) / r
    p = np.asarray(point_xy, float)
    if support_margin(p, inner) >= 0:
        return p.copy()
    best, best_d = p.copy(), np.inf
    for i in range(3):
        a, b = inner[i], inner[(i + 1) % 3]
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        c = a + t * (b - a)
        if np.linalg.norm(p - c) < best_d:
            best, best_d = c, float(np.linalg.norm(p - c))
    return best


def _dls_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    return J.T @ np.linalg.inv(J @ J.T + damping**2 * np.eye(J.shape[0]))


def _solve_posture(
    robot: RobotModel,
    swing_leg: int,
    stance_legs: tuple[int, ...],
    swing_target_world: np.ndarray,
    com_target_xy: np.ndarray,
    max_iters: int = 200,
    tol: float = 1e-7,
) -> tuple[np.ndarray, float]:
    """Whole-body DLS; returns (q_pin, task residual norm)."""
    m = robot.pin_model
    data = m.createData()
    q_nom = robot.nominal_pin_q()
    feet_nom = robot.foot_positions(q_nom)
    q = q_nom.copy()
    lower = m.lowerPositionLimit.copy()
    upper = m.upperPositionLimit.copy()
    jv = robot.pin_v_index
    jq = robot.pin_q_index
    residual = np.inf
    for _ in range(max_iters):
        pin.computeJointJacobians(m, data, q)
        pin.updateFramePlacements(m, data)
        com = pin.centerOfMass(m, data, q, False)
        Jcom = pin.jacobianCenterOfMass(m, data, q, False)
        errs, jacs = [], []
        for leg in stance_legs:
            fid = robot.foot_frame_ids[leg]
            errs.append(feet_nom[leg] - data.oMf[fid].translation)
            jacs.append(pin.getFrameJacobian(m, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
        fid = robot.foot_frame_ids[swing_leg]
        errs.append(swing_target_world - data.oMf[fid].translation)
        jacs.append(pin.getFrameJacobian(m, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
        # Base orientation to identity: error log3(R^T) in the base frame; v[3:6] is the base angular velocity.
        R = data.oMi[1].rotation
        e_rot = -pin.log3(R)
        J_rot = np.zeros((3, m.nv))
        J_rot[:, 3:6] = pin.Jlog3(R)
        errs.append(e_rot)
        jacs.append(J_rot)
        errs.append(com_target_xy - com[:2])
        jacs.append(Jcom[:2])
        e = np.concatenate(errs)
        J = np.vstack(jacs)
        residual = float(np.linalg.norm(e))
        if residual < tol:
            break
        damping = min(1e-2, residual)  # fades away near the solution so the tasks are met exactly
        Jp = _dls_pinv(J, damping)
        # Null-space pull toward the nominal joint angles (only 1 dof is left, but it keeps the base height sane).
        z = np.zeros(m.nv)
        z[jv] = 0.5 * (q_nom[jq] - q[jq])
        dv = Jp @ e + (np.eye(m.nv) - Jp @ J) @ z
        q = pin.integrate(m, q, dv)
        q[7:] = np.clip(q[7:], lower[7:], upper[7:])
    return q, residual


@functools.cache
def _three_leg_stance_cached(robot_name: str, lift_m: float, margin_m: float) -> ThreeLegStance:
    robot = load_robot(robot_name)
    spec = robot.spec
    swing = spec.swing_index
    stance_legs = tuple(i for i in range(len(spec.legs)) if i != swing)
    q_nom = robot.nominal_pin_q()
    feet_nom = robot.foot_positions(q_nom)
    data = robot.pin_model.createData()
    com_nom = pin.centerOfMass(robot.pin_model, data, q_nom)
    tri = feet_nom[list(stance_legs), :2]
    # 5 mm buffer so that the achieved margin is >= the requested one despite solver tolerance.
    com_target = _closest_point_with_margin(com_nom[:2], tri, margin_m + 0.005)
    swing_target = feet_nom[swing] + np.array([0.0, 0.0, lift_m])
    q, residual = _solve_posture(robot, swing, stance_legs, swing_target, com_target)
    if not np.isfinite(residual) or residual > 1e-5:
        raise StanceSolveError(spec.name, residual, q, "did not converge")
    feet = robot.foot_positions(q)
    com = pin.centerOfMass(robot.pin_model, data, q)
    margin = support_margin(com[:2], tri)
    if margin < margin_m:
        raise StanceSolveError(spec.name, residual, q, f"CoM margin {margin:.4f} m < requested {margin_m} m")
    joints = robot.joints_from_pin_q(q).copy()
    if np.any(joints < robot.joint_lower_rad - 1e-9) or np.any(joints > robot.joint_upper_rad + 1e-9):
        raise StanceSolveError(spec.name, residual, q, "joint limits violated")
    x, y, z, w = q[3:7]
    return ThreeLegStance(
        joint_pos_rad=joints,
        base_pos_world=q[:3].copy(),
        base_quat_wxyz=np.array([w, x, y, z]),
        q_pin=q.copy(),
        stance_feet_world=feet[list(stance_legs)].copy(),
        swing_foot_world=feet[swing].copy(),
        com_world=np.asarray(com).copy(),
        com_margin_m=float(margin),
        stance_legs=stance_legs,
    )


def three_leg_stance(robot: RobotModel, lift_m: float = 0.08, margin_m: float = 0.06) -> ThreeLegStance:
    """The (cached) three-leg stance posture for ``robot``; raises ``StanceSolveError`` if it fails.

    Args:
        robot: the robot model (its ``spec.swing_leg`` is the lifted foot).
        lift_m: swing-foot lift above its nominal position, m.
        margin_m: minimum distance of the CoM ground projection to the support triangle's edges, m.
    """
    return _three_leg_stance_cached(robot.spec.name, float(lift_m), float(margin_m))


def _smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)  # quintic: zero velocity and acceleration at both ends


@dataclass(frozen=True)
class StanceTransition:
    """Joint targets and gravity feed-forward from the nominal stance into a ``ThreeLegStance``.

    Phase 1 (``shift_s``): shift the CoM over the stance triangle, all four feet
    down (four-foot feed-forward). Phase 2 (``lift_s``): lift the swing foot,
    feed-forward blended to the three-foot one. Both with a quintic profile.
    """

    q_nominal_rad: np.ndarray  # (12,)
    q_shifted_rad: np.ndarray  # (12,) CoM shifted, swing foot still down
    q_stance_rad: np.ndarray  # (12,)
    tau_nominal_nm: np.ndarray  # (12,)
    tau_shifted_nm: np.ndarray  # (12,) on four feet
    tau_stance_nm: np.ndarray  # (12,) on three feet
    shift_s: float = 0.6
    lift_s: float = 0.4

    @property
    def duration_s(self) -> float:
        return self.shift_s + self.lift_s

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(joint_pos_target_rad (12,), torque_ff_nm (12,)) at ``t_s`` seconds after the start."""
        if t_s < self.shift_s:
            a = _smoothstep(t_s / self.shift_s)
            return (
                (1 - a) * self.q_nominal_rad + a * self.q_shifted_rad,
                (1 - a) * self.tau_nominal_nm + a * self.tau_shifted_nm,
            )
        a = _smoothstep((t_s - self.shift_s) / self.lift_s)
        return (
            (1 - a) * self.q_shifted_rad + a * self.q_stance_rad,
            (1 - a) * self.tau_shifted_nm + a * self.tau_stance_nm,
        )


def stance_transition(
    robot: RobotModel, lift_m: float = 0.08, margin_m: float = 0.06, shift_s: float = 0.6, lift_s: float = 0.4
) -> StanceTransition:
    """The two-phase transition into ``three_leg_stance(robot, lift_m, margin_m)``."""
    target = three_leg_stance(robot, lift_m, margin_m)
    shifted = three_leg_stance(robot, 0.0, margin_m)
    all_legs = tuple(range(len(robot.spec.legs)))
    return StanceTransition(
        q_nominal_rad=robot.nominal_joint_pos_rad.copy(),
        q_shifted_rad=shifted.joint_pos_rad,
        q_stance_rad=target.joint_pos_rad,
        tau_nominal_nm=static_stance_torques(robot, robot.nominal_pin_q(), all_legs),
        tau_shifted_nm=static_stance_torques(robot, shifted.q_pin, all_legs),
        tau_stance_nm=static_stance_torques(robot, target.q_pin, target.stance_legs),
        shift_s=shift_s,
        lift_s=lift_s,
    )
