"""``placo_wbik``: whole-body inverse kinematics with placo, joint targets to the PD.

placo's ``KinematicsSolver`` on the same URDF (floating base free):

- the three stance feet's positions: hard tasks, fixed where the feet stand;
- CoM ground projection inside the stance feet's triangle with a margin: hard
  (``add_com_polygon_constraint``);
- joint limits (and joint velocity limits, so one step never jumps);
- the swing foot's position: soft task toward a reference that follows the
  target through a critically damped filter;
- base orientation (level, heading held) and the three-leg stance posture:
  weak soft tasks that pick one of the many solutions.

The IK integrates its own planned configuration (``solve(True)`` once per
50 Hz control step); the planned joint angles and their rate go to the PD,
plus the static gravity feed-forward of the planned posture on the three
stance feet. Two small closed-loop additions (both off in ``placo_wbik:pure``):
extra joint damping in the feed-forward (the PD alone lets a three-leg stance
rock by ~2 cm) and an integral of the measured foot error added to the IK
target once the reference has settled (removes the PD's static sag).
Before that, ``pedibench.control.stance.stance_transition`` shifts the CoM onto three
legs and lifts the swing foot (1 s), ending at the posture the IK starts from.

Every name, size and limit comes from the robot model and spec. The config's
lengths and gains are ANYmal C's, scaled to the robot by ``for_robot`` (lengths
by the spec's ``length_scale``, the extra damping by ``mass_scale * length_scale**2``,
both exactly 1 for ANYmal C).

The IK works in a "nominal" frame: the control frame with its origin moved
down by the nominal base height, so the stance feet sit at their nominal
positions and the ground is at z = 0. ``stance_workspace`` uses the same
frame to say which control-frame targets a statically stable stance reaches.

placo's model is built from the same URDF (visuals and mesh collisions stripped,
since placo would try to load the mesh files); its joint order and quaternion
convention are Pinocchio's, and joints are mapped by name.
"""

from __future__ import annotations

import functools
import re
import time
from dataclasses import dataclass, fields, replace

import numpy as np
import pinocchio as pin

from pedibench.control.landing import Landing
from pedibench.control.stance import (
    FootholdTransition,
    StanceTransition,
    ThreeLegStance,
    stance_transition,
    stance_transition_from,
    support_margin,
    three_leg_stance,
)
from pedibench.control.stand import static_stance_torques
from pedibench.core.errors import PedibenchError, check_target
from pedibench.core.frames import ControlFrame, Frame
from pedibench.core.state import JointCommand, RobotState, quat_to_rotation
from pedibench.robots.model import RobotModel
from pedibench.robots.spec import DEFAULT_ROBOT, RobotSpec


@dataclass(frozen=True)
class PlacoWbikConfig:
    com_margin_m: float = 0.08  # hard: CoM projection at least this far inside the triangle
    stance_margin_m: float = 0.10  # CoM margin of the three-leg posture the IK starts from
    swing_weight: float = 1.0
    base_orientation_weight: float = 0.1
    posture_weight: float = 1e-3
    joint_vel_limit_rad_s: float = 3.0  # IK step limit (placo velocity limits over dt)
    swing_ref_omega_rad_s: float = 6.0  # bandwidth of the swing reference filter
    gravity_ff: bool = True
    # Extra joint damping (Nm s/rad) in the feed-forward, on top of the PD's kd: a PD-held
    # three-leg stance rocks by ~2 cm at kd = 10 (measured, even with a fixed posture).
    extra_damping_nm_s_per_rad: float = 8.0
    # Outer loop on the measured foot: the IK target is offset by the integral of the measured
    # error (1/s), once the reference has settled, to remove the PD's static sag. 0 = pure IK.
    foot_integral_gain_per_s: float = 2.0
    foot_integral_max_m: float = 0.05
    integral_plan_tol_m: float = 0.01  # integrate only while the plan itself is this close to its goal
    unreachable_tol_m: float = 0.02  # planned foot farther than this from a settled target: "unreachable"
    control_dt_s: float = 0.02
    base_height_weight: float = 0.0  # soft: base height at the three-leg stance's (0: off)
    knee_min_bend_rad: float = 0.05  # knees keep their bend direction (never straight or flipped)
    swing_knee_min_bend_rad: float = 0.05
    reach_radius_m: float = 0.65  # swing goal kept within this distance of the nominal hip (HFE)
    swing_min_height_m: float = 0.03  # swing goal at least this far above the ground
    # ... and at most this far above the hip: higher plans tip the PD-held robot (measured: most
    # falls in a dense workspace sweep were targets > 0.2 m above the base)
    swing_max_above_hip_m: float = 0.1
    torque_margin: float = 0.8  # plan steps whose static torques exceed this fraction of the limit are refused
    settled_goal_m: float = 0.02  # the foot integral runs once the reference is this close to the goal
    warm_start_m: float = 0.15  # stance_workspace: warm-start from the previous target if this close


def for_robot(cfg: PlacoWbikConfig, spec: RobotSpec) -> PlacoWbikConfig:
    """``cfg`` (written for ANYmal C) scaled to ``spec``'s robot: every ``_m`` field by ``length_scale``,
    the extra joint damping by ``mass_scale * length_scale**2`` (torque per joint speed of a similar robot)."""
    L = spec.length_scale
    out = {f.name: getattr(cfg, f.name) * L for f in fields(cfg) if f.name.endswith("_m")}
    out["extra_damping_nm_s_per_rad"] = cfg.extra_damping_nm_s_per_rad * (spec.mass_scale * L * L)
    return replace(cfg, **out)


@functools.cache
def _urdf_without_visuals(path: str) -> str:
    """The URDF without visuals and without mesh collisions: placo would try to load the mesh files
    (``package://`` paths it cannot resolve), and it ignores collisions anyway (``ignore_collisions``)."""
    text = re.sub(r"<visual\b.*?</visual>", "", open(path).read(), flags=re.S)
    return re.sub(r"<collision\b(?:(?!</collision>).)*?<mesh\b.*?</collision>", "", text, flags=re.S)


def placo_robot(robot: RobotModel):
    """A fresh ``placo.RobotWrapper`` of ``robot``'s URDF (collisions ignored, visuals stripped)."""
    import placo

    rw = placo.RobotWrapper(
        str(robot.urdf_path.parent), placo.Flags.ignore_collisions, _urdf_without_visuals(str(robot.urdf_path))
    )
    missing = [n for n in robot.joint_names if not rw.model.existJointName(n)]
    if missing:
        raise PedibenchError(f"placo model of {robot.spec.name} lacks joints {missing}")
    return rw


class _Ik:
    """One placo solver: three hard stance feet, hard CoM polygon, soft swing foot, weak base and posture.

    ``cfg`` is in the robot's own units (``for_robot`` applied)."""

    def __init__(self, robot: RobotModel, cfg: PlacoWbikConfig, dt_s: float):
        import placo

        self.robot, self.cfg = robot, cfg
        self.rw = placo_robot(robot)
        m = self.rw.model
        # placo q index of each pedibench joint, by name (placo's model is a Pinocchio model)
        self.q_index = np.array([m.joints[m.getJointId(n)].idx_q for n in robot.joint_names])
        spec = robot.spec
        self.swing = spec.swing_index
        self.stance = spec.stance_indices
        st = three_leg_stance(robot, margin_m=cfg.stance_margin_m)
        self.q_start = self._to_placo_q(st.q_pin)
        self.swing_start = st.swing_foot_world.copy()
        feet = robot.foot_positions(robot.nominal_pin_q())
        self.stance_feet = feet[list(self.stance)]
        self.triangle_xy = self.stance_feet[:, :2].copy()
        s = placo.KinematicsSolver(self.rw)
        self.feet_tasks = []
        for k, leg in enumerate(self.stance):
            t = s.add_position_task(spec.foot_frames[leg], self.stance_feet[k].copy())
            t.configure(spec.foot_frames[leg], "hard", 1.0)
            self.feet_tasks.append(t)
        self.swing_task = s.add_position_task(spec.foot_frames[self.swing], self.swing_start.copy())
        self.swing_task.configure("swing", "soft", cfg.swing_weight)
        self.com = s.add_com_polygon_constraint(_clockwise(self.triangle_xy), cfg.com_margin_m)
        self.com.configure("com", "hard")
        self.base_z = None
        if cfg.base_height_weight > 0:
            self.base_z = s.add_position_task("base", st.base_pos_world.copy())
            self.base_z.mask.set_axises("z")
            self.base_z.configure("base_height", "soft", cfg.base_height_weight)
        for i, name in enumerate(robot.joint_names):
            if spec.is_knee_joint(name):
                bend = (
                    cfg.swing_knee_min_bend_rad
                    if i in spec.leg_joint_indices(spec.swing_leg)
                    else cfg.knee_min_bend_rad
                )
                lo, hi = robot.joint_lower_rad[i], robot.joint_upper_rad[i]
                if robot.nominal_joint_pos_rad[i] < 0:
                    self.rw.set_joint_limits(name, lo, min(hi, -bend))
                else:
                    self.rw.set_joint_limits(name, max(lo, bend), hi)
        self.orientation = s.add_orientation_task("base", np.eye(3))
        self.orientation.configure("base_orientation", "soft", cfg.base_orientation_weight)
        self.posture = s.add_joints_task()
        self.posture.set_joints({n: float(v) for n, v in zip(robot.joint_names, st.joint_pos_rad, strict=True)})
        self.posture.configure("posture", "soft", cfg.posture_weight)
        s.enable_joint_limits(True)
        self.rw.set_velocity_limits(cfg.joint_vel_limit_rad_s)
        s.enable_velocity_limits(True)
        s.dt = dt_s
        self.solver = s
        self.set_q(self.q_start)

    def plant(self, st: ThreeLegStance) -> None:
        """Stand the solver on ``st``'s feet (world frame): stance tasks, CoM polygon, posture, start."""
        self.stance_feet = st.stance_feet_world.copy()
        self.triangle_xy = self.stance_feet[:, :2].copy()
        for task, foot in zip(self.feet_tasks, self.stance_feet, strict=True):
            task.target_world = foot.copy()
        self.com.polygon = _clockwise(self.triangle_xy)
        self.orientation.R_world_frame = quat_to_rotation(st.base_quat_wxyz)
        self.posture.set_joints({n: float(v) for n, v in zip(self.robot.joint_names, st.joint_pos_rad, strict=True)})
        if self.base_z is not None:
            self.base_z.target_world = st.base_pos_world.copy()
        self.q_start = self._to_placo_q(st.q_pin)
        self.swing_start = st.swing_foot_world.copy()
        self.set_q(self.q_start)

    def _to_placo_q(self, q_pin: np.ndarray) -> np.ndarray:
        q = np.zeros(self.rw.model.nq)
        q[:7] = q_pin[:7]
        q[self.q_index] = self.robot.joints_from_pin_q(q_pin)
        return q

    def set_q(self, q: np.ndarray) -> None:
        self.rw.state.q = np.asarray(q, float).copy()
        self.rw.update_kinematics()

    def step(self, swing_target: np.ndarray, n: int = 1) -> None:
        self.swing_task.target_world = np.asarray(swing_target, float)
        for _ in range(n):
            self.solver.solve(True)
            self.rw.update_kinematics()

    @property
    def q(self) -> np.ndarray:
        return np.asarray(self.rw.state.q).copy()

    def joints(self) -> np.ndarray:
        return self.q[self.q_index]

    def pin_q(self) -> np.ndarray:
        """The planned configuration in ``robot.pin_model``'s layout."""
        q = self.q
        out = np.zeros(self.robot.pin_model.nq)
        out[:7] = q[:7]
        out[self.robot.pin_q_index] = q[self.q_index]
        return out

    def frame_pos(self, leg: int) -> np.ndarray:
        return np.asarray(self.rw.get_T_world_frame(self.robot.spec.foot_frames[leg]))[:3, 3].copy()

    def stance_ok(self, tol_foot_m: float = 1e-3) -> bool:
        """Stance feet where they stand, CoM inside with the margin, joints and static torques within limits."""
        feet = np.array([self.frame_pos(leg) for leg in self.stance])
        if np.abs(feet - self.stance_feet).max() > tol_foot_m:
            return False
        com = np.asarray(self.rw.com_world())
        if support_margin(com[:2], self.triangle_xy) < self.cfg.com_margin_m - 1e-3:
            return False
        j = self.joints()
        lo, hi = self.rw.model.lowerPositionLimit[self.q_index], self.rw.model.upperPositionLimit[self.q_index]
        if not (np.all(j >= lo - 1e-6) and np.all(j <= hi + 1e-6)):
            return False
        tau = static_stance_torques(self.robot, self.pin_q(), self.stance)
        return bool(np.all(np.abs(tau) <= self.robot.effort_limit_nm))


class PlacoWbikController:
    """The ``placo_wbik`` controller; targets (3,) m in the CONTROL frame."""

    name = "placo_wbik"
    target_frame = Frame.CONTROL

    def __init__(self, robot: RobotModel, cfg: PlacoWbikConfig | None = None):
        self.robot = robot
        self.cfg = for_robot(cfg or PlacoWbikConfig(), robot.spec)
        self.control_dt_s: float | None = self.cfg.control_dt_s
        self.transition: StanceTransition | FootholdTransition = stance_transition(
            robot, margin_m=self.cfg.stance_margin_m
        )
        self.ik = _Ik(robot, self.cfg, self.cfg.control_dt_s)
        self.landing = Landing(robot)
        self.solve_times_s: list[float] = []
        self._reset_done = False

    def reset(self, robot: RobotModel, state: RobotState) -> None:
        self.frame = ControlFrame.lock(state)
        self.landing.reset(state)
        self._t_transition_s: float | None = None
        self.solve_times_s = []  # per episode
        self._reset_done = True

    def _plan_stance(self, state: RobotState) -> None:
        """Transition and IK start on the feet where they landed; the IK works in the world frame."""
        self.transition, st = stance_transition_from(
            self.robot, state, self.landing.q_hold_rad, margin_m=self.cfg.stance_margin_m
        )
        self.ik.plant(st)
        self.swing_p = self.ik.swing_start.copy()
        self.swing_v = np.zeros(3)
        self.q_prev: np.ndarray | None = None
        self.bias = np.zeros(3)
        self.ground_z = float(st.stance_feet_world[:, 2].mean())
        r = self.robot
        data = r.pin_model.createData()
        pin.forwardKinematics(r.pin_model, data, st.q_pin)
        self.hip_world = data.oMi[r.pin_model.getJointId(r.spec.hip_flexion_joint(r.spec.swing_leg))].translation.copy()
        self._t_transition_s = state.time_s

    def clamp_target(self, target_world: np.ndarray) -> np.ndarray:
        """The swing goal (world): above the stance feet and within a reach ball around the swing hip (flexion joint).

        Without it a far target drives the plan to a stretched leg and a base shifted far
        forward, kinematically valid but not something the PD-held robot can follow.
        """
        p = np.array(target_world, float)
        z_lo = self.ground_z + self.cfg.swing_min_height_m
        p[2] = min(max(p[2], z_lo), self.hip_world[2] + self.cfg.swing_max_above_hip_m)
        d = p - self.hip_world
        n = np.linalg.norm(d)
        if n > self.cfg.reach_radius_m:
            p = self.hip_world + d * (self.cfg.reach_radius_m / n)
        return p

    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand:
        if not self._reset_done:
            raise PedibenchError("placo_wbik: compute() called before reset()")
        target_nominal = self.frame.to_world(check_target(target))  # the IK works in the world frame
        if self._t_transition_s is None:
            cmd = self.landing.command(state)
            if not self.landing.done:
                return replace(cmd, info={"phase": "landing", "unreachable": False})
            self._plan_stance(state)
        assert self._t_transition_s is not None
        t = state.time_s - self._t_transition_s
        tr = self.transition
        if t < tr.duration_s:
            q, tau_shift = tr.at(t)
            return JointCommand(
                joint_pos_target_rad=q, torque_ff_nm=tau_shift, info={"phase": "shift", "unreachable": False}
            )
        dt = self.cfg.control_dt_s
        w = self.cfg.swing_ref_omega_rad_s
        goal = self.clamp_target(target_nominal)
        for _ in range(4):  # the reference filter, in sub-steps for accuracy
            acc = w * w * (goal - self.swing_p) - 2 * w * self.swing_v
            self.swing_v = self.swing_v + dt / 4 * acc
            self.swing_p = self.swing_p + dt / 4 * self.swing_v
        ki = self.cfg.foot_integral_gain_per_s
        plan_residual = np.linalg.norm(self.ik.frame_pos(self.ik.swing) - (self.swing_p + self.bias))
        # integrate only what the plan achieves but the robot does not: with an unreachable
        # target the plan itself falls short, and a growing bias would drive it to extremes
        if (
            ki
            and np.linalg.norm(self.swing_p - goal) < self.cfg.settled_goal_m
            and plan_residual < self.cfg.integral_plan_tol_m
        ):
            foot = state.foot_pos_world[self.ik.swing]
            self.bias = self.bias + ki * dt * (goal - foot)
            n = np.linalg.norm(self.bias)
            if n > self.cfg.foot_integral_max_m:
                self.bias *= self.cfg.foot_integral_max_m / n
        t_start = time.perf_counter()
        q_before = self.ik.q
        self.ik.step(self.swing_p + self.bias)
        self.solve_times_s.append(time.perf_counter() - t_start)
        # placo's IK knows no torques: a plan step into a posture whose static torques exceed the
        # limit (crouched, or a leg held out overhead) is refused and the previous plan kept
        tau_static = static_stance_torques(self.robot, self.ik.pin_q(), self.ik.stance)
        torque_limited = bool(np.any(np.abs(tau_static) > self.cfg.torque_margin * self.robot.effort_limit_nm))
        if torque_limited:
            self.ik.set_q(q_before)
            tau_static = static_stance_torques(self.robot, self.ik.pin_q(), self.ik.stance)
        q_plan = self.ik.joints()
        qd = np.zeros(self.robot.spec.n_joints) if self.q_prev is None else (q_plan - self.q_prev) / dt
        self.q_prev = q_plan
        tau = tau_static if self.cfg.gravity_ff else None
        if self.cfg.extra_damping_nm_s_per_rad:
            damp = -self.cfg.extra_damping_nm_s_per_rad * (state.joint_vel_rad_s - qd)
            tau = damp if tau is None else tau + damp
        residual = float(np.linalg.norm(self.ik.frame_pos(self.ik.swing) - (goal + self.bias)))
        settled = np.linalg.norm(self.swing_p - goal) < 1e-3
        clamped = np.linalg.norm(goal - target_nominal) > 1e-3
        return JointCommand(
            joint_pos_target_rad=q_plan,
            joint_vel_target_rad_s=qd,
            torque_ff_nm=tau,
            info={
                "phase": "swing",
                "ik_residual_m": residual,
                "unreachable": bool(clamped or torque_limited or (settled and residual > self.cfg.unreachable_tol_m)),
                "torque_limited": torque_limited,
            },
        )


def make_placo_wbik(robot: RobotModel, arg: str | None = None) -> PlacoWbikController:
    """Factory: ``placo_wbik`` (IK + foot-error integral + extra damping) or ``placo_wbik:pure`` (IK only)."""
    if arg is None:
        return PlacoWbikController(robot)
    if arg == "pure":
        cfg = PlacoWbikConfig(extra_damping_nm_s_per_rad=0.0, foot_integral_gain_per_s=0.0)
        ctrl = PlacoWbikController(robot, cfg)
        ctrl.name = "placo_wbik:pure"
        return ctrl
    raise PedibenchError(f"placo_wbik argument {arg!r}; valid: pure")


def _clockwise(triangle_xy: np.ndarray) -> np.ndarray:
    """The triangle (3, 2) with its vertices clockwise, as placo's polygon constraint wants them."""
    tri = np.asarray(triangle_xy, float)
    area2 = np.sum(tri[:, 0] * np.roll(tri[:, 1], -1) - np.roll(tri[:, 0], -1) * tri[:, 1])
    return tri.copy() if area2 < 0 else tri[::-1].copy()


def _greedy_order(points: np.ndarray) -> np.ndarray:
    """Visit order of ``points`` (N, 3) by nearest neighbour, so each solve warm-starts from a close one."""
    n = len(points)
    left = np.ones(n, bool)
    order = np.empty(n, int)
    cur = int(np.argmin(points[:, 0]))
    for k in range(n):
        order[k] = cur
        left[cur] = False
        if k + 1 < n:
            d = np.linalg.norm(points - points[cur], axis=1)
            d[~left] = np.inf
            cur = int(np.argmin(d))
    return order


def stance_workspace(
    robot: RobotModel,
    targets_control: np.ndarray,
    tol_m: float = 0.05,
    max_iters: int = 40,
    cfg: PlacoWbikConfig | None = None,
    return_residuals: bool = False,
):
    """(N,) bool: whether a statically stable stance configuration puts the swing foot within ``tol_m`` of
    each target.

    Targets (N, 3) m are in the control frame of a robot started at the nominal
    stance (``Simulator.reset()``). Stable means: the stance feet at their nominal
    positions, CoM projection inside their triangle with ``cfg.com_margin_m``,
    joints within limits (self-collision is not checked). Targets are visited
    in nearest-neighbour order; each solve starts from the previous solution
    when that one was stable and near, else from the three-leg stance, and runs
    at most ``max_iters`` placo steps. With ``return_residuals`` also returns the
    (N,) kinematic residuals in m. ``cfg`` is for ANYmal C, scaled by ``for_robot``.
    """
    cfg = for_robot(cfg or PlacoWbikConfig(), robot.spec)
    targets = np.atleast_2d(np.asarray(targets_control, float))
    if targets.ndim != 2 or targets.shape[1] != 3 or not np.all(np.isfinite(targets)):
        raise PedibenchError(f"targets_control must be finite (N, 3), got shape {targets.shape}")
    # a larger step limit than the controller's: only the end configuration matters here
    ik = _Ik(robot, PlacoWbikConfig(**{**cfg.__dict__, "joint_vel_limit_rad_s": 7.5}), 0.02)
    offset = np.array([0.0, 0.0, robot.nominal_base_height_m])
    ok = np.zeros(len(targets), bool)
    residual = np.full(len(targets), np.inf)
    prev_q, prev_target = None, None
    for i in _greedy_order(targets):
        tgt = targets[i] + offset
        if prev_q is not None and np.linalg.norm(tgt - prev_target) < cfg.warm_start_m:
            ik.set_q(prev_q)
        else:
            ik.set_q(ik.q_start)
        last = None
        for _ in range(max_iters):
            ik.step(tgt)
            p = ik.frame_pos(ik.swing)
            if last is not None and np.linalg.norm(p - last) < 1e-5:
                break
            last = p
        residual[i] = float(np.linalg.norm(ik.frame_pos(ik.swing) - tgt))
        stable = ik.stance_ok()
        ok[i] = stable and residual[i] <= tol_m
        if stable:
            prev_q, prev_target = ik.q, tgt
        else:
            prev_q = None
    return (ok, residual) if return_residuals else ok


def bench(quick: bool = True, robot: str = DEFAULT_ROBOT) -> dict[str, float]:
    """``placo_wbik_solve_ms_median``: one placo IK step (solve + kinematics update) per control step, ms."""
    from pedibench.robots.model import load_robot

    model = load_robot(robot)
    L = model.spec.length_scale  # the boxes below are ANYmal C's
    ik = _Ik(model, for_robot(PlacoWbikConfig(), model.spec), 0.02)
    rng = np.random.default_rng(0)
    offset = np.array([0.0, 0.0, model.nominal_base_height_m])
    times = []
    n_targets = 10 if quick else 50
    for _ in range(n_targets):
        tgt = rng.uniform(np.array([0.45, -0.45, -0.35]) * L, np.array([0.75, -0.05, -0.15]) * L) + offset
        ik.set_q(ik.q_start)
        for _ in range(25):
            t0 = time.perf_counter()
            ik.step(tgt)
            times.append(time.perf_counter() - t0)
    out = {"placo_wbik_solve_ms_median": float(1e3 * np.median(times))}
    t0 = time.perf_counter()
    lo, hi = np.array([0.3, -0.6, -0.45]) * L, np.array([0.9, 0.1, 0.0]) * L
    stance_workspace(model, rng.uniform(lo, hi, (100 if quick else 1000, 3)))
    out["placo_wbik_workspace_ms_per_target"] = float(1e3 * (time.perf_counter() - t0) / (100 if quick else 1000))
    return out


__all__ = [
    "PlacoWbikConfig",
    "PlacoWbikController",
    "for_robot",
    "make_placo_wbik",
    "placo_robot",
    "stance_workspace",
    "bench",
]
