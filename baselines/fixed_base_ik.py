"""``fixed_base_ik``: the paper's fixed-base inverse-kinematics baseline.

The swing leg's (``RobotSpec.swing_leg``) three joints are solved by damped
least squares (DLS) with the base taken as fixed; the three stance legs hold
their angles. Nothing here is robot-specific: the chain, limits and stance
sizes come from the robot model and spec.

How a fixed-base baseline can run on a floating robot at all
------------------------------------------------------------
Lifting the swing foot from the nominal stance tips the robot over the
diagonal of its neighbours. So the controller first moves
(``StanceTransition``, ~1 s: shift the CoM over the stance feet's triangle
with four feet down, then lift the swing foot by the spec's
``stance_lift_m``) into ``pedibench.control.stance.three_leg_stance``, whose CoM
projection has the spec's ``stance_margin_m`` inside the support triangle. From then on the base is *assumed* to
stay at that posture's base pose ("fixed base"): the IK is solved in that
pose's base frame, and the measured base pose is never fed back.

Frames: the controller declares ``target_frame = Frame.CONTROL`` (origin =
base position at episode start, x = heading, z up). The stance posture is
solved from the nominal pose at the origin, and is level with zero yaw, so
its base pose in the control frame is the pure translation
``stance.base_pos_world - (0, 0, nominal_base_height_m)``; a control-frame
target minus that offset is the target in the stance base frame.

IK (``leg_ik.py``): the leg chain is taken from the Pinocchio model (joint placements, axes,
foot frame) and rewritten so that every joint turns about its local z axis;
the foot position and its 3x3 Jacobian then cost ~150 float operations. A
scalar pure-Python version serves ``compute`` (numpy's per-call overhead
dominates at this size) and a numpy version vectorised over targets serves
``kinematic_workspace``. Both are tested against Pinocchio. Joint limits are
the URDF ones, with the hip flexion kept in [-pi, pi] and the knee kept on the
stance knee's side of straight (no knee flip through the singularity); each DLS step is
clamped to them. On an unreachable target DLS converges to the closest
reachable point (the damped step vanishes where J^T e = 0); the command then
says ``info["unreachable"] = True`` with the residual.

Commands: PD joint targets; the swing-leg target moves toward the IK solution
at <= ``max_joint_speed_rad_s`` (a new far target would otherwise be a step
for the PD). ``joint_path`` says how: ``per_joint`` clips each joint's step
(the original limiter: each joint arrives on its own), ``straight`` scales the
whole step (a straight line in joint space, all joints arrive together).
``auto`` (default) keeps ``per_joint`` unless, for this robot, its paths from
the stance posture to the close-range box's targets take the swing foot below
the stance feet while ``straight`` ones do not (``choose_joint_path``): Go2's
knee, extending before its thigh has swung forward, would otherwise scrape the
foot along the ground and tip the robot; ANYmal C keeps ``per_joint``.
Feed-forward: ``static_stance_torques`` on the stance feet at the assumed
posture, refreshed when the swing command has moved by more than
``ff_refresh_rad``; it removes the ~1-2 cm sag the spec's PD (ANYmal C: kp = 400)
has under the leg's and body's weight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pedibench.control.landing import Landing
from pedibench.control.stance import (
    FootholdTransition,
    StanceTransition,
    ThreeLegStance,
    stance_transition,
    stance_transition_from,
    three_leg_stance,
)
from pedibench.control.stand import static_stance_torques
from pedibench.core.errors import PedibenchError, check_target
from pedibench.core.frames import ControlFrame, Frame
from pedibench.core.state import JointCommand, RobotState, quat_to_rotation
from pedibench.robots.model import RobotModel
from pedibench.robots.spec import DEFAULT_ROBOT, get_robot_spec

from .leg_ik import LegChain


@dataclass(frozen=True)
class FixedBaseIKConfig:
    lift_m: float | None = None  # stance posture: swing-foot lift, m (None: the spec's stance_lift_m)
    margin_m: float | None = None  # stance posture: CoM margin in the triangle, m (None: the spec's)
    damping_m: float = 0.01  # DLS damping lambda (J is in m/rad)
    tol_m: float = 1e-4  # stop iterating when the foot error is below this, m
    max_iters: int = 20  # DLS iterations per compute call (warm-started across calls)
    restart_iters: int = 25  # DLS iterations per seed of the multi-start on an unreachable target
    unreachable_tol_m: float = 0.005  # residual above this (after settling) flags the target unreachable, m
    max_joint_speed_rad_s: float = 2.0  # swing-leg command rate limit, rad/s
    ff_refresh_rad: float = 0.02  # recompute the gravity feed-forward after this much swing motion, rad
    control_dt_s: float = 0.02  # 50 Hz, as the paper's policy
    joint_path: str = "auto"  # rate-limited swing path: per_joint | straight | auto (see the module docstring)


# ----------------------------------------------------------------------------- controller
class FixedBaseIKController:
    """Landing, three-leg stance on the landed feet, then DLS on the swing leg in the stance base frame."""

    name = "fixed_base_ik"
    target_frame = Frame.CONTROL

    def __init__(self, robot: RobotModel, cfg: FixedBaseIKConfig = FixedBaseIKConfig()):
        self.cfg = cfg
        self.control_dt_s: float | None = cfg.control_dt_s
        self.robot = robot
        self.landing = Landing(robot)
        # The flat-ground posture: what the IK assumes until an episode has landed (and the oracle's).
        self.stance: ThreeLegStance = three_leg_stance(robot, cfg.lift_m, cfg.margin_m)
        self.transition: StanceTransition | FootholdTransition = stance_transition(robot, cfg.lift_m, cfg.margin_m)
        self.swing_idx = list(robot.spec.leg_joint_indices(robot.spec.swing_leg))
        self.chain = LegChain.from_pinocchio(robot, robot.spec.swing_leg, self.stance.joint_pos_rad[self.swing_idx])
        self._scalar = self.chain.scalar()
        grid = [np.linspace(lo, hi, 4)[1:3] for lo, hi in zip(self.chain.lower_rad, self.chain.upper_rad, strict=True)]
        seeds = np.array(np.meshgrid(*grid, indexing="ij")).reshape(3, -1).T  # (8, 3) spread over the IK limits
        self._seeds = [tuple(map(float, x)) for x in seeds]
        self._restart_target: tuple[float, float, float] | None = None
        self._next_seed = 0
        # stance base pose in the control frame; for the flat posture a pure translation (see docstring)
        self.stance_base_in_control = self.stance.base_pos_world - np.array([0.0, 0.0, robot.nominal_base_height_m])
        self._stance_rotation_in_control = np.eye(3)
        self.joint_path = _chosen_joint_path(self) if cfg.joint_path == "auto" else cfg.joint_path
        if self.joint_path not in JOINT_PATHS:
            raise PedibenchError(f"fixed_base_ik joint_path {self.joint_path!r}; valid: {', '.join(JOINT_PATHS)}, auto")
        self._t0_s = 0.0
        self._t_transition_s: float | None = None
        self._start_posture()

    def _start_posture(self) -> None:
        self._q_ik = tuple(map(float, self.stance.joint_pos_rad[self.swing_idx]))
        self._q_cmd = self.stance.joint_pos_rad.copy()
        self._tau_ff = self.transition.tau_stance_nm.copy()
        self._q_ff = self._q_cmd[self.swing_idx].copy()

    def reset(self, robot: RobotModel, state: RobotState) -> None:
        self._t0_s = state.time_s
        self._restart_target = None
        self._frame = ControlFrame.lock(state)
        self.landing.reset(state)
        self._t_transition_s = None

    def _plan_stance(self, state: RobotState) -> None:
        """The stance posture on the feet as they landed; the IK's base frame from then on."""
        # The feet's heights as measured (that is where the ground is), but their horizontal positions
        # where the held joint targets put them: under load the PD lets each foot splay ~2 cm inward,
        # and a posture planned on the loaded positions would build that deflection in twice
        # (measured on flat ground: 0.0149 m close-range mean error instead of 0.0124 m over 30 targets).
        feet = self.robot.foot_positions(
            self.robot.pin_q(state.base_pos_world, state.base_quat_wxyz, self.landing.q_hold_rad)
        )
        feet[:, 2] = state.foot_pos_world[:, 2]
        self.transition, self.stance = stance_transition_from(
            self.robot, state, self.landing.q_hold_rad, self.cfg.lift_m, self.cfg.margin_m, feet_world=feet
        )
        self.stance_base_in_control = self._frame.from_world(self.stance.base_pos_world)
        self._stance_rotation_in_control = self._frame.rotation_control_to_world.T @ quat_to_rotation(
            self.stance.base_quat_wxyz
        )
        self._t_transition_s = state.time_s
        self._start_posture()

    def target_in_stance_base(self, target_control: np.ndarray) -> np.ndarray:
        """(3,) m: a control-frame target in the stance posture's base frame."""
        p = np.asarray(target_control, float) - self.stance_base_in_control
        return self._stance_rotation_in_control.T @ p

    def solve(self, target_in_base) -> tuple[tuple[float, float, float], float, int]:
        """One warm-started DLS solve (what ``compute`` pays per control step).

        DLS alone can stop in a local minimum against a joint limit. So while the
        target looks unreachable, a multi-start runs: 8 seeds spread over the IK
        limits, *one seed per call* (bounded cost per control step), restarted for
        each new target; a seed's result is taken only if it is at least 1 mm closer.
        Returns (swing joint angles rad, residual m, iterations of the warm-started solve).
        """
        c = self.cfg
        q, err, it = self._scalar.solve(target_in_base, self._q_ik, c.damping_m, c.tol_m, c.max_iters)
        if err > c.unreachable_tol_m:
            if self._restart_target is None or math.dist(self._restart_target, target_in_base) > 1e-3:
                self._restart_target = tuple(target_in_base)
                self._next_seed = 0
            if self._next_seed < len(self._seeds):
                seed = self._seeds[self._next_seed]
                self._next_seed += 1
                qs, es, _ = self._scalar.solve(target_in_base, seed, c.damping_m, c.tol_m, c.restart_iters)
                if es < err - 1e-3:
                    q, err = qs, es
        self._q_ik = q
        return q, err, it

    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand:
        target = check_target(target)
        if self._t_transition_s is None:
            cmd = self.landing.command(state)
            if not self.landing.done:
                return JointCommand(cmd.joint_pos_target_rad, None, cmd.torque_ff_nm, {"in_transition": True})
            self._plan_stance(state)
        assert self._t_transition_s is not None
        t = state.time_s - self._t_transition_s
        if t < self.transition.duration_s:
            q_t, tau_t = self.transition.at(t)
            return JointCommand(joint_pos_target_rad=q_t, torque_ff_nm=tau_t, info={"in_transition": True})
        q_ik, residual, iters = self.solve(tuple(self.target_in_stance_base(target)))
        # rate-limit the swing command toward the IK solution
        step = self.cfg.max_joint_speed_rad_s * self.cfg.control_dt_s
        cur = self._q_cmd[self.swing_idx]
        self._q_cmd[self.swing_idx] = cur + _limited_step(np.asarray(q_ik) - cur, step, self.joint_path)
        if np.max(np.abs(self._q_cmd[self.swing_idx] - self._q_ff)) > self.cfg.ff_refresh_rad:
            self._q_ff = self._q_cmd[self.swing_idx].copy()
            self._tau_ff = static_stance_torques(self.robot, self._assumed_q_pin(), self.stance.stance_legs)
        return JointCommand(
            joint_pos_target_rad=self._q_cmd.copy(),
            torque_ff_nm=self._tau_ff.copy(),
            info={
                "unreachable": bool(residual > self.cfg.unreachable_tol_m),
                "ik_residual_m": float(residual),
                "ik_iterations": float(iters),
                "in_transition": False,
            },
        )

    def _assumed_q_pin(self) -> np.ndarray:
        q = self.stance.q_pin.copy()
        q[self.robot.pin_q_index[self.swing_idx]] = self._q_cmd[self.swing_idx]
        return q

    def reachable_in_base(self, targets_base: np.ndarray) -> np.ndarray:
        """Which targets (N, 3) m in the nominal (start) base frame = control frame the stance reaches."""
        return kinematic_workspace(self.robot, targets_base)


JOINT_PATHS = ("per_joint", "straight")


def _limited_step(delta: np.ndarray, step: float, joint_path: str) -> np.ndarray:
    """The rate-limited part of ``delta`` (..., 3) rad: each joint clipped, or the whole step scaled."""
    if joint_path == "per_joint":
        return np.clip(delta, -step, step)
    big = np.abs(delta).max(axis=-1, keepdims=True)
    return delta * np.minimum(1.0, step / np.maximum(big, 1e-12))


def swing_path_floor_margin(ctrl: FixedBaseIKController, targets_control: np.ndarray, joint_path: str) -> np.ndarray:
    """(N,) m: how far the swing foot's lowest point on its rate-limited path, from the flat stance posture
    to the IK solution of each target, stays above the stance feet (< 0: below them, into the ground).
    Targets whose solution itself is below the stance feet get +inf (the path must go down there)."""
    c = ctrl.cfg
    targets_base = (np.asarray(targets_control, float) - ctrl.stance_base_in_control) @ ctrl._stance_rotation_in_control
    start = ctrl.stance.joint_pos_rad[ctrl.swing_idx]
    goal, _ = ctrl.chain.solve_batch(targets_base, start, c.damping_m, iters=60)
    floor = float((ctrl.stance.stance_feet_world - ctrl.stance.base_pos_world)[:, 2].mean())
    step = c.max_joint_speed_rad_s * c.control_dt_s
    q = np.broadcast_to(start, goal.shape).copy()
    lowest = np.full(len(goal), np.inf)
    for _ in range(int(np.ceil(np.abs(goal - start).max() / step)) + 1):
        q = q + _limited_step(goal - q, step, joint_path)
        lowest = np.minimum(lowest, ctrl.chain.fk_jac(q)[0][:, 2])
    goal_z = ctrl.chain.fk_jac(goal)[0][:, 2]
    return np.where(goal_z >= floor, lowest - floor, np.inf)


def choose_joint_path(ctrl: FixedBaseIKController, n_targets: int = 100) -> str:
    """``per_joint`` unless its paths to the close-range box's targets (seed 0) go below the stance feet
    and ``straight`` paths do not."""
    lo, hi = close_range_box_control(ctrl.robot.spec.name)
    targets = np.random.default_rng(0).uniform(lo, hi, (n_targets, 3))
    if swing_path_floor_margin(ctrl, targets, "per_joint").min() >= 0:
        return "per_joint"
    return "straight" if swing_path_floor_margin(ctrl, targets, "straight").min() >= 0 else "per_joint"


# choose_joint_path's answer per (robot, config): it depends on nothing else, and a sweep builds the
# controller afresh for every run (60-70 ms of 100 IK solves and their paths, serial in the driver).
_JOINT_PATH_BY_ROBOT: dict[tuple[str, str, FixedBaseIKConfig], str] = {}


def _chosen_joint_path(ctrl: FixedBaseIKController) -> str:
    key = (ctrl.robot.spec.name, str(ctrl.robot.urdf_path), ctrl.cfg)
    if key not in _JOINT_PATH_BY_ROBOT:
        _JOINT_PATH_BY_ROBOT[key] = choose_joint_path(ctrl)
    return _JOINT_PATH_BY_ROBOT[key]


def make_fixed_base_ik(robot: RobotModel, arg: str | None = None) -> FixedBaseIKController:
    """Factory; there are no variants, so any ``arg`` is refused rather than ignored."""
    if arg:
        raise PedibenchError(f"fixed_base_ik takes no argument, got {arg!r}")
    return FixedBaseIKController(robot)


# ----------------------------------------------------------------------------- workspace
def kinematic_workspace(
    robot: RobotModel, targets_control: np.ndarray, tol_m: float = 0.05, cfg: FixedBaseIKConfig = FixedBaseIKConfig()
) -> np.ndarray:
    """(N,) bool: which control-frame targets (N, 3) m the fixed-base swing leg reaches within ``tol_m``.

    No simulation: DLS from the stance posture's swing-leg angles, in the same
    stance base frame, with the same IK limits as the controller.
    """
    targets = np.asarray(targets_control, float)
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise PedibenchError(f"targets_control must be (N, 3), got {targets.shape}")
    stance = three_leg_stance(robot, cfg.lift_m, cfg.margin_m)
    idx = list(robot.spec.leg_joint_indices(robot.spec.swing_leg))
    chain = LegChain.from_pinocchio(robot, robot.spec.swing_leg, stance.joint_pos_rad[idx])
    offset = stance.base_pos_world - np.array([0.0, 0.0, robot.nominal_base_height_m])
    _, residual = chain.solve_batch(targets - offset, stance.joint_pos_rad[idx], cfg.damping_m, iters=60)
    return np.isfinite(residual) & (residual <= tol_m)


# The benchmark's close-range box for ANYmal C, control frame, m (experiments/close_range_tracking.toml's
# [targets] low/high; tests/test_fixed_base_ik.py keeps the two equal). A controller never reads experiment
# files: the box is the design range its joint path is checked against (``choose_joint_path``).
CLOSE_RANGE_BOX_CONTROL_M = ((0.45, -0.45, -0.35), (0.75, -0.05, -0.15))


def close_range_box_control(robot: str = DEFAULT_ROBOT) -> tuple[np.ndarray, np.ndarray]:
    """The close-range box (lower (3,), upper (3,)) m in the control frame, scaled to ``robot`` by its
    ``length_scale`` as the experiment files are."""
    L = get_robot_spec(robot).length_scale
    lo, hi = CLOSE_RANGE_BOX_CONTROL_M
    return np.array([v * L for v in lo]), np.array([v * L for v in hi])
