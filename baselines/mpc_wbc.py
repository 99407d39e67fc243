"""``mpc_wbc``: walk toward a far target with a convex MPC and a whole-body QP, then reach it on three legs.

Three parts, each in its own module:

- ``baselines/convex_mpc.py``: single-rigid-body MPC of the ground forces (50 Hz here).
- ``baselines/gait.py``: contact schedules as per-leg (offset, stance fraction) tables (trot, crawl,
  and the three-legged walk3 and hop3 with the pedipulating foot lifted), Raibert footholds, swing
  trajectories, touchdown from ``RobotState.foot_contact`` (blind: no height map).
- ``baselines/tripod.py``: walking on three legs: footprint, the lifted foot's reference, the mode rule.
- ``baselines/wbc_problem.py`` / ``wbc_tasks.py``: the whole-body inverse-dynamics QP, shared with
  ``wbc_qp``: ``LocomotionQP`` below is ``WholeBodyQP`` plus two more task terms of ``wbc_tasks``
  (``foot_position_task`` for several swing feet with their own references, and
  ``force_tracking_task`` on the MPC's forces of the stance feet); the contact set is the caller's.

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
  stop is judged by the stance solve alone, so episodes that never re-plant are unchanged.

A target that moves by more than ``replan_tol_m`` is re-planned: from ``reach`` the robot walks
again if the new target is out of reach. Whether it puts RF down for that walk (RF becomes the first
swing foot of the trot) or walks on the other three legs is the mode rule of ``baselines/tripod.py``
(``three_legs``): with RF up or loaded, on ground that has not been rough, it walks on three legs
(``walk3``; ``stopping3`` and ``hold3`` at its goal), RF a world-frame foot task of the locomotion QP
following the target, the gait ``gait3`` (a three-beat walk), or ``gait3_load`` (a tripod hop) with
a load at the foot.

Failures: an MPC solve that fails (``MpcFailure``) is counted (``n_mpc_failures``,
``info["mpc_failed"]``) and the stance forces fall back to the previous solution's next step, or
to the weight split evenly over the stance feet; a whole-body QP failure holds the last torques
for a few steps, then PD at the held posture with static gravity torques (``info["qp_failed"]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin
from pedibench.baselines.convex_mpc import ConvexMpc, MpcConfig, MpcFailure, MpcSolution, rpy_from_rotation, srb_state
from pedibench.baselines.gait import FOUR_LEG_KINDS, THREE_LEG_KINDS, Gait, GaitConfig, SwingRef
from pedibench.baselines.tripod import (
    THREE_LEG_POLICIES,
    FootFilterConfig,
    FootReference,
    three_leg_footprint,
    walk_on_three_legs,
)
from pedibench.baselines.wbc_problem import TaskRefs, WholeBodyQP, joint_vector_pin
from pedibench.baselines.wbc_qp import WbcConfig, WbcQPController, _incenter, safe_hold
from pedibench.baselines.wbc_qp import for_robot as wbc_for_robot
from pedibench.baselines.wbc_tasks import CostTerm, VariableLayout, foot_position_task, force_tracking_task

from pedibench.control.stance import stance_on_feet, support_margin
from pedibench.core.errors import PedibenchError, QPFailure, UnknownNameError, check_target
from pedibench.core.frames import ControlFrame, Frame, yaw_rotation
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import RobotModel
from pedibench.robots.spec import DEFAULT_ROBOT

# The three-legged schedule walked when the user names none (docs/mpc_wbc.md: measured)
DEFAULT_THREE_LEG_GAIT = "walk3"

# Timing of the three-legged schedules (docs/mpc_wbc.md: how each was measured):
# walk3: each stance leg swings 0.2 s, then 0.1 s on all three (the CoM shift), 0.9 s a cycle;
# hop3: the three in phase, 0.25 s stance and a 0.1 s flight
THREE_LEG_TIMING = {
    "walk3": {"period_s": 0.9, "duty": 1.0 - 0.2 / 0.9, "swing_height_m": 0.08},
    "hop3": {"period_s": 0.35, "duty": 0.25 / 0.35, "swing_height_m": 0.06},
}


def _three_leg_gait() -> GaitConfig:
    return GaitConfig(kind=DEFAULT_THREE_LEG_GAIT, **THREE_LEG_TIMING[DEFAULT_THREE_LEG_GAIT])


# ... and the one walked with a load at the foot: carry --quick, seeds 0-3 (8 episodes), 2 kg: hop3 no fall and
# 7 reached, walk3 3 falls and 4 reached (its two-foot phases hold the load at the torque limit)
LOADED_THREE_LEG_GAIT = "hop3"


def _loaded_three_leg_gait() -> GaitConfig:
    return GaitConfig(kind=LOADED_THREE_LEG_GAIT, **THREE_LEG_TIMING[LOADED_THREE_LEG_GAIT])


def _walk_wbc() -> WbcConfig:
    # While walking the MPC forces set the base motion: the CoM task only damps the velocity error.
    return WbcConfig(solver="daqp", f_min_n=5.0, w_com=5.0, com_kp=0.0, com_kd=10.0, w_posture=0.2, w_ori=1.0)


def _walk3_wbc() -> WbcConfig:
    # On three legs each swing leaves a line of support and the trunk tips toward the lifted corner:
    # the orientation task weighs 20 (trot: 1). Largest tilt in a 4.5 s walk3 test walk: 14.9 deg at
    # w_ori 1, 9.5 at 10, 8.2 at 20 (hop3: 15.7, 9.5, 8.6).
    return replace(_walk_wbc(), w_ori=20.0)


@dataclass(frozen=True)
class MpcWbcConfig:
    """Planner limits (m, m/s, rad), timing (s) and the configs of the three parts."""

    mpc: MpcConfig = field(default_factory=MpcConfig)
    gait: GaitConfig = field(default_factory=GaitConfig)  # four legs (the foot put down)
    gait3: GaitConfig = field(default_factory=_three_leg_gait)  # three legs (the foot kept up)
    gait3_load: GaitConfig = field(default_factory=_loaded_three_leg_gait)  # three legs, a load at the foot
    foot3: FootFilterConfig = field(default_factory=FootFilterConfig)  # the lifted foot's reference
    # when to walk on three legs (baselines/tripod.py): "off", "auto" (the foot already up or loaded),
    # "always" (a standing start too: the foot lifts first)
    three_legs: str = "auto"
    reach_radius3_m: float = 0.35  # on three legs the base goal keeps the target this far from RF's hip
    v3_max_m_s: float = 0.45  # forward speed limit on three legs (sideways: v_lat_max_m_s)
    # a moving target: its velocity (finite differences low-passed over target_vel_tau_s; a step faster
    # than target_speed_max_m_s is a jump and ignored) feeds the walk on three legs forward, and the walk
    # starts once the target will be out of reach target_lead_s ahead
    target_speed_max_m_s: float = 1.0
    target_vel_tau_s: float = 0.2
    target_lead_s: float = 0.5
    target_still_m_s: float = 0.05  # a walk on three legs stops at its goal only once the target is this slow
    lift_wait_s: float = 0.3  # "always": the foot is this long into wbc_qp's swing before the walk starts
    # with a load, from wbc_qp's reach (the base raised and tilted by its pose) the three feet first stand this
    # long under the locomotion QP, the base back to its walking height and level, before the first lift-off
    walk3_settle_s: float = 0.3
    wbc_walk: WbcConfig = field(default_factory=_walk_wbc)
    wbc_walk3: WbcConfig = field(default_factory=_walk3_wbc)  # the whole-body QP on three legs
    wbc_reach: WbcConfig = field(default_factory=WbcConfig)
    mpc_period_s: float = 0.02  # MPC re-solved this often (the WBC runs every physics step)
    v_max_m_s: float = 0.6  # forward
    v_lat_max_m_s: float = 0.25
    rough_spread_m: float = 0.03  # foot heights spread more than this: slow down, fully at twice it
    rough_speed_factor: float = 0.5
    yaw_rate_max_rad_s: float = 0.6
    acc_max_m_s2: float = 0.6  # the velocity command ramps at this rate
    pos_gain_1_s: float = 2.0  # velocity command <= gain x distance to the goal
    dec_m_s2: float = 0.3  # and <= the speed that brakes at this rate to the goal
    yaw_gain_1_s: float = 1.5
    goal_tol_m: float = 0.06  # stop walking within this of the base goal
    near_m: float = 0.15  # within this of the goal, stop as soon as the target is comfortably reachable
    stall_s: float = 1.5  # within 2 near_m, stop if the distance has not shrunk by stall_progress_m for this long
    stall_progress_m: float = 0.02
    heading_dist_m: float = 0.3  # farther than this from the goal, the heading points at it
    goal_yaw_tol_rad: float = 0.1
    settle_s: float = 0.25  # then wbc_qp's own landing phase waits for rest on all four feet
    com_lead_max_m: float = 0.1  # the MPC's position reference runs at most this far from the CoM
    replan_tol_m: float = 0.05
    # reach placement: the target ends up this far in front of RF's hip (horizontally, heading
    # frame), from a comfortable reach radius and the target's height, and this far outward
    reach_radius_m: float = 0.45
    reach_fwd_min_m: float = 0.15
    reach_fwd_max_m: float = 0.4
    reach_out_m: float = 0.08
    # Walk or not: a target that wbc_qp's own swing goal from the current stance (wbc_qp.clamp_target)
    # misses by at most this is reached without walking. The benchmark's reach criterion (workspace
    # reach_tol_m), not scaled with the robot: an accuracy, like wbc_qp's unreachable_tol_m.
    stance_reach_tol_m: float = 0.05
    # Stop a walk early, near its goal, only once the target is comfortably inside wbc_qp's reach:
    # this far inside its reach ball, in front of the hip, and at least over_back_margin_m from its
    # over-the-back zone (the base goal puts the target there; stopping early must not cost accuracy).
    over_back_margin_m: float = 0.04
    reachable_margin_m: float = 0.08
    walk_min_m: float = 0.15  # walking must bring the target at least this much closer
    # A walk that stops on a footprint admitting no three-leg stance steps in place this many times at
    # most (then reach is entered anyway and the stance error reaches the caller)
    replant_max: int = 2
    # ... and once it has stepped, until the stance triangle's inradius is at least this share of the
    # nominal footprint's (one that barely admits the stance leaves the CoM a few mm beyond the margin)
    replant_inradius_frac: float = 0.5
    # After a walk with a load (below), a target this much higher than the swing foot is approached by
    # lifting first: the foot rises in place to the target's height, then moves over (wbc_qp's swing goes
    # straight at its goal, through whatever stands between, like a box's rim the walk stopped in front of)
    lift_first_min_m: float = 0.15
    lift_first_tol_m: float = 0.05  # ... until the foot is this close to the point above where it stood
    lift_first_max_s: float = 3.0  # ... or this long after the reach began (its landing and CoM shift included)
    # ... only while carrying at least this load (x the robot's mass_scale), as fitted by wbc_qp's
    # observer in the reach the walk interrupted: the bag hangs on the shank around the foot, and the
    # extra second of a lift costs unloaded reaches in 5 s workspace episodes (218 vs 226 of 300)
    lift_first_min_load_kg: float = 0.5
    hang_s: float = 0.03  # a stance foot without contact this long probes down instead of being a contact
    probe_depth_m: float = 0.01  # ... toward a point this far below where it hangs
    w_force_track: float = 1.0  # WBC weight on |f - f_mpc|^2 (per N^2)
    w_swing: float = 100.0
    swing_kp: float = 600.0
    swing_kd: float = 50.0

    def __post_init__(self):
        # parse_arg turns these into PedibenchErrors that name the setting
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"{f.name}={v}: expected a finite value >= 0")
        if not self.replant_inradius_frac <= 1.0:
            raise ValueError(f"replant_inradius_frac={self.replant_inradius_frac}: expected a share in [0, 1]")
        if self.mpc_period_s <= 0 or self.v_max_m_s <= 0 or self.goal_tol_m <= 0:
            raise ValueError("mpc_period_s, v_max_m_s and goal_tol_m must be > 0")
        if self.three_legs not in THREE_LEG_POLICIES:
            raise ValueError(f"three_legs={self.three_legs!r}: expected one of {', '.join(THREE_LEG_POLICIES)}")
        if self.gait.kind not in FOUR_LEG_KINDS or {self.gait3.kind, self.gait3_load.kind} - set(THREE_LEG_KINDS):
            raise ValueError(
                f"gait {self.gait.kind!r} must be four-legged, gait3 {self.gait3.kind!r} and gait3_load "
                f"{self.gait3_load.kind!r} three-legged"
            )


class LocomotionQP(WholeBodyQP):
    """``WholeBodyQP`` plus swing-foot tasks for any set of legs and tracking of desired contact forces.

    Set ``swing_refs`` ({leg: SwingRef}) and ``force_refs`` ((n_legs, 3) N or None) before
    ``solve``; the base class builds every other term (dynamics, friction, torque and joint limits,
    CoM, base height, orientation, posture). ``refs.swing_pos`` must be None.
    """

    def __init__(self, robot: RobotModel, cfg: WbcConfig, w_swing: float, kp: float, kd: float, w_force: float):
        super().__init__(robot, cfg)
        self.w_swing, self.swing_kp, self.swing_kd, self.w_force = w_swing, kp, kd, w_force
        self.swing_refs: dict[int, SwingRef] = {}
        self.force_refs: np.ndarray | None = None

    def cost_terms(
        self, lay: VariableLayout, q: np.ndarray, v: np.ndarray, refs: TaskRefs, contacts: tuple[int, ...]
    ) -> list[CostTerm]:
        terms = super().cost_terms(lay, q, v, refs, contacts)
        for leg, ref in self.swing_refs.items():
            terms.append(
                foot_position_task(
                    f"swing_{self.robot.spec.legs[leg]}",
                    self.foot_jacobian(leg),
                    self.foot_position(leg),
                    self.foot_drift(leg),
                    v,
                    ref.pos,
                    ref.vel,
                    ref.acc,
                    self.swing_kp,
                    self.swing_kd,
                    self.w_swing,
                )
            )
        if self.force_refs is not None and self.w_force > 0 and contacts:
            terms.append(force_tracking_task(lay, self.force_refs[list(contacts)], self.w_force))
        return terms


# Planner settings in metres are ANYmal C's sizes: on another robot they are multiplied by its
# ``RobotSpec.length_scale`` (exactly 1.0 for ANYmal C), as the whole-body settings are (wbc_qp.for_robot).
LENGTH_SETTINGS = (
    "rough_spread_m",
    "goal_tol_m",
    "near_m",
    "stall_progress_m",
    "heading_dist_m",
    "com_lead_max_m",
    "replan_tol_m",
    "lift_first_min_m",
    "lift_first_tol_m",
    "reach_radius_m",
    "reach_radius3_m",
    "reach_fwd_min_m",
    "reach_fwd_max_m",
    "reach_out_m",
    "over_back_margin_m",
    "reachable_margin_m",
    "walk_min_m",
    "probe_depth_m",
)


def scale_gait(cfg: GaitConfig, length_scale: float) -> GaitConfig:
    """A gait for a robot ``length_scale`` times ANYmal C's size: heights and steps scaled with it, the
    period with its square root (a pendulum's time: dynamically similar walking at the same duty)."""
    return replace(
        cfg,
        period_s=cfg.period_s * math.sqrt(length_scale),
        swing_height_m=cfg.swing_height_m * length_scale,
        max_step_m=cfg.max_step_m * length_scale,
    )


def for_robot(cfg: MpcWbcConfig, robot: RobotModel) -> MpcWbcConfig:
    """``cfg`` with its ``LENGTH_SETTINGS`` and both whole-body configs scaled to ``robot`` (unchanged for ANYmal C)."""
    scale = robot.spec.length_scale
    if scale == 1.0:
        return cfg
    return replace(
        cfg,
        wbc_walk=wbc_for_robot(cfg.wbc_walk, robot),
        wbc_walk3=wbc_for_robot(cfg.wbc_walk3, robot),
        gait3=scale_gait(cfg.gait3, scale),
        gait3_load=scale_gait(cfg.gait3_load, scale),
        wbc_reach=wbc_for_robot(cfg.wbc_reach, robot),
        **{k: getattr(cfg, k) * scale for k in LENGTH_SETTINGS},
    )


def _distance_to_hull(p: np.ndarray, pts: np.ndarray) -> float:
    """Distance (m) from ``p`` (2,) to the support of ``pts`` (k, 2): a point, a segment or a triangle (0 inside)."""
    if len(pts) == 1:
        return float(np.linalg.norm(p - pts[0]))
    if len(pts) >= 3 and support_margin(p, pts[:3]) >= 0:
        return 0.0
    best = np.inf
    for i in range(len(pts)):
        a, b = pts[i], pts[(i + 1) % len(pts)]
        t = np.clip((p - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * (b - a)))))
    return best


THREE_LEG_MODES = ("walk3", "stopping3", "hold3")  # the foot kept up, the gait on three legs


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class MpcWbcController:
    """The ``mpc_wbc`` controller. Targets are (3,) m in the CONTROL frame locked at ``reset``."""

    target_frame = Frame.CONTROL
    control_dt_s: float | None = None  # every physics step (torques)
    walks = True  # it steps to far targets (task scenes that need walking are attempted: pedibench.control.protocol)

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
        self.reach_shift_xy = _incenter(feet0[stance, :2]) - com0[:2]  # heading frame: base motion in wbc_qp's shift
        self.nominal_inradius_m = support_margin(_incenter(feet0[stance, :2]), feet0[stance, :2])
        self.three_leg_feet_xy = three_leg_footprint(self.nominal_feet_xy, self.reach_shift_xy)
        self.leg_cols = [robot.pin_v_index[list(robot.spec.leg_joint_indices(leg))] for leg in robot.spec.legs]
        self.n_mpc_failures = 0
        self.n_qp_failures = 0
        self.mpc_solve_times_s: list[float] = []
        self._reset_done = False

    # ------------------------------------------------------------------ lifecycle
    def reset(self, robot: RobotModel, state: RobotState) -> None:
        cfg, r = self.cfg, self.robot
        self.frame = ControlFrame.lock(state)
        self.mpc = ConvexMpc(r.total_mass_kg, self.inertia_body, cfg.mpc)
        self.wbc = LocomotionQP(r, cfg.wbc_walk, cfg.w_swing, cfg.swing_kp, cfg.swing_kd, cfg.w_force_track)
        self.wbc3 = LocomotionQP(r, cfg.wbc_walk3, cfg.w_swing, cfg.swing_kp, cfg.swing_kd, cfg.w_force_track)
        self.gait4 = Gait(cfg.gait, self.nominal_feet_xy)
        self.gait3 = Gait(cfg.gait3, self.three_leg_feet_xy, lifted_leg=r.spec.swing_index)
        self.gait3_load = Gait(cfg.gait3_load, self.three_leg_feet_xy, lifted_leg=r.spec.swing_index)
        self.gait4.reset(state.time_s)
        self.gait3.reset(state.time_s)
        self.gait3_load.reset(state.time_s)
        self.gait = self.gait4  # the one in use: gait3 while walking on three legs
        self.foot_ref = FootReference(cfg.foot3)
        self.walk3_pending = False  # three_legs="always": walk on three legs once wbc_qp's swing has begun
        self.n_walks3 = 0
        self.time_in_three_leg_modes_s = 0.0
        self.rough_seen = False
        self.walk3_start_t: float | None = None  # the first lift-off of a walk on three legs
        self.target_prev: np.ndarray | None = None
        self.target_vel = np.zeros(3)
        self.reach = WbcQPController(r, self._wbc_reach_given)
        self.mode = "init"
        self.best_dist: float = np.inf  # walking progress, for the stall check
        self.best_t: float = state.time_s
        self.mode_t0 = state.time_s
        self.planned_target: np.ndarray | None = None
        self.goal_xy = state.base_pos_world[:2].copy()
        self.goal_yaw = self._yaw(state)
        self.v_cmd = np.zeros(2)  # world frame
        self.final_approach = False
        self.goal_local = (0.0, 0.0)
        self.com_des_xy: np.ndarray | None = None  # integrated command: the MPC's position reference
        self.com_des_t = state.time_s
        self.yaw_rate_cmd = 0.0
        self.t_prev = state.time_s
        self.mpc_sol: MpcSolution | None = None
        self.mpc_t = -np.inf  # time of the plan in use
        self.mpc_next_t = -np.inf
        self.ground_z = np.array(state.foot_pos_world[:, 2], float)  # last contact height per leg
        self.last_contact_t = np.full(r.spec.n_legs, state.time_s)
        self.hold_yaw = self._yaw(state)
        self.last_tau: np.ndarray | None = None
        self.fail_streak = 0
        self.hold_joint_pos: np.ndarray | None = None
        self.n_mpc_failures = 0
        self.n_qp_failures = 0
        self.n_qp_retries = 0
        self.mpc_solve_times_s = []
        self.n_walks = 0
        self.n_replants = 0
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
    def reach_point(
        self, base_xy: np.ndarray, yaw: float, target_z: float, base_z: float, radius_m: float | None = None
    ) -> np.ndarray:
        """(2,) where, for a base at ``base_xy``/``yaw``, a target at height ``target_z`` is best reached
        (``radius_m``: the comfortable reach radius, default ``reach_radius_m``)."""
        cfg = self.cfg
        radius = cfg.reach_radius_m if radius_m is None else radius_m
        dz = target_z - (base_z + self.hip_offset[2])
        fwd = math.sqrt(max(radius**2 - dz * dz, 0.0))
        fwd = min(max(fwd, cfg.reach_fwd_min_m), cfg.reach_fwd_max_m)
        side = -1.0 if self.hip_offset[1] < 0 else 1.0
        local = self.hip_offset[:2] + np.array([fwd, side * cfg.reach_out_m])
        return base_xy + yaw_rotation(yaw)[:2, :2] @ local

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
        if self.mode == "reach" and self.reach._begun and self.reach.swing_p is None:
            return self.reach  # landing / CoM shift under way: the base is in transit, its reach is the begun one
        r, probe = self.robot, self._goal_probe
        m, data = r.pin_model, self._probe_data
        pin.forwardKinematics(m, data, r.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad))
        # the attributes that wbc_qp's _begin sets and clamp_target reads (the probe never computes a command)
        probe.frame = ControlFrame.lock(state)
        probe.hip_world = data.oMi[self._hfe_joint].translation.copy()
        probe.hip_in_control = probe.frame.from_world(probe.hip_world)
        probe.ground_z = float(state.foot_pos_world[list(r.spec.stance_indices), 2].mean())
        return probe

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
        if self.mode != "reach" or not self.reach._begun:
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
        R = state.rotation_base_to_world
        hip = state.base_pos_world + R @ self.hip_offset
        if self.mode == "reach" and getattr(self.reach, "_begun", False):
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

    def needs_walk(self, state: RobotState, target_world: np.ndarray) -> bool:
        """True if ``wbc_qp`` does not reach the target from here (``reachable``) and walking would
        bring it materially closer."""
        cfg, r = self.cfg, self.robot
        if self.reachable(state, target_world):
            return False
        stance = list(r.spec.stance_indices)
        ground = float(state.foot_pos_world[stance, 2].mean())
        tz = max(float(target_world[2]), ground + cfg.wbc_reach.swing_min_height_m)
        best = self.reach_point(state.base_pos_world[:2], self._yaw(state), tz, state.base_pos_world[2])
        return bool(np.linalg.norm(best - target_world[:2]) > cfg.walk_min_m)

    def plan(self, state: RobotState, target_world: np.ndarray, three_legs: bool = False) -> None:
        """Pick the base goal pose for ``target_world``.

        The goal heading is the bearing from the base to the goal itself, so the robot walks
        straight ahead to it;
        the goal puts the target at the reach point after ``wbc_qp``'s CoM shift (``three_legs``:
        the base walks already shifted, the target at the reach point of the base itself).
        """
        cfg = self.cfg
        base_xy = state.base_pos_world[:2]
        tz, bz = float(target_world[2]), float(state.base_pos_world[2])
        yaw = self._yaw(state)
        d = target_world[:2] - base_xy
        if np.linalg.norm(d) > cfg.heading_dist_m:
            yaw = math.atan2(d[1], d[0])
        # the target's offset from the base goal in the heading frame: the reach point, then wbc_qp's shift
        local = self.reach_point(np.zeros(2), 0.0, tz, bz, cfg.reach_radius3_m if three_legs else None)
        if not three_legs:
            local = local + self.reach_shift_xy
        goal = base_xy
        d_r = float(np.linalg.norm(d))
        if three_legs and d_r > max(abs(float(local[1])), cfg.heading_dist_m):
            # the walk starts just beyond the reach: the goal lies near the base, so its bearing is no
            # heading; face the target instead, with it at the reach point's lateral offset
            yaw = math.atan2(d[1], d[0]) - math.asin(float(local[1]) / d_r)
        for _ in range(0 if three_legs else 4):  # fixed point: heading toward the goal that this heading gives
            goal = target_world[:2] - yaw_rotation(yaw)[:2, :2] @ local
            step = goal - base_xy
            if np.linalg.norm(step) < cfg.heading_dist_m:
                break
            yaw = math.atan2(step[1], step[0])
        goal = target_world[:2] - yaw_rotation(yaw)[:2, :2] @ local
        self.goal_xy, self.goal_yaw = goal, yaw
        self.goal_local = (float(local[0]), float(local[1]))
        self.final_approach = False

    def _update_command(self, state: RobotState, dt: float) -> tuple[float, float]:
        """Velocity/yaw-rate command toward the goal (acceleration limited); returns (distance, yaw error)."""
        cfg = self.cfg
        yaw = self._yaw(state)
        e = self.goal_xy - state.base_pos_world[:2]
        dist = float(np.linalg.norm(e))
        self.final_approach |= dist <= cfg.heading_dist_m
        Rh = yaw_rotation(yaw)[:2, :2]
        if self.final_approach and self.planned_target is not None:
            # Final approach without sideways steps (no heading error becomes a placement error): turn on the spot
            # so the target lies at the reach point's lateral offset, and step only forward or back.
            d = self.planned_target[:2] - state.base_pos_world[:2]
            r = float(np.linalg.norm(d))
            x_des, y_des = self.goal_local
            if r > abs(y_des) + 1e-3:
                aim = math.atan2(d[1], d[0]) - math.asin(y_des / r)
                e_fwd = math.sqrt(r * r - y_des * y_des) - x_des
            else:  # the target is (nearly) under the base: back straight off
                aim, e_fwd = yaw, -x_des
            e_yaw = e_final = _wrap(aim - yaw)
            dist = abs(e_fwd)
            e_h = np.array([e_fwd, 0.0])
        else:
            # heading control: face the goal while far from it
            yaw_goal = math.atan2(e[1], e[0])
            if abs(_wrap(yaw_goal - yaw)) > 0.5 * math.pi:
                yaw_goal = self.goal_yaw  # a goal behind: back up rather than turn around
            e_yaw = _wrap(yaw_goal - yaw)
            e_final = _wrap(self.goal_yaw - yaw)
            e_h = Rh.T @ e
        # trapezoid: cruise, then brake at dec_m_s2 so the robot arrives without overshoot
        speed = min(cfg.pos_gain_1_s * dist, math.sqrt(2.0 * cfg.dec_m_s2 * max(dist - 0.5 * cfg.goal_tol_m, 0.0)))
        v_h = e_h * (speed / dist) if dist > 1e-9 else np.zeros(2)
        if self.mode == "walk3":  # the goal moves with a moving target
            v_h = v_h + Rh.T @ self.target_vel[:2]
        # blind roughness estimate: the spread of the heights where the feet last stood; rough
        # ground halves the forward speed limit at most
        v_top = cfg.v3_max_m_s if self.mode in THREE_LEG_MODES else cfg.v_max_m_s
        spread = float(np.ptp(self.ground_z[~self.gait.lifted]))
        slow = min(max((spread - cfg.rough_spread_m) / cfg.rough_spread_m, 0.0), 1.0)
        v_fwd = v_top * (1.0 - (1.0 - cfg.rough_speed_factor) * slow)
        v_h[0] = np.clip(v_h[0], -cfg.v_lat_max_m_s, v_fwd)
        v_h[1] = np.clip(v_h[1], -cfg.v_lat_max_m_s, cfg.v_lat_max_m_s)
        if abs(e_yaw) > 0.6:  # turn first, mostly on the spot
            v_h *= 0.3
        v_des = Rh @ v_h
        dv = v_des - self.v_cmd
        n = np.linalg.norm(dv)
        if n > cfg.acc_max_m_s2 * dt:
            dv *= cfg.acc_max_m_s2 * dt / n
        self.v_cmd = self.v_cmd + dv
        w_des = float(np.clip(cfg.yaw_gain_1_s * e_yaw, -cfg.yaw_rate_max_rad_s, cfg.yaw_rate_max_rad_s))
        self.yaw_rate_cmd += float(np.clip(w_des - self.yaw_rate_cmd, -2.0 * dt, 2.0 * dt))
        return dist, e_final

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
            three = walk and self._three_legs(state)
            if three and self.mode == "init":  # a standing start ("always"): lift the foot first (wbc_qp)
                self._enter_reach(state)
                self.walk3_pending = True
            elif three:
                self.plan(state, target_world, three_legs=True)
                if self.mode != "walk3":
                    self._enter_walk3(state)
            elif self.mode in THREE_LEG_MODES:
                if walk:  # three_legs="off" set after the foot went up cannot happen: a config is frozen
                    raise PedibenchError("mpc_wbc: a walk from a three-legged mode must stay on three legs")
                if self.mode == "walk3":  # reachable now: walk on to the re-planned goal, then hold
                    self.plan(state, target_world, three_legs=True)
            elif walk:
                self.plan(state, target_world)
                if self.mode != "walk":
                    if self.mode == "reach" and self.reach._begun:
                        # the load wbc_qp's observer fitted at the foot: carried along on the walk
                        self.carried_kg = float(self.reach.observer.foot_mass_kg)
                    self._enter("walk", t)
                    self.n_walks += 1
                    self.com_des_xy = None
                    self.gait.start(t, first_leg=self._first_swing_leg(state))
            elif self.mode == "init":
                self._enter_reach(state)
            elif self.mode == "walk":  # a close target while walking: stop here, then reach
                self.gait.stop()
                self._enter("stopping", t)
        if self.mode == "reach" and self.walk3_pending and self._foot_up_for(state) >= cfg.lift_wait_s:
            self.walk3_pending = False
            if self.needs_walk(state, target_world):
                self.plan(state, target_world, three_legs=True)
                self._enter_walk3(state)
        if self.mode == "reach":
            begun = self.reach._begun
            try:
                cmd = self.reach.compute(state, self.reach.frame.from_world(self._lift_first(state, target_world)))
            except PedibenchError as exc:
                # only wbc_qp's _begin (stance_on_feet on the landed feet) raises: the feet moved after
                # the footprint check in settle, or the reach began without a walk
                if begun or self.n_replants >= cfg.replant_max:
                    raise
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
            self._brake(dt)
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
            self.plan(state, target_world, three_legs=True)  # the goal follows a moving target at once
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
            self._brake(dt)
            if self.mode == "stopping3" and self.gait.all_down:
                self._enter("hold3", t)
        if self.mode == "replant":
            self._brake(dt)
            # every leg has lifted off since the re-plant began (or the gait is stuck): stop and settle
            stepped = bool(np.all(self.gait.swing_t0 >= self.mode_t0))
            if stepped or t - self.mode_t0 > 3.0 * cfg.gait.period_s:
                self.gait.stop()
                self._enter("stopping", t)
        return self._locomotion_step(state)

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
        if self.mode != "reach" or not self.reach._begun or self.reach.swing_p is None:
            return -np.inf
        return state.time_s - (self.reach.t0 + self.reach.cfg.shift_duration_s)

    def foot_up(self, state: RobotState) -> bool:
        """True while the pedipulating foot is off the ground: wbc_qp's swing, or walking on three legs."""
        return self.mode in THREE_LEG_MODES or self._foot_up_for(state) >= 0.0

    def carrying(self) -> bool:
        """True while the foot holds a load (``wbc_qp``'s observer, ``lift_first_min_load_kg``)."""
        if self.mode != "reach" or not self.reach._begun:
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
        if self.mode == "reach" and self.reach._begun:
            self.carried_kg = float(self.reach.observer.foot_mass_kg)
        if self.mode == "reach" and self.reach.swing_p is not None:  # continue wbc_qp's own swing reference
            self.foot_ref.reset(self.reach.swing_p, self.reach.swing_v)
        elif self.mode not in THREE_LEG_MODES:
            self.foot_ref.reset(state.foot_pos_world[r.spec.swing_index])
        self.gait4.stop()
        if self.mode not in THREE_LEG_MODES:  # (a schedule is not switched mid-swing)
            loaded = self.carried_kg >= self.cfg.lift_first_min_load_kg * r.spec.mass_scale
            self.gait = self.gait3_load if loaded else self.gait3
        self.wbc = self.wbc3
        stance = list(r.spec.stance_indices)
        self.ground_z[stance] = state.foot_pos_world[stance, 2]
        self.walk3_pending = False
        self._enter("walk3", t)
        self.n_walks += 1
        self.n_walks3 += 1
        self.com_des_xy = None
        # with a load, hopping straight off wbc_qp's reach pose fell (carry); without one the settle is not
        # used: on Go2's test walk it changed the first steps' timing and the trunk tilted 31 deg
        loaded_start = from_reach and self.gait is self.gait3_load and self.carried_kg > 0
        self.walk3_start_t = t + (self.cfg.walk3_settle_s if loaded_start else 0.0)
        if self.walk3_start_t <= t:
            self.gait.start(t, first_leg=self._first_swing_leg(state))

    def _lifted_foot_ref(self, state: RobotState) -> SwingRef:
        """The lifted foot's reference: the target clamped to the reach from here (wbc_qp's clamp), filtered."""
        goal = self._stance_reach(state).clamp_target(self.target_world)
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
        hip_z = float((state.base_pos_world + state.rotation_base_to_world @ self.hip_offset)[2])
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
            r, need = support_margin(_incenter(tri), tri), self.cfg.replant_inradius_frac * self.nominal_inradius_m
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
        self.v_cmd = np.zeros(2)
        self.yaw_rate_cmd = 0.0
        self.com_des_xy = None
        self.gait.start(t, first_leg=self._first_swing_leg(state))
        cmd = self._locomotion_step(state)
        return dataclasses.replace(cmd, info={**(cmd.info or {}), "replanted": True})

    def _first_swing_leg(self, state: RobotState) -> int:
        """A leg of the gait group whose lift-off leaves the CoM closest to the remaining support."""
        r = self.robot
        m, d = r.pin_model, self.wbc.data
        q = r.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
        com = pin.centerOfMass(m, d, q)[:2]
        best, best_d = r.spec.swing_index, np.inf
        up = self.gait.lifted
        for off in np.unique(self.gait.offsets[~up]):
            group = np.flatnonzero((self.gait.offsets == off) & ~up)
            rest = state.foot_pos_world[(self.gait.offsets != off) & ~up, :2]
            dist = _distance_to_hull(com, rest)
            if dist < best_d - 1e-3:
                best, best_d = int(group[0]), dist
        return best

    def _brake(self, dt: float) -> None:
        a = self.cfg.acc_max_m_s2 * dt
        n = float(np.linalg.norm(self.v_cmd))
        self.v_cmd = self.v_cmd * (max(0.0, n - a) / n) if n > 0 else self.v_cmd
        self.yaw_rate_cmd -= float(np.clip(self.yaw_rate_cmd, -2.0 * dt, 2.0 * dt))

    def _enter(self, mode: str, t: float) -> None:
        self.mode, self.mode_t0 = mode, t
        self.best_dist, self.best_t = np.inf, t

    def _enter_reach(self, state: RobotState, after_walk: bool = False) -> None:
        self.reach.reset(self.robot, state)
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

    def _locomotion_step(self, state: RobotState) -> JointCommand:
        """One physics step of MPC (when due) + whole-body QP, following the gait."""
        cfg, r = self.cfg, self.robot
        t = state.time_s
        if self.mode == "reach":
            raise PedibenchError("mpc_wbc: locomotion step in reach mode")
        if self.mode in THREE_LEG_MODES:
            self.time_in_three_leg_modes_s += self.dt_last
        stance = self.gait.update(t, state.foot_pos_world, state.foot_contact)
        for i in np.flatnonzero(stance & state.foot_contact):
            self.ground_z[i] = state.foot_pos_world[i, 2]
        self.last_contact_t[state.foot_contact] = t
        # a stance foot without contact for a while (stepped off a bump, released late) is no
        # contact for the whole-body QP: it probes down instead
        hanging = stance & (t - self.last_contact_t > self.cfg.hang_s)
        stance = stance & ~hanging
        q = r.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
        v = r.pin_v(state.base_linvel_base, state.base_angvel_base, state.joint_vel_rad_s)
        yaw = self._yaw(state)
        self.gait.plan_footholds(
            t, state.base_pos_world[:2], yaw, state.base_linvel_world[:2], self.v_cmd, self.yaw_rate_cmd
        )
        swinging = np.flatnonzero(self.gait.swinging)
        for i in swinging:  # blind: a foothold is as high as the ground where the legs stand
            self.gait.foothold[i, 2] = self._ground_mean()
        info: dict = {"mode": self.mode, "mpc_failed": False, "qp_failed": False}
        if t >= self.mpc_next_t - 1e-9:
            self.mpc_next_t = t + cfg.mpc_period_s
            self._solve_mpc(state, info)
        forces = self._current_forces(t, stance)
        contacts = tuple(int(i) for i in np.flatnonzero(stance))
        self.wbc.swing_refs = {int(i): self.gait.swing_ref(int(i), t) for i in swinging}
        for i in np.flatnonzero(self.gait.lifted):
            self.wbc.swing_refs[int(i)] = self._lifted_foot_ref(state)
        for i in np.flatnonzero(hanging):
            down = self.cfg.gait.late_descent_m_s
            self.wbc.swing_refs[int(i)] = SwingRef(
                state.foot_pos_world[i] - np.array([0.0, 0.0, self.cfg.probe_depth_m]),
                np.array([0.0, 0.0, -down]),
                np.zeros(3),
            )
        self.wbc.force_refs = forces
        refs = self._wbc_refs(state, yaw)
        f_load = self._carried_load_force()
        if f_load is not None:  # its share of the base dynamics (last step's foot Jacobian, as wbc_qp's observer)
            refs = dataclasses.replace(
                refs, ext_wrench_base=self.wbc.foot_jacobian(r.spec.swing_index)[:, :6].T @ f_load
            )
        try:
            sol = self.wbc.solve(q, v, refs, contacts)
        except QPFailure as exc:
            # retry once on the feet that really touch the ground, without the MPC forces (a foot
            # held as a contact while it hangs in the air makes the QP inconsistent on rough ground)
            touching = tuple(i for i in contacts if state.foot_contact[i])
            if len(touching) < 2 or touching == contacts:
                return self._safe_hold(state, q, contacts, info, exc)
            self.wbc.force_refs = None
            self.wbc.swing_refs = {
                i: self.wbc.swing_refs.get(i) or self._hold_ref(state, i)
                for i in range(len(stance))
                if i not in touching
            }
            try:
                sol = self.wbc.solve(q, v, refs, touching)
            except QPFailure as exc2:
                return self._safe_hold(state, q, touching, info, exc2)
            self.n_qp_retries += 1
            info["qp_retried"] = True
        self.last_wbc = sol
        self.fail_streak = 0
        self.hold_joint_pos = None
        lim = cfg.wbc_walk.torque_limit_nm
        tau = sol.tau_nm
        if f_load is not None:  # the joints hold the load: J_s' f_load less torque (wbc_qp does the same)
            tau = tau - r.joints_from_pin_v(self.wbc.foot_jacobian(r.spec.swing_index).T @ f_load)
        tau = np.clip(tau, -lim, lim)
        self.last_tau = tau
        return JointCommand(torque_ff_nm=tau, info=info)

    def _carried_load_force(self) -> np.ndarray | None:
        """(3,) N, world: the load at the lifted foot (the mass ``wbc_qp``'s observer fitted before the walk,
        its weight and its inertia at the reference's acceleration), None when nothing is carried."""
        if self.mode not in THREE_LEG_MODES or self.carried_kg <= 0 or not self.wbc.built:
            return None
        acc = self.wbc.swing_refs[self.robot.spec.swing_index].acc
        return -self.carried_kg * (np.array([0.0, 0.0, 9.81]) + acc)

    def _ground_mean(self) -> float:
        """Mean height (m) where the legs the gait walks on last stood (a lifted foot's is stale)."""
        return float(np.mean(self.ground_z[~self.gait.lifted]))

    @staticmethod
    def _hold_ref(state: RobotState, leg: int) -> SwingRef:
        """A reference that keeps a foot where it is (a stance foot that lost its contact)."""
        return SwingRef(state.foot_pos_world[leg].copy(), np.zeros(3), np.zeros(3))

    def _wbc_refs(self, state: RobotState, yaw: float) -> TaskRefs:
        r = self.robot
        stance_z = self._ground_mean()
        posture = joint_vector_pin(r, r.nominal_joint_pos_rad)
        # no CoM position task while walking (com_kp = 0): the reference is the CoM that the whole-body
        # QP's Pinocchio data holds (once it has built a QP), else the base position
        com_xy = self.wbc.data.com[0][:2].copy() if self.wbc.built else state.base_pos_world[:2]
        return TaskRefs(
            com_xy=com_xy,
            com_vel_xy=self.v_cmd.copy(),
            base_z_m=stance_z + r.nominal_base_height_m,
            rotation_ref=yaw_rotation(yaw + 0.02 * self.yaw_rate_cmd),
            posture_pin=posture,
        )

    def _solve_mpc(self, state: RobotState, info: dict) -> None:
        cfg, r = self.cfg, self.robot
        mc = cfg.mpc
        N, dt = mc.horizon_steps, mc.dt_s
        t = state.time_s
        m, d = r.pin_model, self.wbc.data
        q = r.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
        v = r.pin_v(state.base_linvel_base, state.base_angvel_base, state.joint_vel_rad_s)
        com = pin.centerOfMass(m, d, q, v)
        vcom = d.vcom[0].copy()
        R = state.rotation_base_to_world
        rpy = rpy_from_rotation(R)
        x0 = srb_state(rpy, com, R @ state.base_angvel_base, vcom)
        contact = self.gait.contact_table(t, dt, N + 1)[1:]
        # position reference: the integrated velocity command, kept within com_lead_max_m of the CoM
        if self.com_des_xy is None:
            self.com_des_xy = com[:2].copy()
        else:  # integrated since the last MPC call, solved or not
            self.com_des_xy = self.com_des_xy + self.v_cmd * (t - self.com_des_t)
        if self.mode == "hold3":
            # standing on three feet where the walk left them: the CoM goes to the triangle's incentre, as in
            # wbc_qp's reach (left where the walk stopped, near an edge, a held stance sank at the torque limit)
            tri = state.foot_pos_world[list(r.spec.stance_indices), :2]
            self.com_des_xy = _incenter(tri)
        self.com_des_t = t
        lag = self.com_des_xy - com[:2]
        n = np.linalg.norm(lag)
        if n > cfg.com_lead_max_m:
            self.com_des_xy = com[:2] + lag * (cfg.com_lead_max_m / n)
        x_ref = np.zeros((N, 13))
        feet = np.empty((N, r.spec.n_legs, 3))
        z_ref = self._ground_mean() + self.com_height_m
        for k in range(N):
            tk = (k + 1) * dt
            x_ref[k, 2] = rpy[2] + self.yaw_rate_cmd * tk
            x_ref[k, 3:5] = self.com_des_xy + self.v_cmd * tk
            x_ref[k, 5] = z_ref
            x_ref[k, 8] = self.yaw_rate_cmd
            x_ref[k, 9:11] = self.v_cmd
            x_ref[k, 12] = x0[12]
            com_pred = np.array([*(com[:2] + self.v_cmd * tk), com[2]])
            for i in range(r.spec.n_legs):
                p = self.gait.foothold[i] if self.gait.swinging[i] else state.foot_pos_world[i]
                feet[k, i] = p - com_pred  # lever arms from the CoM's predicted path, not the reference's lead
        try:
            sol = self.mpc.solve(x0, x_ref, feet, contact)
            self.mpc_sol = sol
            self.mpc_solve_times_s.append(sol.solve_time_s)
        except MpcFailure:
            # keep following the previous plan (indexed by its age) while it lasts, else the even split
            self.n_mpc_failures += 1
            info["mpc_failed"] = True
            if self.mpc_sol is not None and t - self.mpc_t >= mc.dt_s * (N - 1):
                self.mpc_sol = None
            return
        self.mpc_t = t

    def _current_forces(self, t: float, stance: np.ndarray) -> np.ndarray:
        """(n_legs, 3) desired forces now: the MPC plan's step for this instant, or an even weight split."""
        n_legs = len(stance)
        if self.mpc_sol is not None:
            k = min(int((t - self.mpc_t) // self.cfg.mpc.dt_s), len(self.mpc_sol.forces_world_n) - 1)
            f = self.mpc_sol.forces_world_n[k].copy()
            f[~stance] = 0.0
            if np.any(f[stance, 2] > 0):
                return f
        f = np.zeros((n_legs, 3))
        if stance.any():
            f[stance, 2] = self.robot.total_mass_kg * 9.81 / stance.sum()
        return f

    def _safe_hold(self, state, q, contacts, info, exc: QPFailure) -> JointCommand:
        """Last torques for up to 3 steps, then PD at the held posture plus static gravity torques."""
        self.n_qp_failures += 1
        self.fail_streak += 1
        return safe_hold(self, state, q, contacts, dict(info, qp_failed=True, qp_status=exc.status))


_NESTED = ("gait", "gait3", "gait3_load", "foot3", "wbc_walk", "wbc_walk3", "wbc_reach")


_WBC_GROUPS = ("wbc_walk", "wbc_reach")  # whole-body QP configs whose scalars ``GROUP.FIELD=value`` sets


def parse_arg(arg: str | None) -> MpcWbcConfig:
    """Config from ``field=value`` overrides (planner fields; ``gait=crawl`` picks the gait kind;
    ``wbc_reach.foot_fade_m=0.3`` one scalar of the walking or reaching QP's config)."""
    cfg = MpcWbcConfig()
    if not arg:
        return cfg
    fields = {f.name: f for f in dataclasses.fields(MpcWbcConfig) if not dataclasses.is_dataclass(f.default)}
    fields.pop("mpc", None)
    changes: dict = {}
    for tok in (t.strip() for t in arg.split(",") if t.strip()):
        key, sep, val = tok.partition("=")
        if key == "gait" and sep:
            # the one gait to walk with: a four-legged one (the foot put down, three_legs off) or a
            # three-legged one (also from a standing start)
            try:
                if val in THREE_LEG_KINDS:
                    changes["gait3"] = changes["gait3_load"] = replace(cfg.gait3, kind=val, **THREE_LEG_TIMING[val])
                    changes["three_legs"] = "always"
                else:
                    changes["gait"] = replace(cfg.gait, kind=val)
                    changes["three_legs"] = "off"
            except ValueError as exc:
                raise PedibenchError(f"mpc_wbc: {exc}") from None
            continue
        group, dot, sub = key.partition(".")
        if dot and sep and group in _WBC_GROUPS:  # one scalar of a whole-body QP's config, e.g. wbc_reach.foot_fade_m
            wbc = changes.get(group, getattr(cfg, group))
            scalars = {
                f.name
                for f in dataclasses.fields(wbc)
                if isinstance(getattr(wbc, f.name), int | float | str) and not isinstance(getattr(wbc, f.name), bool)
            }
            if sub not in scalars:
                raise UnknownNameError(f"mpc_wbc {group} setting", sub, sorted(scalars))
            default = getattr(wbc, sub)
            try:
                changes[group] = replace(wbc, **{sub: type(default)(val)})
            except ValueError:
                raise PedibenchError(f"mpc_wbc setting {key}={val!r}: expected {type(default).__name__}") from None
            continue
        if not sep or key not in fields or key in _NESTED:
            valid = ["gait", *(k for k in fields if k not in _NESTED), *(f"{g}.FIELD" for g in _WBC_GROUPS)]
            raise UnknownNameError("mpc_wbc setting", key, valid)
        default = getattr(cfg, key)
        try:
            changes[key] = type(default)(val)
        except ValueError:
            raise PedibenchError(f"mpc_wbc setting {key}={val!r}: expected {type(default).__name__}") from None
    try:
        return replace(cfg, **changes)
    except ValueError as exc:
        raise PedibenchError(f"mpc_wbc: {exc}") from None


def make_mpc_wbc(robot: RobotModel, arg: str | None = None) -> MpcWbcController:
    """Factory: ``mpc_wbc`` or ``mpc_wbc:field=value,...`` (e.g. ``mpc_wbc:gait=crawl,v_max_m_s=0.3``)."""
    ctrl = MpcWbcController(robot, parse_arg(arg))
    if arg:
        ctrl.name = f"mpc_wbc:{arg}"
    return ctrl


def bench(quick: bool = True, robot: str = DEFAULT_ROBOT, rig=None) -> dict[str, float]:
    """MPC build+solve time, controller step time and realtime factor over one walking episode (ms, x).

    ``robot``: a robot name (``pedibench bench --robot``); the far step-response target is scaled by
    its ``length_scale``. ``rig``: the harness's ``BenchRig`` (``pedibench bench`` passes it), which runs
    the episode, so that this package needs no simulator.
    """
    from pedibench.robots.model import load_robot

    if rig is None:
        raise PedibenchError("mpc_wbc bench: needs the harness's BenchRig (run it through `pedibench bench`)")
    model = load_robot(robot)
    ctrl = make_mpc_wbc(model)
    duration = 4.0 if quick else 10.0
    L = model.spec.length_scale
    far = (1.6 * L, -0.4 * L, -0.1 * L)
    rec, wall = rig.timed_episode(ctrl, duration, far)
    ms = 1e3 * np.asarray(ctrl.mpc_solve_times_s[1:] or [np.nan])
    # on three legs: the same far target with the three-legged schedule from the standing start (wbc_qp
    # lifts RF, then the walk: from about 1.7 s on ANYmal C), physics included
    tripod = make_mpc_wbc(model, f"gait={DEFAULT_THREE_LEG_GAIT}")
    rec3, wall3 = rig.timed_episode(tripod, duration + 1.0, far)
    return {
        "mpc_wbc_mpc_solve_ms_median": float(np.median(ms)),
        "mpc_wbc_mpc_solve_ms_p99": float(np.percentile(ms, 99)),
        "mpc_wbc_step_ms_median": float(np.median(rec.compute_s) * 1e3),
        "mpc_wbc_realtime_factor": float(rec.t_s[-1] / wall),
        "mpc_wbc_tripod_realtime_factor": float(rec3.t_s[-1] / wall3),
        "mpc_wbc_tripod_walk_share": float(tripod.time_in_three_leg_modes_s / rec3.t_s[-1]),
    }
