"""High-reach mode of ``wbc_qp``: for swing targets beyond the level-base reach ball, a whole-body reach
pose (base height, roll, pitch and xy, and the joints) that brings the swing foot to the target on the
stance feet where they stand, with the CoM kept inside their triangle; the controller's base references
ramp to it with a min-jerk.

The level base of ``wbc_qp`` reaches ``reach_radius_m`` from the swing hip. Higher targets (a button at
1.25 m for ANYmal C) need the hip itself to rise, which a level base cannot give: the body has to pitch
up and roll away from the swing side, as the paper's robot does. The pose is a small NLP (SLSQP, 17
variables: base x y z roll pitch, heading held, and the joints), solved when the mode triggers and again
when the target has moved on; nothing here is specific to a scene.

    minimise   w_reach |p_swing(q) - target|^2 + roll^2 + pitch^2 + w_posture |q_j - q_stance|^2
    subject to stance feet at their measured positions (9 equalities),
               CoM ground projection >= margin inside the stance triangle (3),
               knee bend >= knee_min (the nominal bend direction kept), joint limits, |roll|, |pitch| <= max.

The reach term is a cost, not a constraint, so a target that no pose reaches still gives the nearest
pose (and the controller's clamp then stops the goal short, as before).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from pedibench.baselines.gait import min_jerk
from pedibench.baselines.wbc_problem import joint_vector_pin
from scipy.optimize import minimize

from pedibench.control.stance import support_margin
from pedibench.robots.model import RobotModel


@dataclass(frozen=True)
class ReachPose:
    """A solved whole-body reach pose (world frame; joints in the spec's order)."""

    q_pin: np.ndarray  # (nq,)
    joint_pos_rad: np.ndarray  # (n_joints,)
    base_pos_world: np.ndarray  # (3,) m
    rotation_base_to_world: np.ndarray  # (3, 3)
    com_world: np.ndarray  # (3,) m
    com_margin_m: float  # CoM ground projection inside the stance triangle, m
    hip_world: np.ndarray  # (3,) m, the swing leg's hip flexion joint
    swing_foot_world: np.ndarray  # (3,) m
    reach_error_m: float  # |swing foot - target|, m
    stance_error_m: float  # max stance-foot displacement from the given feet, m
    success: bool  # SLSQP converged with the constraints met (1e-4 m / 1e-4 rad)


def _rpy_quat_xyzw(roll: float, pitch: float, yaw: float) -> np.ndarray:
    quat = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, yaw))
    return np.array([quat.x, quat.y, quat.z, quat.w])


def solve_reach_pose(
    robot: RobotModel,
    feet_world: np.ndarray,
    yaw_rad: float,
    target_world: np.ndarray,
    q_init: np.ndarray,
    q_posture_ref: np.ndarray,
    *,
    margin_m: float = 0.04,
    knee_min_rad: float = 0.1,
    tilt_max_rad: float = 0.7,
    w_reach: float = 1e3,
    w_posture: float = 1e-2,
    max_iter: int = 200,
) -> ReachPose:
    """The reach pose for the swing foot at ``target_world`` ((3,) m) on the stance feet of ``feet_world``.

    ``feet_world``: (n_legs, 3) m, foot frames in spec order (the swing leg's row is ignored);
    ``q_init``: (nq,) start of the solve (the current configuration); ``q_posture_ref``: (n_joints,) rad,
    the joint posture the pose stays near where the tasks leave freedom.
    """
    m, spec = robot.pin_model, robot.spec
    data = m.createData()
    stance = list(spec.stance_indices)
    swing = spec.swing_index
    feet = np.asarray(feet_world, float)[stance]
    tri = feet[:, :2]
    target = np.asarray(target_world, float)
    knee_idx = np.array([robot.joint_names.index(spec.knee_joint(leg)) for leg in spec.legs])
    knee_sign = np.sign(robot.nominal_joint_pos_rad[knee_idx])
    hfe = m.getJointId(spec.hip_flexion_joint(spec.swing_leg))
    # inward edge normals of the stance triangle: margin_i(p) = n_i . (p - a_i)
    cen = tri.mean(0)
    normal_list, point_list = [], []
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        e = b - a
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)
        normal_list.append(n if n @ (cen - a) >= 0 else -n)
        point_list.append(a)
    normals, points = np.array(normal_list), np.array(point_list)

    def q_of(x: np.ndarray) -> np.ndarray:
        q = np.zeros(m.nq)
        q[:3] = x[:3]
        q[3:7] = _rpy_quat_xyzw(x[3], x[4], yaw_rad)
        q[robot.pin_q_index] = x[5:]
        return q

    nj = len(robot.joint_names)
    cache: dict = {}

    def kin(x: np.ndarray):
        """Foot positions (n_legs, 3), CoM (3,) and their Jacobians with respect to x."""
        key = x.tobytes()
        if key not in cache:
            q = q_of(x)
            pin.computeJointJacobians(m, data, q)
            pin.updateFramePlacements(m, data)
            com = pin.centerOfMass(m, data, q, False).copy()
            Jcom_v = pin.jacobianCenterOfMass(m, data, q, False)
            # dv/dx: base position (world) -> linear velocity in the base frame, rpy rates -> local angular
            R = data.oMi[1].rotation
            dv_dx = np.zeros((m.nv, 5 + nj))
            dv_dx[:3, :3] = R.T
            dv_dx[3:6, 3:5] = pin.rpy.computeRpyJacobian(np.array([x[3], x[4], yaw_rad]), pin.LOCAL)[:, :2]
            dv_dx[robot.pin_v_index, 5 + np.arange(nj)] = 1.0
            fp, Jf = [], []
            for f in robot.foot_frame_ids:
                fp.append(data.oMf[f].translation.copy())
                Jf.append(pin.getFrameJacobian(m, data, f, pin.LOCAL_WORLD_ALIGNED)[:3] @ dv_dx)
            cache.clear()
            cache[key] = (np.array(fp), np.array(Jf), com, Jcom_v @ dv_dx)
        return cache[key]

    def objective(x):
        fp = kin(x)[0]
        e = fp[swing] - target
        return w_reach * e @ e + x[3] ** 2 + x[4] ** 2 + w_posture * np.sum((x[5:] - q_posture_ref) ** 2)

    def objective_grad(x):
        fp, Jf = kin(x)[:2]
        g = 2 * w_reach * (fp[swing] - target) @ Jf[swing]
        g[3:5] += 2 * x[3:5]
        g[5:] += 2 * w_posture * (x[5:] - q_posture_ref)
        return g

    def eq(x):
        return (kin(x)[0][stance] - feet).ravel()

    def eq_jac(x):
        return kin(x)[1][stance].reshape(-1, len(x))

    def ineq(x):
        com = kin(x)[2]
        margins = np.einsum("ij,ij->i", normals, com[:2] - points) - margin_m
        return np.concatenate([margins, knee_sign * x[5 + knee_idx] - knee_min_rad])

    def ineq_jac(x):
        Jc = kin(x)[3]
        Jk = np.zeros((len(knee_idx), len(x)))
        Jk[np.arange(len(knee_idx)), 5 + knee_idx] = knee_sign
        return np.vstack([normals @ Jc[:2], Jk])

    R0 = pin.Quaternion(q_init[6], q_init[3], q_init[4], q_init[5]).toRotationMatrix()
    rpy0 = pin.rpy.matrixToRpy(R0)
    # joints within half a turn of zero (the URDF allows several turns: a wrapped joint is no pose),
    # knees bent the nominal way by knee_min .. pi - 0.3 (folded no further than the shank allows)
    jlo = np.maximum(robot.joint_lower_rad, -np.pi)
    jhi = np.minimum(robot.joint_upper_rad, np.pi)
    bend = np.array([knee_min_rad, np.pi - 0.3])
    jlo[knee_idx] = np.where(knee_sign > 0, bend[0], -bend[1])
    jhi[knee_idx] = np.where(knee_sign > 0, bend[1], -bend[0])
    lo = np.concatenate([[-np.inf] * 3, [-tilt_max_rad] * 2, jlo])
    hi = np.concatenate([[np.inf] * 3, [tilt_max_rad] * 2, jhi])
    x0 = np.clip(np.concatenate([q_init[:3], rpy0[:2], q_init[robot.pin_q_index]]), lo, hi)
    # Start the swing leg stretched toward the target (hip flexion on a grid, knee at its least bend):
    # from a folded leg the reach cost alone leads SLSQP into a folded local minimum.
    hfe_j = robot.joint_names.index(spec.hip_flexion_joint(spec.swing_leg))
    knee_j = robot.joint_names.index(spec.knee_joint(spec.swing_leg))
    x_str = x0.copy()
    x_str[5 + knee_j] = knee_sign[swing] * knee_min_rad
    best = (np.linalg.norm(kin(x0)[0][swing] - target), x0)
    for a in np.linspace(jlo[hfe_j], jhi[hfe_j], 37):
        x_str[5 + hfe_j] = a
        d = np.linalg.norm(kin(x_str)[0][swing] - target)
        if d < best[0]:
            best = (d, x_str.copy())
    x0 = best[1]
    res = minimize(
        objective,
        x0,
        jac=objective_grad,
        method="SLSQP",
        bounds=list(zip(lo, hi, strict=True)),
        constraints=[{"type": "eq", "fun": eq, "jac": eq_jac}, {"type": "ineq", "fun": ineq, "jac": ineq_jac}],
        options={"maxiter": max_iter, "ftol": 1e-10},
    )
    x = res.x
    q = q_of(x)
    fp, _, com, _ = kin(x)
    stance_err = float(np.max(np.abs(eq(x))))
    ok = bool(np.isfinite(x).all() and stance_err < 1e-4 and ineq(x).min() > -1e-4)
    return ReachPose(
        q_pin=q,
        joint_pos_rad=x[5:].copy(),
        base_pos_world=x[:3].copy(),
        rotation_base_to_world=pin.rpy.rpyToMatrix(x[3], x[4], yaw_rad),
        com_world=com.copy(),
        com_margin_m=float(support_margin(com[:2], tri)),
        hip_world=data.oMi[hfe].translation.copy(),
        swing_foot_world=fp[swing].copy(),
        reach_error_m=float(np.linalg.norm(fp[swing] - target)),
        stance_error_m=stance_err,
        success=ok,
    )


class HighReach:
    """The mode's state in one ``wbc_qp`` episode: off until a target leaves the level-base reach ball,
    then the planned poses and the min-jerk ramps of the base references toward them.

    The references are a vector ``[roll, pitch, base z, CoM x y, hip x y z, joints]``; each plan adds a
    min-jerk ramp of ``high_reach_ramp_s`` from the previous plan's vector to its own, so a re-plan while
    a ramp is under way bends the references smoothly instead of restarting them from rest.

    ``ctrl`` is the ``WbcQPController`` (its plan from ``_begin``: ``hip_world``, ``rotation_ref``,
    ``base_z_ref``, ``com_ref_xy``, ``stance_joint_pos``; its settings ``cfg.high_reach_*``)."""

    def __init__(self, ctrl):
        self.ctrl = ctrl
        self.active = False
        self.pose: ReachPose | None = None
        self.last_pose: ReachPose | None = None  # the last solve, good or not
        self.target_planned: np.ndarray | None = None
        self.ramps: list[tuple[float, np.ndarray]] = []  # (start time s, vector increment)
        self.n_plans = 0
        R = ctrl.rotation_ref
        self.yaw = float(np.arctan2(R[1, 0], R[0, 0]))

    @property
    def engaged(self) -> bool:
        """A pose is planned and the references ramp to it."""
        return self.pose is not None

    def triggers(self, target_world: np.ndarray) -> bool:
        """The target is out of the level-base reach ball and above the hip (by ``high_reach_above_hip_m``)."""
        c = self.ctrl
        d = np.asarray(target_world, float) - c.hip_world
        return bool(np.linalg.norm(d) > c.cfg.reach_radius_m and d[2] > c.cfg.high_reach_above_hip_m)

    def _vector(self, roll, pitch, z, com_xy, hip, joints) -> np.ndarray:
        return np.concatenate([[roll, pitch, z], com_xy, hip, joints])

    def update(self, state, target_world: np.ndarray, common: dict) -> tuple[dict, np.ndarray, float]:
        """(task references, reach-ball centre (3,) m, radius m) for this step; ``common`` untouched while off."""
        c, cfg = self.ctrl, self.ctrl.cfg
        target = np.asarray(target_world, float)
        if not self.active:
            if not self.triggers(target):
                return common, c.hip_world, cfg.reach_radius_m
            self.active = True
            # the level base's references, from which the first ramp starts
            self.v_level = self._vector(0.0, 0.0, c.base_z_ref, c.com_ref_xy, c.hip_world, c.stance_joint_pos)
        # Once on, the mode stays on for the episode (the base does not drop back under a pressing foot);
        # the pose is re-planned when the target has moved on.
        if self.target_planned is None or np.linalg.norm(target - self.target_planned) > cfg.high_reach_replan_m:
            self._plan(state, target)
        if self.pose is None:  # no pose keeps the stance feet and the CoM margin: the level base, as before
            return common, c.hip_world, cfg.reach_radius_m
        v, dv = self.v_level.copy(), np.zeros_like(self.v_level)
        for t_k, inc in self.ramps:
            sk, dsk, _ = min_jerk((state.time_s - t_k) / cfg.high_reach_ramp_s)
            v += sk * inc
            dv += dsk / cfg.high_reach_ramp_s * inc
        out = dict(common)
        out["rotation_ref"] = pin.rpy.rpyToMatrix(v[0], v[1], self.yaw)
        out["base_z_m"] = float(v[2])
        out["com_xy"] = v[3:5].copy()
        out["com_vel_xy"] = dv[3:5].copy()
        out["posture_pin"] = joint_vector_pin(c.robot, v[8:])
        p = self.pose
        # the ball the planned leg spans: its hip-foot distance + 1 cm, at least the level one (the target
        # may have moved up to high_reach_replan_m since the plan; plans that fall short are not used)
        radius = max(cfg.reach_radius_m, float(np.linalg.norm(p.swing_foot_world - p.hip_world)) + 0.01)
        return out, v[5:8].copy(), radius

    def solve(self, state, target: np.ndarray) -> ReachPose:
        """The reach pose for ``target`` on the feet of ``state``, with this mode's settings (from the
        last planned pose, else from the current configuration)."""
        c, cfg = self.ctrl, self.ctrl.cfg
        return solve_reach_pose(
            c.robot,
            state.foot_pos_world,
            self.yaw,
            target,
            c.pin_q(state) if self.pose is None else self.pose.q_pin,
            c.stance_joint_pos,
            margin_m=cfg.com_hard_margin_m + cfg.high_reach_extra_margin_m,
            knee_min_rad=cfg.high_reach_knee_min_rad,
            tilt_max_rad=cfg.high_reach_tilt_max_rad,
        )

    def usable(self, pose: ReachPose) -> bool:
        """The solve converged and the foot reaches within ``high_reach_max_error_m``.

        A pose that falls short of the target is a compromise at the tilt bounds, which the robot
        does not hold (a 1.3 m target ahead: roll 28 deg, pitch 18 deg, base collapsed): such a
        target stays with the level base and its clamp, as without the mode."""
        return bool(pose.success and pose.reach_error_m <= self.ctrl.cfg.high_reach_max_error_m)

    def _plan(self, state, target: np.ndarray) -> None:
        self.target_planned = target.copy()
        self.n_plans += 1
        pose = self.solve(state, target)
        self.last_pose = pose
        if not self.usable(pose):
            return  # keep the last good plan (or none)
        rpy = pin.rpy.matrixToRpy(pose.rotation_base_to_world)
        v = self._vector(rpy[0], rpy[1], pose.base_pos_world[2], pose.com_world[:2], pose.hip_world, pose.joint_pos_rad)
        v_prev = self.v_level + sum((inc for _, inc in self.ramps), np.zeros_like(self.v_level))
        self.ramps.append((state.time_s, v - v_prev))
        self.pose = pose
