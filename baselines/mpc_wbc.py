"""``mpc_wbc``: walk toward a far target with a convex MPC and a whole-body QP, then reach it on three legs.

This module is the planner (``MpcWbcController``): its modes and their transitions, and the questions it asks
``wbc_qp`` (does it reach the target from here?). Its parts, each in its own module:

- ``baselines/mpc_wbc_config.py``: the settings (``MpcWbcConfig``), the gait presets, their scaling to a
  robot and ``mpc_wbc:field=value`` parsing.
- ``baselines/mpc_wbc_walk.py``: the base goal pose of a walk and the velocity command toward it.
- ``baselines/mpc_wbc_locomotion.py``: the walking low level, each physics step the MPC (when due) and the
  locomotion QP (``LocomotionQP``: ``WholeBodyQP`` plus swing-foot and force-tracking tasks).
- ``baselines/mpc_wbc_bench.py``: the benchmark of ``pedibench bench``.
- ``baselines/convex_mpc.py``: single-rigid-body MPC of the ground forces (50 Hz here).
- ``baselines/gait.py``: contact schedules as per-leg (offset, stance fraction) tables (trot, crawl,
  and the three-legged walk3 and hop3 with the pedipulating foot lifted), Raibert footholds, swing
  trajectories, touchdown from ``RobotState.foot_contact`` (blind: no height map).
- ``baselines/tripod.py``: walking on three legs: footprint, the lifted foot's reference, the mode rule.
- ``baselines/wbc_problem.py`` / ``wbc_tasks.py``: the whole-body inverse-dynamics QP, shared with ``wbc_qp``.
- ``baselines/support_geometry.py``: incentre of a stance triangle, distance to a support polygon.

The planner (``MpcWbcController``) works in modes:

- ``reach``: ``wbc_qp`` reaches the target from where the robot stands (its own swing goal, the
  clamp of ``WbcQPController.clamp_target``, lies within ``stance_reach_tol_m`` of it), or walking
  would not bring it closer: the controller *is* ``wbc_qp`` (a ``WbcQPController`` reset on the
  current state), so a close target gives exactly ``wbc_qp``'s behaviour.
- ``walk``: otherwise a base goal pose is chosen from which the target sits in front of RF's hip
  at a comfortable reach (heading = bearing to the target); the robot trots there with
  proportional position and heading control, velocity and acceleration limited.
- ``settle``: at the goal the gait stops (swings finish, all feet down) and the MPC holds the
  base still on four feet for ``settle_s``; then ``reach`` starts (CoM shift onto three legs,
  RF unloads and lifts, as in ``wbc_qp``).
- ``replant``: a walk can stop on a footprint whose stance triangle admits no three-leg stance
  (``stance_on_feet`` fails: inradius below the stance margin, or no converged posture); then,
  instead of entering ``reach``, the robot steps in place (zero velocity command: Raibert footholds
  under the hips, the nominal footprint) until every leg has stepped once, stops, settles and checks
  again (now also for an inradius of ``replant_inradius_frac`` of the nominal footprint's), at most
  ``replant_max`` times (``n_replants``, ``info["replanted"]`` on the step that decides it). A first
  stop is judged by the stance solve alone, so episodes that never re-plant are unchanged. Once the
  re-plants are spent, a footprint that still admits no stance is not reached from: the robot stays on
  four feet in ``settle`` and tries again every ``settle_s`` (``n_reach_refused``, ``info["reach_refused"]``).

A target that moves by more than ``replan_tol_m`` is re-planned: from ``reach`` the robot walks
again if the new target is out of reach. Whether it puts RF down for that walk (RF becomes the first
swing foot of the trot) or walks on the other three legs is the mode rule of ``baselines/tripod.py``
(``three_legs``): with RF up or loaded, on ground that has not been rough, it walks on three legs
(``walk3``; ``stopping3`` and ``hold3`` at its goal), RF a world-frame foot task of the locomotion QP
following the target, the gait ``gait3`` (a three-beat walk), or ``gait3_load`` (a tripod hop) with
a load at the foot. A walk needed while the reach is starting (RF still down) first lifts RF to a
weighing point and lets ``wbc_qp``'s observer fit its load (``tripod.weigh_first``): then three legs
with a load or a moving target, else the trot (``n_weighed``).

Failures: an MPC solve that fails (``MpcFailure``) is counted (``n_mpc_failures``,
``info["mpc_failed"]``) and the stance forces fall back to the previous solution's next step, or
to the weight split evenly over the stance feet; a whole-body QP failure holds the last torques
for a few steps, then PD at the held posture with static gravity torques (``info["qp_failed"]``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
from pedibench.baselines.gait import Gait, SwingRef
from pedibench.baselines.mpc_wbc_bench import walk_bench
from pedibench.baselines.mpc_wbc_config import (
    DEFAULT_THREE_LEG_GAIT,
    LENGTH_SETTINGS,
    THREE_LEG_MODES,
    MpcWbcConfig,
    for_robot,
    parse_arg,
    scale_gait,
)
from pedibench.baselines.mpc_wbc_locomotion import Locomotion, LocomotionQP
from pedibench.baselines.mpc_wbc_walk import WalkCommand
from pedibench.baselines.support_geometry import distance_to_hull, incenter
from pedibench.baselines.tripod import (
    FootReference,
    LevelLegReach,
    three_leg_footprint,
    walk_on_three_legs,
    walk_on_three_legs_after_weighing,
    weigh_first,
)
from pedibench.baselines.wbc_qp import WbcQPController

from pedibench.control.stance import stance_on_feet, support_margin
from pedibench.core.errors import PedibenchError, check_target
from pedibench.core.frames import ControlFrame, Frame, yaw_rotation
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import RobotModel
from pedibench.robots.spec import DEFAULT_ROBOT

# mpc_wbc is where users find the controller's settings and its parts
__all__ = [
    "DEFAULT_THREE_LEG_GAIT",
    "LENGTH_SETTINGS",
    "THREE_LEG_MODES",
    "LocomotionQP",
    "MpcWbcConfig",
    "MpcWbcController",
    "for_robot",
    "make_mpc_wbc",
    "parse_arg",
    "scale_gait",
]


class MpcWbcController:
    """The ``mpc_wbc`` controller. Targets are (3,) m in the CONTROL frame locked at ``reset``."""

    target_frame = Frame.CONTROL
    control_dt_s: float | None = None  # every physics step (torques)
    walks = True  # it steps to far targets (task scenes that need walking are attempted: pedibench.control.protocol)
    loco: Locomotion  # the walking low level, made by reset
    walk: WalkCommand  # the goal pose and velocity command, made by reset

    def __init__(self, robot: RobotModel, cfg: MpcWbcConfig | None = None):
        self.robot = robot
        # the settings in force: the given ones (ANYmal C's sizes) with their lengths scaled to the robot
        given = cfg or MpcWbcConfig()
        self.cfg = for_robot(given, robot)
        # WbcQPController scales its config itself: it gets the given one, so that its settings are
        # self.cfg.wbc_reach (scaled once; giving it the scaled one shrank Go2's reach radius to 0.25 m)
        self._wbc_reach_given = given.wbc_reach
        self.name = "mpc_wbc"
        m, data = robot.pin_model, robot.pin_model.createData()
        q0 = robot.nominal_pin_q()
        pin.ccrba(m, data, q0, np.zeros(m.nv))
        self.inertia_body = np.array(data.Ig.inertia)  # about the CoM, base frame (level nominal pose)
        com0 = pin.centerOfMass(m, data, q0)
        feet0 = robot.foot_positions(q0)
        self.com_height_m = float(com0[2] - feet0[:, 2].mean())
        self.nominal_feet_xy = feet0[:, :2] - q0[:2]  # heading frame, relative to the base
        hfe = m.getJointId(robot.spec.hip_flexion_joint(robot.spec.swing_leg))
        pin.forwardKinematics(m, data, q0)
        self.hip_offset = data.oMi[hfe].translation - q0[:3]  # base frame (level), m
        self._hfe_joint = hfe
        # wbc_qp's goal clamp, queried from stances it has not begun on (stance_goal)
        self._goal_probe = WbcQPController(robot, self._wbc_reach_given)
        self._probe_data = m.createData()
        stance = list(robot.spec.stance_indices)
        self.reach_shift_xy = incenter(feet0[stance, :2]) - com0[:2]  # heading frame: base motion in wbc_qp's shift
        self.nominal_inradius_m = support_margin(incenter(feet0[stance, :2]), feet0[stance, :2])
        self.three_leg_feet_xy = three_leg_footprint(self.nominal_feet_xy, self.reach_shift_xy)
        self.leg_cols = [robot.pin_v_index[list(robot.spec.leg_joint_indices(leg))] for leg in robot.spec.legs]
        self.level_reach: LevelLegReach | None = None  # the lifted foot's abduction clamp (stateless)
        c = self.cfg
        if c.foot3_level_reach:
            try:
                self.level_reach = LevelLegReach(robot, c.foot3_haa_margin_rad, c.foot3_roll_max_rad)
            except ValueError as exc:  # a margin wider than this robot's abduction range
                raise PedibenchError(f"mpc_wbc setting foot3_haa_margin_rad={c.foot3_haa_margin_rad}: {exc}") from exc
        self._reset_done = False

    # ------------------------------------------------------------------ lifecycle
    def reset(self, robot: RobotModel, state: RobotState) -> None:
        cfg, r = self.cfg, self.robot
        self.frame = ControlFrame.lock(state)
        self.loco = Locomotion(r, cfg, self.inertia_body, self.com_height_m, state)  # MPC + locomotion QPs
        self.walk = WalkCommand(cfg, self.hip_offset, self.reach_shift_xy, state)  # goal pose, velocity command
        self.gait4 = Gait(cfg.gait, self.nominal_feet_xy)
        self.gait3 = Gait(cfg.gait3, self.three_leg_feet_xy, lifted_leg=r.spec.swing_index)
        self.gait3_load = Gait(cfg.gait3_load, self.three_leg_feet_xy, lifted_leg=r.spec.swing_index)
        self.gait4.reset(state.time_s)
        self.gait3.reset(state.time_s)
        self.gait3_load.reset(state.time_s)
        self.gait = self.gait4  # the one in use: gait3 while walking on three legs
        self.foot_ref = FootReference(cfg.foot3)
        self.walk3_pending = False  # three_legs="always": walk on three legs once wbc_qp's swing has begun
        self.weigh_pending = False  # a far target while a reach starts: the foot is weighed first (weigh_first)
        self.weigh_xyz = np.zeros(3)  # world, m: where the foot is held while it is weighed
        self.weigh_at_t: float | None = None  # when the foot got there
        self.n_weighed = 0
        self.n_walks3 = 0
        self.time_in_three_leg_modes_s = 0.0
        self.rough_seen = False
        self.walk3_start_t: float | None = None  # the first lift-off of a walk on three legs
        self.walk3_settle_still = True  # its command is kept at rest until then (braked; no load at the foot)
        self.target_prev: np.ndarray | None = None
        self.target_vel = np.zeros(3)
        self.reach = WbcQPController(r, self._wbc_reach_given)
        self.mode = "init"
        self.best_dist: float = np.inf  # walking progress, for the stall check
        self.best_t: float = state.time_s
        self.mode_t0 = state.time_s
        self.planned_target: np.ndarray | None = None
        self.t_prev = state.time_s
        self.hold_yaw = self._yaw(state)
        self.n_walks = 0
        self.n_replants = 0
        self.n_reach_refused = 0  # reaches not begun: no stance on the footprint, and no re-plant left
        self.replant_reason: str | None = None  # why the last re-plant was needed (stance_on_feet's error)
        self.mode_after_replant = False
        self.lift_pending = False  # _lift_first
        self.carried_kg = 0.0  # kg at the swing foot when the last walk began (wbc_qp's load observer)
        self.lift_xy: np.ndarray | None = None
        self._reset_done = True

    @staticmethod
    def _yaw(state: RobotState) -> float:
        R = state.rotation_base_to_world
        return float(math.atan2(R[1, 0], R[0, 0]))

    # ------------------------------------------------------------------ planner
    def _stance_reach(self, state: RobotState) -> WbcQPController:
        """A ``wbc_qp`` whose ``clamp_target`` is its swing-goal clamp for a reach begun from ``state``.

        A probe set on the stance the robot stands on now: the hip (HFE) and heading of ``state`` and
        the mean height of its stance feet, as ``wbc_qp``'s ``_begin`` takes them. Also once ``wbc_qp``'s
        swing has begun: a target that moves then is judged from the hip where the base stands now,
        after wbc_qp's CoM shift, not from the hip where the reach began (its ball reaches about the
        shift, 0.18 m on ANYmal C, farther than the leg does from the shifted base; a 2 kg backpack
        carried to such a target bent the leg under the load: backpack_transport). Before the swing
        (landing, CoM shift: the base in transit) the begun ``wbc_qp`` itself.
        """
        if self.mode == "reach" and self.reach.begun and self.reach.swing_p is None:
            return self.reach  # landing / CoM shift under way: the base is in transit, its reach is the begun one
        self._goal_probe.aim_from(state, self._probe_data)  # the probe never computes a command
        return self._goal_probe

    def stance_goal(self, state: RobotState, target_world: np.ndarray) -> np.ndarray:
        """(3,) m, world: the swing goal that ``wbc_qp`` gives RF for ``target_world`` reaching from ``state``."""
        return self._stance_reach(state).clamp_target(np.asarray(target_world, float))

    def reachable(self, state: RobotState, target_world: np.ndarray) -> bool:
        """True if ``wbc_qp`` reaches the target from where the robot stands, as well as from anywhere.

        ``wbc_qp``'s swing goal (``stance_goal``: its clamp, within ``reach_radius_m`` of the hip, not
        over the back, above the ground) must lie within ``stance_reach_tol_m`` of the target raised
        to its swing floor (``swing_min_height_m`` above the stance feet): no stance puts the foot
        lower, so walking cannot undo that part of the miss. On flat ground the clamp is what
        ``wbc_qp`` reaches: of the 300 close-range workspace targets (seed 0), the 104 whose goal lies
        within 0.05 m include all 102 that ``wbc_qp`` reached.
        """
        wq = self._stance_reach(state)
        target = np.asarray(target_world, float)
        goal = wq.clamp_target(target)
        floored = np.array([target[0], target[1], max(target[2], wq.ground_z + wq.cfg.swing_min_height_m)])
        if np.linalg.norm(goal - floored) <= self.cfg.stance_reach_tol_m:
            return True
        return self.high_reach_takes(state, target)

    def high_reach_takes(self, state: RobotState, target_world: np.ndarray) -> bool:
        """True while ``wbc_qp`` reaches, for a moved target that its high-reach mode takes on: the
        mode's own trigger on the begun reach (out of its level ball, above the hip), and a pose from
        the feet as they stand (``wbc_high_reach.solve_reach_pose``) within ``high_reach_max_error_m``.

        Walking away from a raised, tilted reach pose with the foot high up is what fails: in
        ``button_press`` the target rises to 1.25 m while the foot follows, and ``mpc_wbc`` walked from
        there (6 of 10 fell). A target out of reach before any reach began still walks, as before.
        """
        if self.mode != "reach" or not self.reach.begun:
            return False
        hr = self.reach.high_reach  # set when wbc_qp's reach begins
        if hr is None or not hr.triggers(target_world):
            return False
        return hr.usable(hr.solve(state, target_world))

    def comfortably_reachable(self, state: RobotState, target_world: np.ndarray) -> bool:
        """True if the target lies ``reachable_margin_m`` inside ``wbc_qp``'s reach ball, in front of the hip.

        Stricter than ``reachable``: a walk that nears its base goal stops early only on this, so
        that the reach after a walk is as accurate as the goal placement makes it. The ball is
        centred on RF's hip where ``wbc_qp`` starts (before its CoM shift): the current hip on four
        feet, the hip at its start once it reaches.
        """
        cfg, r = self.cfg, self.robot
        hip = self._hip_world(state)
        if self.mode == "reach" and self.reach.begun:
            hip = self.reach.hip_world
        stance = list(r.spec.stance_indices)
        ground = float(state.foot_pos_world[stance, 2].mean())
        tz = max(float(target_world[2]), ground + cfg.wbc_reach.swing_min_height_m)
        d = np.array([target_world[0] - hip[0], target_world[1] - hip[1], tz - hip[2]])
        if np.linalg.norm(d) > cfg.wbc_reach.reach_radius_m - cfg.reachable_margin_m:
            return False
        d_h = yaw_rotation(self._yaw(state)).T @ d  # heading frame
        if d_h[0] <= 0.0:
            return False
        # wbc_qp lowers goals high above and inward of / behind the hip (the leg would swing over the
        # back): such a target is comfortable only with a margin inside that zone
        side = -1.0 if self.hip_offset[1] < 0 else 1.0
        inward, behind = -side * d_h[1], -d_h[0]
        lim = cfg.wbc_reach.over_back_m - cfg.over_back_margin_m
        return not (d_h[2] > cfg.wbc_reach.over_back_m and (inward > lim or behind > lim))

    def _hip_world(self, state: RobotState) -> np.ndarray:
        """RF's hip (HFE) in the world where the base stands now, m."""
        return state.base_pos_world + state.rotation_base_to_world @ self.hip_offset

    def behind_hip(self, state: RobotState, target_world: np.ndarray) -> bool:
        """True if the target lies behind RF's hip (HFE) where the base stands now, in the heading frame.

        ``wbc_qp``'s clamp admits such a target (its ball is centred on the hip), but on three legs the
        foot then reaches back under the trunk: in ``teleop_tracking`` a target coming back past the held
        robot was followed there for 1.7 s, the trunk rolled 11 deg, and the walk that began only once
        the target left the ball fell.
        """
        hip = self._hip_world(state)
        d_h = yaw_rotation(self._yaw(state)).T @ (np.asarray(target_world, float) - hip)
        return bool(d_h[0] < 0.0)

    def needs_walk(self, state: RobotState, target_world: np.ndarray) -> bool:
        """True if ``wbc_qp`` does not reach the target from here (``reachable``) and walking would
        bring it materially closer."""
        cfg, r = self.cfg, self.robot
        if self.reachable(state, target_world):
            return False
        stance = list(r.spec.stance_indices)
        ground = float(state.foot_pos_world[stance, 2].mean())
        tz = max(float(target_world[2]), ground + cfg.wbc_reach.swing_min_height_m)
        best = self.walk.reach_point(state.base_pos_world[:2], self._yaw(state), tz, state.base_pos_world[2])
        return bool(np.linalg.norm(best - target_world[:2]) > cfg.walk_min_m)

    # ------------------------------------------------------------------ control
    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand:
        if not self._reset_done:
            raise PedibenchError("mpc_wbc: compute() called before reset()")
        cfg = self.cfg
        target_world = self.frame.to_world(check_target(target))
        t = state.time_s
        dt = max(0.0, t - self.t_prev)
        self.t_prev = t
        moved = self.planned_target is None or np.linalg.norm(target_world - self.planned_target) > cfg.replan_tol_m
        self.target_world, self.dt_last = target_world, dt  # the lifted foot's goal (_locomotion_step)
        self._track_target_velocity(target_world, dt)
        # blind roughness, sticky: feet touching the ground have once stood at heights more than
        # rough_spread_m apart (three feet on the paper's terrain can stand level by chance)
        touching = state.foot_contact
        if not self.rough_seen and touching.sum() >= 2:
            self.rough_seen = bool(np.ptp(state.foot_pos_world[touching, 2]) > cfg.rough_spread_m)
        if moved:
            self.planned_target = target_world.copy()
            walk = self.needs_walk(state, target_world)
            if not walk and self.foot_up(state) and self._three_legs(state):
                ahead = target_world.copy()  # where a moving target will be: start walking in time
                ahead[:2] += cfg.target_lead_s * self.target_vel[:2]
                walk = self.needs_walk(state, ahead)
                if self.mode in THREE_LEG_MODES:
                    # on three legs also a target that has passed behind the hip (where it is now: led by
                    # target_lead_s, a target stopping just in front of the hip started walks back that fell)
                    walk = walk or self.behind_hip(state, target_world)
            three = walk and self._three_legs(state)
            weigh = walk and not three and self._weigh_first(state)
            if weigh and not self.weigh_pending:  # the foot rises above where it stands, to be weighed there
                foot = state.foot_pos_world[self.robot.spec.swing_index]
                self.weigh_xyz = foot + np.array([0.0, 0.0, cfg.weigh_lift_m])
                self.weigh_at_t = None
            self.weigh_pending = weigh
            if weigh:
                pass  # the reach goes on, to the weighing point, until the foot has been weighed there
            elif three and self.mode == "init":  # a standing start ("always"): lift the foot first (wbc_qp)
                self._enter_reach(state)
                self.walk3_pending = True
            elif three:
                self.walk.plan(state, target_world, three_legs=True)
                if self.mode != "walk3":
                    self._enter_walk3(state)
            elif self.mode in THREE_LEG_MODES:
                if walk:  # three_legs="off" set after the foot went up cannot happen: a config is frozen
                    raise PedibenchError("mpc_wbc: a walk from a three-legged mode must stay on three legs")
                if self.mode == "walk3":  # reachable now: walk on to the re-planned goal, then hold
                    self.walk.plan(state, target_world, three_legs=True)
            elif walk:
                self._start_walk(state, target_world)
            elif self.mode == "init":
                self._enter_reach(state)
            elif self.mode == "walk":  # a close target while walking: stop here, then reach
                self.gait.stop()
                self._enter("stopping", t)
        if self.mode == "reach" and self.walk3_pending and self._foot_up_for(state) >= cfg.lift_wait_s:
            self.walk3_pending = False
            if self.needs_walk(state, target_world):
                self.walk.plan(state, target_world, three_legs=True)
                self._enter_walk3(state)
        if self.mode == "reach" and self.weigh_pending and self._weighed(state):
            self.weigh_pending = False
            self.n_weighed += 1
            if self.needs_walk(state, target_world):
                moving = float(np.linalg.norm(self.target_vel[:2])) >= cfg.target_still_m_s
                if walk_on_three_legs_after_weighing(self.carrying(), moving):
                    self.walk.plan(state, target_world, three_legs=True)
                    self._enter_walk3(state)
                else:
                    self._start_walk(state, target_world)
        if self.mode == "reach":
            begun = self.reach.begun
            goal = self.weigh_xyz if self.weigh_pending else self._lift_first(state, target_world)
            try:
                cmd = self.reach.compute(state, self.reach.frame.from_world(goal))
            except PedibenchError as exc:
                # only wbc_qp's _begin (stance_on_feet on the landed feet) raises: the feet moved after
                # the footprint check in settle, or the reach began without a walk
                if begun:
                    raise
                if self.n_replants >= cfg.replant_max:
                    # no re-plant left: stand on the four feet rather than lift one off a footprint
                    # that cannot carry the robot on the other three
                    self.n_reach_refused += 1
                    self._enter("settle", t)
                    cmd = self._locomotion_step(state)
                    return dataclasses.replace(cmd, info={**(cmd.info or {}), "reach_refused": True})
                return self._replant(state, str(exc))
            info = dict(cmd.info or {})
            info["mode"] = "reach"
            return JointCommand(cmd.joint_pos_target_rad, cmd.joint_vel_target_rad_s, cmd.torque_ff_nm, info)
        if self.mode == "walk":
            dist, e_yaw = self._update_command(state, dt)
            if dist < self.best_dist - cfg.stall_progress_m:
                self.best_dist, self.best_t = dist, t
            arrived = dist < cfg.goal_tol_m and abs(e_yaw) < cfg.goal_yaw_tol_rad
            # close enough: the target is well inside the reach ball (stricter than the walk-or-not test)
            near = dist < cfg.near_m and abs(e_yaw) < 2 * cfg.goal_yaw_tol_rad
            near = near and self.comfortably_reachable(state, target_world)
            stalled = dist < 2 * cfg.near_m and t - self.best_t > cfg.stall_s
            if arrived or near or stalled:
                self.gait.stop()
                self._enter("stopping", t)
        if self.mode in ("stopping", "settle"):
            self.walk.brake(dt)
            if self.mode == "stopping" and self.gait.all_down:
                self._enter("settle", t)
            if self.mode == "settle" and t - self.mode_t0 >= cfg.settle_s:
                problem = self.stance_problem(state, after_replant=self.mode_after_replant)
                if problem is None or self.n_replants >= cfg.replant_max:
                    self._enter_reach(state, after_walk=True)
                    return self.compute(state, target)
                return self._replant(state, problem)
        start_t = self.walk3_start_t  # set whenever walk3 is entered
        if self.mode == "walk3" and not self.gait.walking and start_t is not None and t >= start_t:
            self.gait.start(t, first_leg=self._first_swing_leg(state))  # after walk3_settle_s
        if self.mode == "walk3":
            self.walk.plan(state, target_world, three_legs=True)  # the goal follows a moving target at once
            if self._walk3_settling(t):
                # a standing start: a command that ramped up while the feet stood put the base ahead of
                # them when the first foot lifted (Go2's test walk tilted 31 deg)
                self.walk.brake(dt)
                dist, e_yaw = np.inf, np.inf
            else:
                dist, e_yaw = self._update_command(state, dt)
            if dist < self.best_dist - cfg.stall_progress_m:
                self.best_dist, self.best_t = dist, t
            still = float(np.linalg.norm(self.target_vel[:2])) < cfg.target_still_m_s
            arrived = still and dist < cfg.goal_tol_m and abs(e_yaw) < cfg.goal_yaw_tol_rad
            stalled = still and dist < 2 * cfg.near_m and t - self.best_t > cfg.stall_s
            if arrived or stalled:
                self.gait.stop()
                self._enter("stopping3", t)
        if self.mode in ("stopping3", "hold3"):
            self.walk.brake(dt)
            if self.mode == "stopping3" and self.gait.all_down:
                self._enter("hold3", t)
        if self.mode == "replant":
            self.walk.brake(dt)
            # every leg has lifted off since the re-plant began (or the gait is stuck): stop and settle
            stepped = bool(np.all(self.gait.swing_t0 >= self.mode_t0))
            if stepped or t - self.mode_t0 > 3.0 * cfg.gait.period_s:
                self.gait.stop()
                self._enter("stopping", t)
        return self._locomotion_step(state)

    def _start_walk(self, state: RobotState, target_world: np.ndarray) -> None:
        """Walk on four legs toward ``target_world``: the foot is put down (RF is a swing foot of the trot)."""
        t = state.time_s
        self.walk.plan(state, target_world)
        if self.mode != "walk":
            if self.mode == "reach" and self.reach.begun:
                # the load wbc_qp's observer fitted at the foot: carried along on the walk
                self.carried_kg = float(self.reach.observer.foot_mass_kg)
            self._enter("walk", t)
            self.n_walks += 1
            self.loco.restart_com_reference()
            self.gait.start(t, first_leg=self._first_swing_leg(state))

    def _weighed(self, state: RobotState) -> bool:
        """True once the foot has stood ``weigh_s`` within ``weigh_tol_m`` of its weighing point, or has been
        up ``weigh_max_s`` (a load slows the lift: a 2 kg foot force took 0.4 s to rise 8 cm, its fit held at
        0.42 kg while it rose)."""
        up_s = self._foot_up_for(state)
        if up_s < 0.0:
            return False
        foot = state.foot_pos_world[self.robot.spec.swing_index]
        if self.weigh_at_t is None and np.linalg.norm(foot - self.weigh_xyz) < self.cfg.weigh_tol_m:
            self.weigh_at_t = state.time_s
        there = self.weigh_at_t is not None and state.time_s - self.weigh_at_t >= self.cfg.weigh_s
        return there or up_s >= self.cfg.weigh_max_s

    def _weigh_first(self, state: RobotState) -> bool:
        """``tripod.weigh_first`` for a walk needed now: a reach under way, its foot not up yet."""
        begun = self.mode == "reach" and self.reach.begun
        return weigh_first(self.cfg.three_legs, begun, self.foot_up(state), rough=self.rough_seen)

    def _track_target_velocity(self, target_world: np.ndarray, dt: float) -> None:
        """Low-passed target velocity (m/s, world); a step faster than target_speed_max_m_s is a jump and ignored."""
        cfg = self.cfg
        if self.target_prev is not None and dt > 0:
            v = (target_world - self.target_prev) / dt
            if float(np.linalg.norm(v)) > cfg.target_speed_max_m_s:
                v = self.target_vel  # a jump (a new scripted target), not a motion: the estimate holds
            a = min(1.0, dt / cfg.target_vel_tau_s) if cfg.target_vel_tau_s > 0 else 1.0
            self.target_vel = (1.0 - a) * self.target_vel + a * v
        self.target_prev = target_world.copy()

    def _foot_up_for(self, state: RobotState) -> float:
        """Seconds since ``wbc_qp``'s swing began (the foot unloaded and off), -inf before."""
        if self.mode != "reach" or not self.reach.begun or self.reach.swing_p is None:
            return -np.inf
        return state.time_s - (self.reach.t0 + self.reach.cfg.shift_duration_s)

    def foot_up(self, state: RobotState) -> bool:
        """True while the pedipulating foot is off the ground: wbc_qp's swing, or walking on three legs."""
        return self.mode in THREE_LEG_MODES or self._foot_up_for(state) >= 0.0

    def carrying(self) -> bool:
        """True while the foot holds a load (``wbc_qp``'s observer, ``lift_first_min_load_kg``)."""
        if self.mode != "reach" or not self.reach.begun:
            return False
        need = self.cfg.lift_first_min_load_kg * self.robot.spec.mass_scale
        return float(self.reach.observer.foot_mass_kg) >= need

    def _three_legs(self, state: RobotState) -> bool:
        """The mode rule for a walk that is needed now (``tripod.walk_on_three_legs``)."""
        if self.mode in THREE_LEG_MODES:
            return self.cfg.three_legs != "off"  # already on three legs: a walk goes on on three
        return walk_on_three_legs(
            self.cfg.three_legs,
            self.foot_up(state),
            self.carrying(),
            standing_start=self.mode == "init",
            rough=self.rough_seen,
        )

    def _enter_walk3(self, state: RobotState) -> None:
        """Walk on three legs from here, the foot kept up and following the target."""
        t, r = state.time_s, self.robot
        from_reach = self.mode == "reach"
        if self.mode == "reach" and self.reach.begun:
            self.carried_kg = float(self.reach.observer.foot_mass_kg)
        if self.mode == "reach" and self.reach.swing_p is not None:  # continue wbc_qp's own swing reference
            self.foot_ref.reset(self.reach.swing_p, self.reach.swing_v)
        elif self.mode not in THREE_LEG_MODES:
            self.foot_ref.reset(state.foot_pos_world[r.spec.swing_index])
        self.gait4.stop()
        if self.mode not in THREE_LEG_MODES:  # (a schedule is not switched mid-swing)
            loaded = self.carried_kg >= self.cfg.lift_first_min_load_kg * r.spec.mass_scale
            self.gait = self.gait3_load if loaded else self.gait3
        self.loco.use_three_legs()
        stance = list(r.spec.stance_indices)
        self.loco.ground_z[stance] = state.foot_pos_world[stance, 2]
        self.walk3_pending = False
        self._enter("walk3", t)
        self.n_walks += 1
        self.n_walks3 += 1
        self.loco.restart_com_reference()
        # from wbc_qp's reach (its swing under way, the base raised and tilted by its pose) the three feet
        # first stand walk3_settle_s: hopping straight off the reach pose with a load fell (carry), and
        # stepping off it at once, RF still swinging toward a target that runs away, fell in teleop_tracking.
        # Without a load the command is held at zero meanwhile (_walk3_settling); with one it ramps up as
        # measured (held at zero too: carry 18 of 20, but backpack_transport 7 of 10 instead of 9)
        self.walk3_start_t = t + (self.cfg.walk3_settle_s if from_reach else 0.0)
        self.walk3_settle_still = not (self.gait is self.gait3_load and self.carried_kg > 0)
        if self.walk3_start_t <= t:
            self.gait.start(t, first_leg=self._first_swing_leg(state))

    def _walk3_settling(self, t: float) -> bool:
        """True while a walk on three legs without a load stands before its first lift-off (``walk3_settle_s``)."""
        start_t = self.walk3_start_t
        waiting = self.mode == "walk3" and not self.gait.walking and start_t is not None and t < start_t
        return waiting and self.walk3_settle_still

    def _lifted_foot_ref(self, state: RobotState) -> SwingRef:
        """The lifted foot's reference: the target clamped to the reach from here (wbc_qp's clamp), filtered."""
        goal = self._stance_reach(state).clamp_target(self.target_world)
        if self.level_reach is not None:
            leg_q = state.joint_pos_rad[self.level_reach.leg_joints]
            goal = self.level_reach.clamp(goal, state.base_pos_world, state.rotation_base_to_world, leg_q)
        # a target moving at a steady speed is followed without the filter's lag (2 v / omega)
        vel = self.target_vel if np.linalg.norm(goal - self.target_world) < 1e-9 else None
        return self.foot_ref.update(goal, self.dt_last, vel)

    def _lift_first(self, state: RobotState, target_world: np.ndarray) -> np.ndarray:
        """The goal given to ``wbc_qp``: after a walk with a load (``lift_pending``), the point above where
        the swing foot stood, at the target's height but not above the hip, until the foot is there (or
        ``lift_first_max_s`` into the reach), if the target is ``lift_first_min_m`` higher than the foot
        when the reach begins; else the target. Higher up the leg cannot fold the foot straight over its
        foothold (far-range targets 0.7-1.2 m up stayed 0.4 m short, the foot stuck at the lift point)."""
        cfg, foot = self.cfg, state.foot_pos_world[self.robot.spec.swing_index]
        if self.lift_pending:  # decided once, on the foot where the walk left it
            self.lift_pending = False
            if target_world[2] - foot[2] >= cfg.lift_first_min_m:
                self.lift_xy = foot[:2].copy()
        if self.lift_xy is None:
            return target_world
        hip_z = float(self._hip_world(state)[2])
        lift = np.array([self.lift_xy[0], self.lift_xy[1], min(float(target_world[2]), hip_z)])
        if np.linalg.norm(foot - lift) < cfg.lift_first_tol_m or state.time_s - self.mode_t0 > cfg.lift_first_max_s:
            self.lift_xy = None
            return target_world
        return lift

    def stance_problem(self, state: RobotState, after_replant: bool = False) -> str | None:
        """None if the feet where they stand admit ``wbc_qp``'s three-leg stance, else why not.

        The same solve that ``wbc_qp._begin`` does (``stance_on_feet``, the spec's lift and margin);
        it raises ``PedibenchError`` when the stance triangle's inradius is below the margin and
        ``StanceSolveError`` when no posture converges. ``after_replant``: the triangle's inradius
        must also be ``replant_inradius_frac`` of the nominal footprint's.
        """
        q = self.robot.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
        try:
            stance_on_feet(self.robot, state.foot_pos_world, self._yaw(state), q_init=q)
        except PedibenchError as exc:  # StanceSolveError included
            return str(exc)
        if after_replant:
            tri = state.foot_pos_world[list(self.robot.spec.stance_indices), :2]
            r, need = support_margin(incenter(tri), tri), self.cfg.replant_inradius_frac * self.nominal_inradius_m
            if r < need:
                return f"inradius {r:.3f} m < {need:.3f} m after a re-plant"
        return None

    def _replant(self, state: RobotState, reason: str) -> JointCommand:
        """Step in place to restore a nominal footprint (zero velocity: Raibert footholds under the hips)."""
        t = state.time_s
        self.n_replants += 1
        self.replant_reason = reason
        self.mode_after_replant = True  # until the reach begins
        self.gait.stop()  # a reach mode that failed had stopped it; start() below restarts the clock
        self._enter("replant", t)
        self.walk.halt()
        self.loco.restart_com_reference()
        self.gait.start(t, first_leg=self._first_swing_leg(state))
        cmd = self._locomotion_step(state)
        return dataclasses.replace(cmd, info={**(cmd.info or {}), "replanted": True})

    def _first_swing_leg(self, state: RobotState) -> int:
        """A leg of the gait group whose lift-off leaves the CoM closest to the remaining support; a foot that
        is off the ground goes first, with its group (RF in wbc_qp's swing when a walk on four legs starts:
        lifting the other diagonal instead left one foot down, and rough_s1 teleop episodes fell at once)."""
        r = self.robot
        off_ground = ~state.foot_contact & ~self.gait.lifted
        # (not at the very start, when the robot dropped at reset has no foot on the ground yet)
        if off_ground.any() and int(state.foot_contact.sum()) >= 2:
            return r.spec.swing_index if off_ground[r.spec.swing_index] else int(np.flatnonzero(off_ground)[0])
        m, d = r.pin_model, self.loco.wbc.data
        q = r.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
        com = pin.centerOfMass(m, d, q)[:2]
        best, best_d = r.spec.swing_index, np.inf
        up = self.gait.lifted
        for off in np.unique(self.gait.offsets[~up]):
            group = np.flatnonzero((self.gait.offsets == off) & ~up)
            rest = state.foot_pos_world[(self.gait.offsets != off) & ~up, :2]
            dist = distance_to_hull(com, rest)
            if dist < best_d - 1e-3:
                best, best_d = int(group[0]), dist
        return best

    def _enter(self, mode: str, t: float) -> None:
        self.mode, self.mode_t0 = mode, t
        self.best_dist, self.best_t = np.inf, t

    def _enter_reach(self, state: RobotState, after_walk: bool = False) -> None:
        friction = self.reach.friction  # the ground's friction estimate outlives a reach: the ground stays
        self.reach.reset(self.robot, state)
        if friction is not None:
            self.reach.friction = friction
        if after_walk:
            # wbc_qp's blind landing phase holds the nominal joint angles by default; after a walk the
            # feet stand elsewhere, so it holds the posture the robot stands in instead
            self.reach.landing.reset(state, joint_pos_rad=state.joint_pos_rad.copy())
        self.gait.stop()
        self.mode_after_replant = False
        # after a walk with a load at the foot, the foot may lift first (_lift_first)
        carrying = self.carried_kg >= self.cfg.lift_first_min_load_kg * self.robot.spec.mass_scale
        self.lift_pending = after_walk and carrying and self.cfg.lift_first_min_m > 0
        self.lift_xy = None
        self._enter("reach", state.time_s)

    # ------------------------------------------------------------------ the parts
    def _update_command(self, state: RobotState, dt: float) -> tuple[float, float]:
        """The walk command toward the goal for this step (``WalkCommand.update``): (distance, yaw error)."""
        standing = self.loco.ground_z[~self.gait.lifted]
        return self.walk.update(state, dt, self.mode, self.planned_target, self.target_vel, standing)

    def _locomotion_step(self, state: RobotState) -> JointCommand:
        """One physics step of MPC (when due) + whole-body QP, following the gait (``Locomotion.step``)."""
        if self.mode == "reach":
            raise PedibenchError("mpc_wbc: locomotion step in reach mode")
        if self.mode in THREE_LEG_MODES:
            self.time_in_three_leg_modes_s += self.dt_last
        w = self.walk
        if self.reach.friction is not None:  # the estimate the reaches found
            self.loco.set_friction(self.reach.friction.mu)
            # the trot's stance feet feed it too, on level ground only. Not on rough ground: a blind foot that
            # slides down a cell's edge on mu = 0.6 read as ice (3 falls in 40 far-range rough episodes). Not on
            # three legs: the three-beat walk's feet slide on mu = 0.8 too (7 of 20 flat teleop episodes fell)
            feeds = not self.rough_seen and self.mode not in THREE_LEG_MODES
            self.loco.friction = self.reach.friction if feeds else None
        return self.loco.step(
            state, self.mode, self.gait, w.v_cmd, w.yaw_rate_cmd, self.carried_kg, lambda: self._lifted_foot_ref(state)
        )

    # the low level's counters, the controller's statistics (0 before the first reset)
    @property
    def n_mpc_failures(self) -> int:
        return self.loco.n_mpc_failures if self._reset_done else 0

    @property
    def n_qp_failures(self) -> int:
        return self.loco.n_qp_failures if self._reset_done else 0

    @property
    def n_qp_retries(self) -> int:
        return self.loco.n_qp_retries if self._reset_done else 0

    @property
    def mpc_solve_times_s(self) -> list[float]:
        return self.loco.mpc_solve_times_s if self._reset_done else []


def make_mpc_wbc(robot: RobotModel, arg: str | None = None) -> MpcWbcController:
    """Factory: ``mpc_wbc`` or ``mpc_wbc:field=value,...`` (e.g. ``mpc_wbc:gait=crawl,v_max_m_s=0.3``)."""
    ctrl = MpcWbcController(robot, parse_arg(arg))
    if arg:
        ctrl.name = f"mpc_wbc:{arg}"
    return ctrl


def bench(quick: bool = True, robot: str = DEFAULT_ROBOT, rig=None) -> dict[str, float]:
    """MPC solve time, step time and realtime factors over walking episodes (``mpc_wbc_bench.walk_bench``).

    ``robot``: a robot name (``pedibench bench --robot``); ``rig``: the harness's ``BenchRig``
    (``pedibench bench`` passes it), which runs the episodes, so that this package needs no simulator.
    """
    return walk_bench(make_mpc_wbc, quick, robot, rig)
