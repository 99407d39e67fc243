"""A statically stable three-leg stance: the posture from which a foot can be lifted.

From the nominal four-leg stance a quadruped's centre of mass (CoM) projects
onto the diagonal between the swing leg's neighbours, so lifting the swing foot
(ANYmal C's RF, Go2's FR) tips the robot. ``three_leg_stance`` solves, once,
for a whole-body configuration (base pose + all joints) in which

- the three stance feet stay exactly at their nominal world positions,
- the swing foot is lifted ``lift_m`` straight up from its nominal position,
- the base is level (roll = pitch = 0; yaw is also kept at 0),
- the CoM ground projection lies inside the stance feet's triangle with at least
  ``margin_m`` to every edge,

using damped least squares on Pinocchio frame and CoM Jacobians, with a
null-space pull toward the nominal joint angles and joint limits clamped.

CoM target choice: the point of the "safe" inner triangle (all points with
margin >= ``margin_m`` + a 5 mm buffer) that is *closest to the nominal CoM
projection*. This is the smallest base shift that gives the requested margin,
so the posture stays close to the nominal one (more joint range left for the
swing leg, smaller transient while shifting). The centroid would be a stronger
choice for margin, but (ANYmal C) it is ~0.18 m from the nominal CoM and needs
a much larger base shift.

``lift_m`` and ``margin_m`` default to the robot spec's ``stance_lift_m`` and
``stance_margin_m`` (ANYmal C 0.08 / 0.06 m, scaled for smaller robots).

``StanceTransition`` gives the smooth path from the nominal stance into the
posture: first the CoM is shifted with all four feet on the ground (a posture
solved with ``lift_m = 0``), then the swing foot is lifted. Lifting while the CoM is still
near the diagonal would tip the robot.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pedibench.control.stand import static_stance_torques
from pedibench.core.errors import PedibenchError
from pedibench.core.frames import yaw_rotation
from pedibench.robots.model import RobotModel, load_robot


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
        joint_pos_rad: (n_joints,) rad, pedibench joint order.
        base_pos_world: (3,) m.
        base_quat_wxyz: (4,) base-to-world rotation (level).
        q_pin: (nq,) full Pinocchio configuration of the same posture.
        stance_feet_world: (3, 3) m, the stance feet's frames in spec leg order (= their nominal positions).
        swing_foot_world: (3,) m, the swing foot's frame (nominal + ``lift_m`` in z).
        com_world: (3,) m.
        com_margin_m: signed distance (m) of the CoM ground projection to the nearest
            edge of the stance feet's triangle, > 0 inside.
        stance_legs: leg indices (spec order) of the stance feet (``RobotSpec.stance_indices``).
    """

    joint_pos_rad: np.ndarray
    base_pos_world: np.ndarray
    base_quat_wxyz: np.ndarray
    q_pin: np.ndarray
    stance_feet_world: np.ndarray
    swing_foot_world: np.ndarray
    com_world: np.ndarray
    com_margin_m: float
    stance_legs: tuple[int, ...]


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
    stance_feet_world: np.ndarray,
    swing_target_world: np.ndarray,
    com_target_xy: np.ndarray,
    rotation_ref: np.ndarray,
    q_init: np.ndarray,
    base_z_world: float | None = None,
    max_iters: int = 200,
    tol: float = 1e-7,
) -> tuple[np.ndarray, float]:
    """Whole-body DLS from ``q_init``; returns (q_pin, task residual norm).

    ``stance_feet_world`` (len(stance_legs), 3) m are where the stance feet must be;
    ``rotation_ref`` (3, 3) is the base-to-world rotation the base must take.
    """
    m = robot.pin_model
    data = m.createData()
    q_nom = robot.nominal_pin_q()
    q = np.asarray(q_init, float).copy()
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
        for k, leg in enumerate(stance_legs):
            fid = robot.foot_frame_ids[leg]
            errs.append(stance_feet_world[k] - data.oMf[fid].translation)
            jacs.append(pin.getFrameJacobian(m, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
        fid = robot.foot_frame_ids[swing_leg]
        errs.append(swing_target_world - data.oMf[fid].translation)
        jacs.append(pin.getFrameJacobian(m, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3])
        # Base orientation to rotation_ref: error log3(R^T R_ref) in the base frame; v[3:6] is the base
        # angular velocity.
        R_err = data.oMi[1].rotation.T @ rotation_ref
        e_rot = pin.log3(R_err)
        J_rot = np.zeros((3, m.nv))
        J_rot[:, 3:6] = pin.Jlog3(R_err.T)
        errs.append(e_rot)
        jacs.append(J_rot)
        errs.append(com_target_xy - com[:2])
        jacs.append(Jcom[:2])
        if base_z_world is not None:  # v[:3] is the base velocity in the base frame
            J_z = np.zeros((1, m.nv))
            J_z[0, :3] = data.oMi[1].rotation[2]
            errs.append(np.array([base_z_world - q[2]]))
            jacs.append(J_z)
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


def stance_on_feet(
    robot: RobotModel,
    feet_world: np.ndarray,
    yaw_rad: float = 0.0,
    lift_m: float | None = None,
    margin_m: float | None = None,
    q_init: np.ndarray | None = None,
) -> ThreeLegStance:
    """The three-leg stance posture on the feet where they actually stand (uneven ground, slopes).

    Args:
        robot: the robot model (its ``spec.swing_leg`` is the lifted foot).
        feet_world: (n_legs, 3) m, foot frames in spec leg order, as the robot's own state reports
            them (a blind controller knows no more of the ground than this).
        yaw_rad: heading of the level base, rad.
        lift_m: swing-foot lift above where the swing foot is now, m (default: the spec's).
        margin_m: minimum distance of the CoM ground projection to the support triangle's edges, m
            (default: the spec's).
        q_init: (nq,) Pinocchio configuration to start the solve from (default: nominal joints over
            the feet); the solve converges to the same posture from any nearby start.

    The stance feet stay exactly where they are, the base is level with heading ``yaw_rad``,
    and the CoM target is the point with ``margin_m`` (+5 mm) inside the actual triangle closest
    to the CoM of the nominal pose placed over these feet. The base stands as high above the mean
    of the stance feet as the flat-ground posture stands above its own; where the legs cannot give that height
    (joint limits on a steep footprint), the free height follows the null-space pull toward the
    nominal joint angles. Raises ``StanceSolveError``.
    """
    spec = robot.spec
    lift_m, margin_m = _stance_sizes(robot, lift_m, margin_m)
    feet = np.asarray(feet_world, float)
    if feet.shape != (len(spec.legs), 3) or not np.all(np.isfinite(feet)):
        raise PedibenchError(f"feet_world must be finite, shape ({len(spec.legs)}, 3); got {feet.shape}")
    swing = spec.swing_index
    stance_legs = spec.stance_indices
    R_ref = yaw_rotation(float(yaw_rad))
    q_nom = robot.nominal_pin_q()
    data = robot.pin_model.createData()
    feet_nom = robot.foot_positions(q_nom)
    # The nominal pose carried over the actual feet: its CoM is the reference the margin is taken from.
    shift = feet[list(stance_legs)].mean(axis=0) - (feet_nom[list(stance_legs)] @ R_ref.T).mean(axis=0)
    com_nom = R_ref @ pin.centerOfMass(robot.pin_model, data, q_nom) + shift
    if q_init is None:
        x, y, z, w = _quat_xyzw_of_yaw(float(yaw_rad))
        q_init = q_nom.copy()
        q_init[:3] = R_ref @ q_nom[:3] + shift
        q_init[3:7] = (x, y, z, w)
    tri = feet[list(stance_legs), :2]
    # 5 mm buffer so that the achieved margin is >= the requested one despite solver tolerance.
    com_target = _closest_point_with_margin(com_nom[:2], tri, margin_m + 0.005)
    swing_target = feet[swing] + np.array([0.0, 0.0, lift_m])
    # base height relative to the stance feet: the flat-ground posture's height above their mean
    base_z = float(feet[list(stance_legs), 2].mean() + _flat_base_height_m(spec.name, lift_m, margin_m))
    args = (robot, swing, stance_legs, feet[list(stance_legs)], swing_target, com_target, R_ref, q_init)
    q, residual = _solve_posture(*args, base_z)
    if not residual <= 1e-5:  # the legs cannot give that height on this footprint: the nearest they can
        q, residual = _solve_posture(*args, None)
    if not np.isfinite(residual) or residual > 1e-5:
        raise StanceSolveError(spec.name, residual, q, "did not converge")
    solved = robot.foot_positions(q)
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
        stance_feet_world=solved[list(stance_legs)].copy(),
        swing_foot_world=solved[swing].copy(),
        com_world=np.asarray(com).copy(),
        com_margin_m=float(margin),
        stance_legs=stance_legs,
    )


def _stance_sizes(robot: RobotModel, lift_m: float | None, margin_m: float | None) -> tuple[float, float]:
    """(lift_m, margin_m): the given values, or the robot spec's where None."""
    spec = robot.spec
    return (
        float(spec.stance_lift_m if lift_m is None else lift_m),
        float(spec.stance_margin_m if margin_m is None else margin_m),
    )


@functools.cache
def _flat_base_height_m(robot_name: str, lift_m: float, margin_m: float) -> float:
    """Base height (m) above the mean stance foot of the flat-ground posture, its free height set by
    the null-space pull toward the nominal joints (the reference for every other footprint)."""
    robot = load_robot(robot_name)
    spec = robot.spec
    q_nom = robot.nominal_pin_q()
    feet = robot.foot_positions(q_nom)
    legs = list(spec.stance_indices)
    data = robot.pin_model.createData()
    com_nom = pin.centerOfMass(robot.pin_model, data, q_nom)
    com_target = _closest_point_with_margin(com_nom[:2], feet[legs, :2], margin_m + 0.005)
    swing_target = feet[spec.swing_index] + np.array([0.0, 0.0, lift_m])
    q, residual = _solve_posture(
        robot, spec.swing_index, spec.stance_indices, feet[legs], swing_target, com_target, np.eye(3), q_nom, None
    )
    if not residual <= 1e-5:
        raise StanceSolveError(spec.name, residual, q, "flat-ground posture did not converge")
    return float(q[2] - feet[legs, 2].mean())


def _quat_xyzw_of_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, float(np.sin(yaw_rad / 2)), float(np.cos(yaw_rad / 2))


@functools.cache
def _three_leg_stance_cached(robot_name: str, lift_m: float, margin_m: float) -> ThreeLegStance:
    robot = load_robot(robot_name)
    return stance_on_feet(robot, robot.foot_positions(robot.nominal_pin_q()), 0.0, lift_m, margin_m)


def three_leg_stance(robot: RobotModel, lift_m: float | None = None, margin_m: float | None = None) -> ThreeLegStance:
    """The (cached) three-leg stance on the nominal, flat-ground footprint; raises ``StanceSolveError``.

    World quantities assume the robot started from ``Simulator.reset()`` on flat ground. Controllers
    on real (uneven) ground use ``stance_on_feet`` with the feet where they landed.

    Args:
        robot: the robot model (its ``spec.swing_leg`` is the lifted foot).
        lift_m: swing-foot lift above its nominal position, m (default: the spec's ``stance_lift_m``).
        margin_m: minimum distance of the CoM ground projection to the support triangle's edges, m
            (default: the spec's ``stance_margin_m``).
    """
    lift_m, margin_m = _stance_sizes(robot, lift_m, margin_m)
    return _three_leg_stance_cached(robot.spec.name, lift_m, margin_m)


def _smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)  # quintic: zero velocity and acceleration at both ends


@dataclass(frozen=True, kw_only=True)
class _TwoPhaseTransition:
    """Shift the CoM with four feet down (``shift_s``), then lift the swing foot (``lift_s``);
    the static feed-forward blends four-foot -> four-foot shifted -> three-foot, quintic in time."""

    tau_nominal_nm: np.ndarray  # (n_joints,) at the start, four feet
    tau_shifted_nm: np.ndarray  # (n_joints,) CoM shifted, four feet
    tau_stance_nm: np.ndarray  # (n_joints,) at the end, three feet
    shift_s: float = 0.6
    lift_s: float = 0.4

    @property
    def duration_s(self) -> float:
        return self.shift_s + self.lift_s

    def _phase(self, t_s: float) -> tuple[int, float]:
        """(0 during the shift, 1 during the lift; quintic progress in [0, 1] within it)."""
        if t_s < self.shift_s:
            return 0, _smoothstep(t_s / self.shift_s)
        return 1, _smoothstep((t_s - self.shift_s) / self.lift_s)

    def _torque_at(self, t_s: float) -> np.ndarray:
        phase, a = self._phase(t_s)
        if phase == 0:
            return (1 - a) * self.tau_nominal_nm + a * self.tau_shifted_nm
        return (1 - a) * self.tau_shifted_nm + a * self.tau_stance_nm


@dataclass(frozen=True, kw_only=True)
class StanceTransition(_TwoPhaseTransition):
    """Joint targets and gravity feed-forward from the nominal stance into a ``ThreeLegStance``,
    interpolated in joint space (exact for the flat nominal footprint it was solved on)."""

    q_nominal_rad: np.ndarray  # (n_joints,)
    q_shifted_rad: np.ndarray  # (n_joints,) CoM shifted, swing foot still down
    q_stance_rad: np.ndarray  # (n_joints,)

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(joint_pos_target_rad (n_joints,), torque_ff_nm (n_joints,)) at ``t_s`` seconds after the start."""
        phase, a = self._phase(t_s)
        q0, q1 = (self.q_nominal_rad, self.q_shifted_rad) if phase == 0 else (self.q_shifted_rad, self.q_stance_rad)
        return (1 - a) * q0 + a * q1, self._torque_at(t_s)


def stance_transition(
    robot: RobotModel,
    lift_m: float | None = None,
    margin_m: float | None = None,
    shift_s: float = 0.6,
    lift_s: float = 0.4,
) -> StanceTransition:
    """The two-phase transition into ``three_leg_stance(robot, lift_m, margin_m)`` (None: the spec's sizes)."""
    lift_m, margin_m = _stance_sizes(robot, lift_m, margin_m)
    target = three_leg_stance(robot, lift_m, margin_m)
    shifted = three_leg_stance(robot, 0.0, margin_m)
    all_legs = tuple(range(robot.spec.n_legs))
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


@dataclass(frozen=True, kw_only=True)
class FootholdTransition(_TwoPhaseTransition):
    """Like ``StanceTransition``, but the feet stay pinned to their footholds all the way.

    Interpolating joint angles between two postures keeps the feet where they are only at
    the two ends; in between they drift by up to ~1 cm, and a stiff PD turns that into
    internal forces on stance feet that stand on the steep facets of rough ground. Here the
    base pose follows a quintic path (shift, then lift) and every knot's joints are solved
    by leg IK with the stance feet fixed and the swing foot lifted straight up.

    Attributes:
        t_s: (K,) knot times from the start, s.
        q_rad: (K, n_joints) joint targets at the knots (linearly interpolated between them).
    """

    t_s: np.ndarray
    q_rad: np.ndarray

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(joint_pos_target_rad (n_joints,), torque_ff_nm (n_joints,)) at ``t_s`` seconds after the start."""
        t = min(max(t_s, 0.0), float(self.t_s[-1]))
        k = min(int(np.searchsorted(self.t_s, t, side="right")) - 1, len(self.t_s) - 2)
        w = (t - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k])
        return (1 - w) * self.q_rad[k] + w * self.q_rad[k + 1], self._torque_at(t_s)


def _legs_ik(
    robot: RobotModel, q_init: np.ndarray, feet_world: np.ndarray, iters: int = 30, tol_m: float = 1e-7
) -> tuple[np.ndarray, float]:
    """Joints that put every foot at ``feet_world`` (n_legs, 3) m for the base pose of ``q_init``."""
    m = robot.pin_model
    data = m.createData()
    q = np.asarray(q_init, float).copy()
    jv, jq = robot.pin_v_index, robot.pin_q_index
    lower, upper = m.lowerPositionLimit, m.upperPositionLimit
    err = np.inf
    for _ in range(iters):
        pin.computeJointJacobians(m, data, q)
        pin.updateFramePlacements(m, data)
        e = np.concatenate([feet_world[i] - data.oMf[f].translation for i, f in enumerate(robot.foot_frame_ids)])
        err = float(np.abs(e).max())
        if err < tol_m:
            break
        J = np.vstack([pin.getFrameJacobian(m, data, f, pin.LOCAL_WORLD_ALIGNED)[:3, jv] for f in robot.foot_frame_ids])
        dq = np.linalg.solve(J.T @ J + 1e-8 * np.eye(len(jv)), J.T @ e)
        q[jq] = np.clip(q[jq] + dq, lower[jq], upper[jq])
    return q, err


def stance_transition_from(
    robot: RobotModel,
    state,
    joint_pos_start_rad: np.ndarray,
    lift_m: float | None = None,
    margin_m: float | None = None,
    shift_s: float = 0.6,
    lift_s: float = 0.4,
    knot_dt_s: float = 0.02,
    feet_world: np.ndarray | None = None,
) -> tuple[FootholdTransition, ThreeLegStance]:
    """The transition from a landed ``state`` into the three-leg stance on the feet where they stand.

    ``state`` is a ``RobotState`` with every foot on the ground (see ``pedibench.control.landing``);
    ``joint_pos_start_rad`` (n_joints,) is the joint target held at that moment: the command starts
    there (its offset from the measured joints, the PD's sag, fades out over the shift).
    Returns the transition and its end posture (world frame, heading kept). ``lift_m`` / ``margin_m``
    default to the spec's.
    """
    lift_m, margin_m = _stance_sizes(robot, lift_m, margin_m)
    R = state.rotation_base_to_world
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    q_now = robot.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
    feet = np.asarray(state.foot_pos_world if feet_world is None else feet_world, float)
    shifted = stance_on_feet(robot, feet, yaw, 0.0, margin_m, q_init=q_now)
    target = stance_on_feet(robot, feet, yaw, lift_m, margin_m, q_init=shifted.q_pin)
    swing = robot.spec.swing_index
    T = shift_s + lift_s
    times = np.linspace(0.0, T, int(round(T / knot_dt_s)) + 1)
    offset = np.asarray(joint_pos_start_rad, float) - np.asarray(state.joint_pos_rad, float)
    # base pose path: position lerp and rotation geodesic between (q_now -> shifted -> target)
    poses = [pin.XYZQUATToSE3(q_now[:7]), pin.XYZQUATToSE3(shifted.q_pin[:7]), pin.XYZQUATToSE3(target.q_pin[:7])]
    q_knots = np.empty((len(times), len(offset)))
    q = q_now.copy()
    for k, t in enumerate(times):
        seg, a = (0, _smoothstep(t / shift_s)) if t < shift_s else (1, _smoothstep((t - shift_s) / lift_s))
        base = pin.SE3.Interpolate(poses[seg], poses[seg + 1], a)
        q[:7] = pin.SE3ToXYZQUAT(base)
        goal = feet.copy()
        goal[swing, 2] += lift_m * (a if seg == 1 else 0.0)
        q, err = _legs_ik(robot, q, goal)
        if err > 1e-4:
            raise StanceSolveError(robot.spec.name, err, q, f"foothold IK failed at t = {t:.2f} s of the transition")
        fade = 1.0 - (_smoothstep(t / shift_s) if t < shift_s else 1.0)
        q_knots[k] = robot.joints_from_pin_q(q) + fade * offset
    all_legs = tuple(range(robot.spec.n_legs))
    transition = FootholdTransition(
        t_s=times,
        q_rad=q_knots,
        tau_nominal_nm=static_stance_torques(robot, q_now, all_legs),
        tau_shifted_nm=static_stance_torques(robot, shifted.q_pin, all_legs),
        tau_stance_nm=static_stance_torques(robot, target.q_pin, target.stance_legs),
        shift_s=shift_s,
        lift_s=lift_s,
    )
    return transition, target
