"""``wbc_qp``: whole-body inverse-dynamics QP that reaches with the swing leg (ANYmal C: RF) while balancing
on the other three.

This module is the controller: phases and references, the clamp of the goal, the landing phase and
the safe hold after a failed QP. Its settings (``WbcConfig``, re-exported here) live in ``wbc_config``,
which the QP and the observer read too. The QP lives in two modules shared with ``mpc_wbc``:

- ``wbc_tasks``: task functions that each return their cost terms and the named constraint blocks,
  with row offsets computed from the block sizes;
- ``wbc_problem``: ``WholeBodyQP`` computes the Pinocchio kinematics of the state, composes the
  terms and blocks and solves (DAQP directly, OSQP through its own API, others via qpsolvers).

and ``wbc_observer`` holds the observer of the base wrench and of the load at the swing foot.

Each physics step (400 Hz) one QP is solved over ``x = [qdd (nv), f (3 n_c)]``: the free-flyer and
joint accelerations (Pinocchio's order, base twist in the base frame) and the world-frame contact
forces of the ``n_c`` stance feet.

- Equalities: the 6 unactuated rows of the dynamics ``M_b qdd + h_b = J_cb^T f``
  and zero stance-foot acceleration ``J_c qdd + Jdot_c v = 0``.
- Inequalities: inner friction pyramids (``|f_t| <= mu/sqrt(2) f_z`` per axis; ``mu`` the friction
  estimate, ``baselines/friction_estimate.py``, which is ``cfg.mu`` until a stance foot slides),
  ``f_min <= f_z <= f_max``, torque limits on ``tau = M_j qdd + h_j - J_cj^T f``,
  joint limits as acceleration bounds over a short horizon (knees never
  straighten), and in the swing phase the CoM, extrapolated over 0.25 s, kept
  3 cm inside the support triangle whatever the foot task asks.
- Weighted tasks (least squares on accelerations): swing-foot position PD with a
  saturated error, CoM ground projection toward a point inside the stance
  triangle, base height, base orientation (level, heading held), posture
  toward the three-leg stance posture, and small regularisation.

Phases: for ``shift_duration_s`` all four feet are stance feet while the CoM
moves to the triangle's incenter and the swing foot's normal force is bounded down to zero
(a smooth unloading, not a jump); then it becomes the swing foot and tracks a
reference that follows the target through a critically damped filter. The
goal is clamped to a reach ball around the swing leg's hip and above the ground, so a far
target stretches the leg toward it without dragging the robot over (reported
as ``info["unreachable"]``).

Lengths in the settings (``LENGTH_SETTINGS``) are ANYmal C's sizes; on another robot they are
multiplied by its ``RobotSpec.length_scale`` (``for_robot``), exactly 1.0 for ANYmal C.

The base-wrench observer estimates what the model misses on the base (a sustained push, mostly)
from the last step's measured motion and applied torques; the estimate enters the base dynamics
and the CoM target leans against it (a held foot pushed off its goal also holds against the push at
the foot: ``foot_hold``). From the swing leg's joints it also fits a mass hanging at the
foot (a payload, a bag: downward only, up to ``foot_load_max_n``), whose weight and inertia at the
commanded foot acceleration the joints then hold as a known external force at the foot.

Output: joint torques only (``JointCommand(torque_ff_nm=tau)``, PD off). The
MuJoCo model is generated from the same Pinocchio model, so inverse dynamics
needs no PD to mop up model error; a failed QP falls back to a safe hold
(last torques for a few steps, then PD at the held posture with a static
gravity feed-forward) and reports ``info["qp_failed"] = True``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import replace

import numpy as np
import pinocchio as pin
import qpsolvers
from pedibench.baselines.brace import BraceConfig, CoMBrace
from pedibench.baselines.drive_model import drive_for
from pedibench.baselines.friction_estimate import (
    FORCE_RATIO_EPS_N,
    FrictionEstimateConfig,
    FrictionEstimator,
    slide_against,
)
from pedibench.baselines.gait import min_jerk
from pedibench.baselines.support_geometry import incenter
from pedibench.baselines.wbc_config import (
    FORCE_SETTINGS,
    LENGTH_SETTINGS,
    WbcConfig,
    check_ranges,
    for_robot,
    setting_value,
)
from pedibench.baselines.wbc_high_reach import HighReach
from pedibench.baselines.wbc_observer import BaseWrenchObserver
from pedibench.baselines.wbc_problem import (
    TaskRefs,
    WholeBodyQP,
    installed_solvers,
    joint_vector_pin,
)

from pedibench.control.landing import Landing
from pedibench.control.stance import stance_on_feet, support_margin, three_leg_stance
from pedibench.control.stand import static_stance_torques
from pedibench.core.errors import PedibenchError, QPFailure, UnknownNameError, check_target
from pedibench.core.frames import ControlFrame, Frame, yaw_rotation
from pedibench.core.state import JointCommand, RobotState, is_estimate
from pedibench.robots.model import RobotModel
from pedibench.robots.spec import DEFAULT_ROBOT

# the settings live in wbc_config (read by the QP and the observer too); wbc_qp is where users find them
__all__ = ["FORCE_SETTINGS", "LENGTH_SETTINGS", "WbcConfig", "WbcQPController", "for_robot", "make_wbc_qp", "parse_arg"]


def _norm(x: np.ndarray) -> float:
    """``np.linalg.norm`` of a contiguous 1-D float array (a dot, then sqrt) without its argument handling (a few
    us per call, some ten calls per step); matches it bit for bit on the reference build
    (tests/test_wbc_float_paths.py)."""
    return math.sqrt(x.dot(x))


def _dist(a: list[float], b: list[float]) -> float:
    """``np.linalg.norm(np.subtract(a, b))`` of two 3-vectors given as floats, the same arithmetic (a dot of the
    differences, then sqrt)."""
    (ax, ay, az), (bx, by, bz) = a, b
    dx, dy, dz = ax - bx, ay - by, az - bz
    return math.sqrt(dx * dx + dy * dy + dz * dz)


_MIN_JERK_END = min_jerk(1.0)  # the profile's end: where it stays for the whole swing


def _min_jerk(s: float) -> tuple[float, float, float]:
    """``min_jerk(s)``, its end value reused once the profile is over (``min_jerk`` clamps s to [0, 1])."""
    return _MIN_JERK_END if s >= 1.0 else min_jerk(s)


def _side(y: float) -> float:
    """``np.sign(y) or -1.0`` on a float: 1 left of the centre line, -1 right of it or on it (NaN stays NaN)."""
    return 1.0 if y > 0 else -1.0 if y < 0 or y == 0 else y


class WbcQPController:
    """The ``wbc_qp`` controller: phases, references and safe hold around ``WholeBodyQP``.

    Targets are (3,) m in the CONTROL frame, locked from the state given to ``reset``.
    """

    target_frame = Frame.CONTROL
    control_dt_s: float | None = None  # every physics step

    def __init__(self, robot: RobotModel, cfg: WbcConfig | None = None):
        self.robot = robot
        # the settings in force: the given ones (ANYmal C's sizes) with their lengths scaled to the robot
        self.cfg = for_robot(cfg or WbcConfig(), robot)
        # results are keyed by name: the default solver keeps the bare name, another one is named
        self.name = "wbc_qp" if self.cfg.solver == WbcConfig.solver else f"wbc_qp:{self.cfg.solver}"
        self.qp = WholeBodyQP(robot, self.cfg)
        self.n_qp_failures = 0
        self.last_failure: QPFailure | None = None
        self.solve_times_s: list[float] = []
        self.stance_joint_pos = _stance_posture(robot)
        self.landing = Landing(robot)
        self.friction = friction_estimator(self.cfg, robot.spec.n_legs)  # renewed by reset
        self.brace = com_brace(self.cfg)  # renewed by reset
        self._begun = False
        self._reset_done = False

    def reset(self, robot: RobotModel, state: RobotState) -> None:
        r = self.robot
        self.qp = WholeBodyQP(r, self.cfg)
        self.qp.drive = drive_for(self.cfg.drive_model, r, state)  # the joints' damping and friction in the model
        self.frame = ControlFrame.lock(state)
        self.landing.reset(state)
        self.t0 = state.time_s
        self.t_prev = state.time_s
        self.stance = r.spec.stance_indices
        self._swing = r.spec.swing_index  # the spec computes it on each read
        self._stance_idx = np.array(self.stance)  # fancy index of the stance feet (the list's rows, cached)
        self._stance_xy_flat = 3 * self._stance_idx[:, None] + np.arange(2)  # their x, y in a (n_legs, 3) array
        self.swing_p: np.ndarray | None = None
        self.swing_v: np.ndarray = np.zeros(3)
        self.goal_world: np.ndarray | None = None
        self.foot_int = np.zeros(3)  # m/s^2, integral term of the foot task
        self.last_tau: np.ndarray | None = None
        self.fail_streak = 0
        self.hold_joint_pos: np.ndarray | None = None
        self.n_qp_failures = 0
        self.mass_g = r.total_mass_kg * 9.81
        self.solve_times_s = []  # per episode
        self.observer = BaseWrenchObserver(r, self.cfg)
        self.friction = friction_estimator(self.cfg, r.spec.n_legs)
        self.brace = com_brace(self.cfg)
        self._f_hold: np.ndarray | None = None  # N, world: the push the held foot was held against last step
        self._hold_goal: np.ndarray | None = None  # the goal the foot held (None: not holding)
        self._goal_since: tuple[np.ndarray, float] | None = None  # the goal and since when it is unchanged
        self.foot_pushed = False  # the held foot was pushed off: the hold force is on
        # per leg, as Python scalars (read per foot): |f_t| / f_z the last QP asked of each foot, whether it asked
        # at least f_min_n, and the tangential force (N, world) it asked
        self._asked_ratio = [0.0] * r.spec.n_legs
        self._asked_loaded = [False] * r.spec.n_legs
        self._asked_t_xy = [(0.0, 0.0)] * r.spec.n_legs
        self.lifted_off = False  # the swing foot has left the ground since the swing began
        self.dt_last = 0.0
        self._begun = False
        self._reset_done = True

    def _begin(self, state: RobotState) -> None:
        """Plan from the landed state: the stance triangle, CoM, base height and posture of the real feet."""
        r = self.robot
        self.t0 = state.time_s
        self.t_prev = state.time_s
        q = self.pin_q(state)
        data = r.pin_model.createData()
        self.com0_xy = pin.centerOfMass(r.pin_model, data, q)[:2].copy()
        stance = list(self.stance)
        self.triangle_xy = state.foot_pos_world[stance, :2].copy()
        self.com_ref_xy = incenter(self.triangle_xy) if self.cfg.com_ref == "incenter" else self.triangle_xy.mean(0)
        self.ground_z = float(state.foot_pos_world[stance, 2].mean())
        R = state.rotation_base_to_world
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        posture = stance_on_feet(r, state.foot_pos_world, yaw, q_init=q)
        self.stance_joint_pos = posture.joint_pos_rad.copy()
        # base height relative to the stance feet: the posture's, reached during the shift
        self.base_z0 = float(state.base_pos_world[2])
        self.base_z_ref = float(posture.base_pos_world[2])
        hfe = r.pin_model.getJointId(r.spec.hip_flexion_joint(r.spec.swing_leg))
        pin.forwardKinematics(r.pin_model, data, q)
        self.hip_world = data.oMi[hfe].translation.copy()
        self.hip_in_control = self.frame.from_world(self.hip_world)
        self.rotation_ref = yaw_rotation(yaw)
        self.posture0 = state.joint_pos_rad.copy()
        self.high_reach = HighReach(self) if self.cfg.high_reach else None
        self._begun = True

    @property
    def begun(self) -> bool:
        """The reach has begun: the landing phase is over and the plan (``_begin``) is set."""
        return self._begun

    def aim_from(self, state: RobotState, data: pin.Data) -> None:
        """Set the reach ball as a reach begun from ``state`` would (the control frame, RF's hip, the stance
        feet's mean height) without beginning it, so that ``clamp_target`` gives the swing goal from there
        (``mpc_wbc``'s walk-or-not test on a probe that never computes a command). ``data``: Pinocchio data
        of ``robot.pin_model`` to compute the hip with."""
        r = self.robot
        pin.forwardKinematics(r.pin_model, data, self.pin_q(state))
        self.frame = ControlFrame.lock(state)
        self.hip_world = data.oMi[r.pin_model.getJointId(r.spec.hip_flexion_joint(r.spec.swing_leg))].translation.copy()
        self.hip_in_control = self.frame.from_world(self.hip_world)
        self.ground_z = float(state.foot_pos_world[list(r.spec.stance_indices), 2].mean())

    def pin_q(self, s: RobotState) -> np.ndarray:
        """Pinocchio's configuration of ``s``."""
        return self.robot.pin_q(s.base_pos_world, s.base_quat_wxyz, s.joint_pos_rad)

    def pin_v(self, s: RobotState) -> np.ndarray:
        """Pinocchio's velocity of ``s``."""
        return self.robot.pin_v(s.base_linvel_base, s.base_angvel_base, s.joint_vel_rad_s)

    def _track_support(self, state: RobotState) -> None:
        """The support triangle and CoM target follow the stance feet where they are now: on rough
        ground a foot can slide a few cm on a steep facet, and the plan must move with it."""
        feet = np.asarray(state.foot_pos_world, float)
        # feet[stance, :2] as one take of precomputed flat indices (a copy, C-ordered, as the fancy index gives)
        if feet.shape == (self.robot.spec.n_legs, 3):
            self.triangle_xy = feet.take(self._stance_xy_flat)
        else:
            self.triangle_xy = feet[self._stance_idx, :2]
        tri = self.triangle_xy
        self.com_ref_xy = incenter(tri) if self.cfg.com_ref == "incenter" else tri.mean(0)

    def references(self, state: RobotState, target_world: np.ndarray) -> tuple[TaskRefs, tuple[int, ...], str]:
        """Task references and contact set at ``state`` (advances the swing filter)."""
        cfg, r = self.cfg, self.robot
        t = state.time_s - self.t0
        dt = max(0.0, state.time_s - self.t_prev)
        self.t_prev = state.time_s
        self.dt_last = dt
        self._track_support(state)
        T = cfg.shift_duration_s
        s, ds, _ = _min_jerk(t / (0.8 * T))
        # the 2- and 3-vector arithmetic below on Python floats, each component as numpy computes it
        (c0x, c0y), (rx, ry) = self.com0_xy.tolist(), self.com_ref_xy.tolist()
        dx, dy = rx - c0x, ry - c0y
        cx, cy = c0x + s * dx, c0y + s * dy
        k = ds / (0.8 * T)
        com_v = np.array([k * dx, k * dy])
        sp, _, _ = _min_jerk(t / T)
        posture_pin = self._posture_pin(sp)
        w_ext = None
        if cfg.observer:
            # the base's unexplained wrench plus the load's share of the base rows (the observer keeps them apart)
            w_ext = self.observer.estimate + self.observer.load_wrench_base()
            # Lean against a sustained push: a horizontal force F at the base height z moves the
            # centre of pressure by F z / (m g); shifting the CoM back by a part of that keeps
            # both the CoM and the centre of pressure inside the triangle.
            fx, fy, _ = (state.rotation_base_to_world @ w_ext[:3]).tolist()
            z = float(state.base_pos_world[2]) - self.ground_z
            lean, m = cfg.lean_gain, self.mass_g
            cx, cy = cx - lean * fx * z / m, cy - lean * fy * z / m
        com = np.array([cx, cy])
        common = dict(
            ext_wrench_base=w_ext,
            com_xy=com,
            com_vel_xy=com_v,
            base_z_m=self.base_z0 + sp * (self.base_z_ref - self.base_z0),
            rotation_ref=self.rotation_ref,
            posture_pin=posture_pin,
        )
        if t < T:
            u, _, _ = min_jerk((t - cfg.unload_start_s) / (T - cfg.unload_start_s))
            fz = {r.spec.swing_index: max(0.0, (1.0 - u) * self.mass_g)}
            return TaskRefs(**common, fz_max_n=fz), tuple(range(r.spec.n_legs)), "shift"
        if self.swing_p is None:
            self.swing_p = state.foot_pos_world[self._swing].copy()
            self.swing_v = np.zeros(3)
        w = cfg.swing_ref_omega_rad_s
        hip, radius = self.hip_world, cfg.reach_radius_m
        if self.high_reach is not None:  # off (common, hip, radius as they are) until a target is out of reach
            common, hip, radius = self.high_reach.update(state, target_world, common)
        goal = self.clamp_target(target_world, hip, radius)
        self.goal_world = goal
        # the swing reference's critically damped filter and the foot task's integral, per component on floats
        ww, w2 = w * w, 2 * w
        (gx, gy, gz), (px, py, pz), (vx, vy, vz) = goal.tolist(), self.swing_p.tolist(), self.swing_v.tolist()
        ax, ay, az = ww * (gx - px) - w2 * vx, ww * (gy - py) - w2 * vy, ww * (gz - pz) - w2 * vz
        vx, vy, vz = vx + dt * ax, vy + dt * ay, vz + dt * az
        px, py, pz = px + dt * vx, py + dt * vy, pz + dt * vz
        self.swing_v, self.swing_p = np.array([vx, vy, vz]), np.array([px, py, pz])
        fx, fy, fz = state.foot_pos_world[self._swing].tolist()
        ex, ey, ez = px - fx, py - fy, pz - fz
        ix, iy, iz = self.foot_int.tolist()
        # the norm written out on floats in np.linalg.norm's order; it matches the array form bit for bit on the
        # reference build (the 2-vector cases are pinned in tests/test_wbc_float_paths.py, this one by the results)
        if math.sqrt(ex * ex + ey * ey + ez * ez) < cfg.foot_fade_m:  # no wind-up while the foot cannot follow
            ki = cfg.high_reach_foot_ki if self.high_reach is not None and self.high_reach.engaged else cfg.foot_ki
            dk = dt * ki
            ix, iy, iz = ix + dk * ex, iy + dk * ey, iz + dk * ez
        n = math.sqrt(ix * ix + iy * iy + iz * iz)
        if n > cfg.foot_int_max_m_s2:
            scale = cfg.foot_int_max_m_s2 / n
            ix, iy, iz = ix * scale, iy * scale, iz * scale
        self.foot_int = np.array([ix, iy, iz])
        swing_acc = np.array([ax + ix, ay + iy, az + iz])
        if self.brace is not None:
            # brace against the push the held foot felt: the CoM where the stance feet carry it within friction
            mu = self.friction.mu if self.friction is not None else cfg.mu
            feet = state.foot_pos_world[self._stance_idx]
            shift, shift_v = self.brace.update(
                state.time_s, dt, feet, common["com_xy"], state.foot_pos_world[self._swing],
                self._f_hold, self.mass_g, mu,
            )  # fmt: skip
            if not self.brace.at_rest and (shift.any() or shift_v.any()):
                common = dict(common, com_xy=common["com_xy"] + shift, com_vel_xy=common["com_vel_xy"] + shift_v)
        return (
            TaskRefs(
                **common,
                swing_pos=self.swing_p.copy(),
                swing_vel=self.swing_v.copy(),
                swing_acc=swing_acc,
                support_xy=self.triangle_xy if cfg.com_hard_margin_m is not None else None,
            ),
            self.stance,
            "swing",
        )

    def _posture_pin(self, sp: float) -> np.ndarray:
        """The posture reference at shift progress ``sp`` in Pinocchio's joint order (read-only: the same array is
        handed out while ``sp`` stays, as it does at 1 for the whole swing)."""
        key = (self.posture0, self.stance_joint_pos, sp)
        cached = getattr(self, "_posture_cache", None)
        if cached is not None and cached[0] is key[0] and cached[1] is key[1] and cached[2] == sp:
            return cached[3]
        out = joint_vector_pin(self.robot, self.posture0 + sp * (self.stance_joint_pos - self.posture0))
        out.setflags(write=False)
        self._posture_cache = (*key, out)
        return out

    def clamp_target(
        self, target_world: np.ndarray, hip_world: np.ndarray | None = None, radius_m: float | None = None
    ) -> np.ndarray:
        """The swing goal: the target, clamped to where RF can go without tipping the robot.

        Above the ground, not over the back (inward of or behind RF's hip and high), and within
        ``reach_radius_m`` of the hip (HFE at the start: every target the leg reaches with a
        modest base motion; beyond, the foot task would only drag the base along). ``hip_world`` and
        ``radius_m`` replace that ball's centre and radius (the high-reach mode's planned hip).
        """
        cfg = self.cfg
        # the 3-vector arithmetic on Python floats, each component as numpy computes it (the norm as a dot);
        # the rotation stays numpy's product
        px, py, pz = np.asarray(target_world, float).tolist()
        pz = max(pz, self.ground_z + cfg.swing_min_height_m)
        # Over the back (inward past the hip, or behind it, and high) the leg would swing over
        # the top and roll the base: such goals are lowered to the hip height + a little.
        ox, oy, oz = self.frame.origin_world.tolist()
        rel = self._frame_rotation().T @ np.array([px - ox, py - oy, pz - oz])  # frame.from_world, less the hip
        (cx, cy, cz), (hx, hy, hz) = rel.tolist(), self.hip_in_control.tolist()
        cx, cy, cz = cx - hx, cy - hy, cz - hz
        side = _side(hy)
        inward, behind = -side * cy, -cx
        if (inward > cfg.over_back_m or behind > cfg.over_back_m) and cz > cfg.over_back_m:
            pz = float(self.hip_world[2]) + cfg.over_back_m
        hip = self.hip_world if hip_world is None else hip_world
        radius = self.cfg.reach_radius_m if radius_m is None else radius_m
        hx, hy, hz = np.asarray(hip, float).tolist()
        dx, dy, dz = px - hx, py - hy, pz - hz
        n = math.sqrt(dx * dx + dy * dy + dz * dz)
        if n > radius:
            k = radius / n
            px, py, pz = hx + dx * k, hy + dy * k, hz + dz * k
        return np.array([px, py, pz])

    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand:
        if not self._reset_done:
            raise PedibenchError("wbc_qp: compute() called before reset()")
        target_world = self._target_world(target)  # checked there (check_target)
        if not self._begun:
            cmd = self.landing.command(state)
            if not self.landing.done:
                return replace(cmd, info={"qp_failed": False, "phase": "landing", "unreachable": False})
            self._begin(state)
        q, v = self.pin_q(state), self.pin_v(state)
        if self.cfg.observer:
            self.observer.update(v, state.time_s, state.joint_torque_nm, noisy=is_estimate(state))
        refs, contacts, phase = self.references(state, target_world)
        touching = bool(state.foot_contact[self._swing])
        if phase == "swing" and self.cfg.observer and not self.lifted_off:
            if touching:
                self.observer.probe_load(self.dt_last)
            else:
                self.lifted_off = True
        if self.friction is not None:
            self.qp.mu = self.friction.mu
            # where the estimate is below nominal the cone binds: the octagon uses 0.92 of it along the axes
            self.qp.friction_sides = 8 if self.friction.mu < self.cfg.mu else 4
        t_start = time.perf_counter()
        try:
            sol = self.qp.solve(q, v, refs, contacts)
        except QPFailure as exc:
            self.solve_times_s.append(time.perf_counter() - t_start)
            return self._safe_hold(state, q, contacts, phase, exc)
        self.solve_times_s.append(time.perf_counter() - t_start)
        if self.friction is not None:
            self._update_friction(state, v, sol, refs.fz_max_n)
        tau = sol.tau_nm
        if self.cfg.observer:
            prob = sol.problem
            # the swing foot's Jacobian and drift as the foot task of this build read them (the same values)
            J_swing, drift = self.qp.swing_kinematics if phase == "swing" else (None, None)
            self.observer.remember(
                v, state.time_s, prob["M"], prob["nle"], prob["Jc"], contacts, J_swing, drift, touching
            )
            if J_swing is not None:
                # The load is a known external force at the foot: the joints hold it, J_s' f_load less torque.
                # Added after the solve (wbc_problem's read-out has no foot force), so the QP's torque-limit
                # rows do not see it; the clip below does.
                # (3,) N on Python floats, each component as numpy computes it; the products with J_s stay numpy's
                f_load = self.observer.foot_load_world_n.tolist()
                if self.cfg.foot_load_inertia:
                    assert drift is not None  # read with J_swing
                    m = self.observer.foot_mass_kg
                    acc = (J_swing @ sol.qdd).tolist()
                    f_load = [f - m * (a + b) for f, a, b in zip(f_load, acc, drift.tolist(), strict=True)]
                f_hold = self._foot_hold_force(state, touching)
                self._f_hold = f_hold
                if f_hold is not None:
                    f_load = [f + h for f, h in zip(f_load, f_hold.tolist(), strict=True)]
                tau = tau - self.robot.joints_from_pin_v(J_swing.T @ np.array(f_load))
        self.fail_streak = 0
        self.hold_joint_pos = None
        tau = tau.clip(-self.cfg.torque_limit_nm, self.cfg.torque_limit_nm)  # np.clip's ufunc, no wrapper
        self.last_tau = tau
        info = {"qp_failed": False, "phase": phase, "com_margin_m": self._com_margin(), "unreachable": False}
        if self.friction is not None:
            info["friction_mu"] = self.friction.mu
            info["foot_slip"] = self.friction.any_slipping
        if self.foot_pushed:
            info["foot_pushed"] = True
        if phase == "swing":
            # unreachable: the goal had to be clamped, or the settled reference is not met
            # the norms of 3-vectors on floats (as numpy's, tests/test_wbc_float_paths.py)
            t = target_world.tolist()
            assert self.goal_world is not None and self.swing_p is not None  # set by every swing step
            clamped = _dist(self.goal_world.tolist(), t) > 1e-3
            settled = _dist(self.swing_p.tolist(), t) < 1e-3 and _norm(self.swing_v) < 1e-3
            err = _dist(state.foot_pos_world[self._swing].tolist(), t)
            info["unreachable"] = bool(clamped or (settled and err > self.cfg.unreachable_tol_m))
        return JointCommand(torque_ff_nm=tau, info=info)

    def _frame_rotation(self) -> np.ndarray:
        """(3, 3) ``self.frame.rotation_control_to_world``, computed once per frame (the frame is frozen)."""
        cached = getattr(self, "_rotation_cache", None)
        if cached is None or cached[0] is not self.frame:
            cached = self._rotation_cache = (self.frame, self.frame.rotation_control_to_world)
        return cached[1]

    def _target_world(self, target_control) -> np.ndarray:
        """``self.frame.to_world(check_target(target_control))``, the same arithmetic; the last result is reused
        while the frame and the target are the same (a target is held for many steps: a float64 (3,) array with the
        bytes of the last one was checked when it was first seen)."""
        t = target_control
        fast = type(t) is np.ndarray and t.dtype == np.float64 and t.shape == (3,)
        if not fast:
            target_control = check_target(target_control)
        key = target_control.tobytes() + self.frame.origin_world.tobytes()
        cached = getattr(self, "_target_cache", None)
        if cached is not None and cached[0] is self.frame and cached[1] == key:
            return cached[2].copy()
        if fast:
            target_control = check_target(target_control)  # first seen: NaN and inf are refused here
        out = self.frame.origin_world + self._frame_rotation() @ target_control
        self._target_cache = (self.frame, key, out.copy())
        return out

    def _foot_hold_force(self, state: RobotState, touching: bool) -> np.ndarray | None:
        """(3,) N world, the external force at the swing foot the joints hold against (see ``foot_hold``), or None."""
        cfg = self.cfg
        if not cfg.foot_hold or self.goal_world is None:
            return None
        t, goal = state.time_s, self.goal_world
        assert self.swing_p is not None  # set with goal_world
        g, sp = goal.tolist(), self.swing_p.tolist()  # the distances on floats (_dist)
        if self._goal_since is None or _dist(g, self._goal_since[0].tolist()) > 1e-3:
            self._goal_since = (goal.copy(), t)
        if self._hold_goal is not None and _dist(g, self._hold_goal.tolist()) > cfg.foot_hold_tol_m:
            self._hold_goal, self.foot_pushed = None, False  # a new goal: the hold is released
        e_ref = _dist(sp, state.foot_pos_world[self._swing].tolist())
        if self._hold_goal is None:
            steady = t - self._goal_since[1] >= cfg.foot_hold_settle_s
            if steady and _dist(sp, g) < cfg.foot_hold_ref_m and e_ref < cfg.foot_hold_tol_m:
                self._hold_goal = goal.copy()
            return None
        f = self.observer.foot_force_world_n - self.observer.foot_load_world_n
        n = _norm(f)
        if not self.foot_pushed:
            # a hard push on the body (beyond friction_trust_force_n) carries the foot with it: not held against
            hard = cfg.observer and _norm(self.observer.estimate[:3]) > cfg.friction_trust_force_n
            if touching or e_ref < cfg.foot_hold_push_m or n < cfg.foot_hold_min_n or hard:
                return None
            self.foot_pushed = True
        return f * (min(n, cfg.foot_hold_max_n) / n) if n > 0 else None

    def _update_friction(self, state: RobotState, v: np.ndarray, sol, unloading: dict | None) -> None:
        """Feed the friction estimate: the stance feet's horizontal speed now (``J_c v`` of this step's
        build, from the state as given) and the force the previous QP asked of each. A foot being unloaded
        (``unloading``: the CoM shift's swing foot, its normal force bounded to zero) slides on what little load
        it has left: it does not count."""
        legs = sol.contacts
        n = len(legs)
        foot_vel = (sol.problem["Jc"] @ v).reshape(n, 3)
        # the horizontal norms of the feet's velocities and of the asked forces in one np.hypot (elementwise:
        # each value as its own call gives it; math.hypot rounds differently)
        both = np.concatenate((foot_vel, sol.forces_world_n))
        hyp = np.hypot(both[:, 0], both[:, 1]).tolist()
        spd = hyp[:n]
        cfg = self.cfg
        trusted = not (cfg.observer and _norm(self.observer.estimate[:3]) > cfg.friction_trust_force_n)
        # per foot on Python floats (slides_against's arithmetic, to the bit: slide_against)
        vel, contact = foot_vel.tolist(), np.asarray(state.foot_contact, bool).tolist()
        loaded, against, ratio = [], [], []
        for k, leg in enumerate(legs):
            vx, vy, vz = vel[k]
            loaded.append(trusted and self._asked_loaded[leg] and contact[leg])
            # against the asked force, and level: a foot that slides down a facet of rough ground (its path
            # tilted beyond friction_level_slope) says nothing about the friction of a level contact
            level = abs(vz) <= cfg.friction_level_slope * spd[k]
            against.append(slide_against(vx, vy, *self._asked_t_xy[leg]) and level)
            ratio.append(self._asked_ratio[leg])
        assert self.friction is not None  # called only with an estimate (compute's guard)
        self.friction.update(state.time_s, legs, spd, ratio, loaded, against)
        # what this QP asks, for the next step (legs out of contact: nothing)
        n_legs = len(self._asked_ratio)
        asked_ratio, asked_loaded, asked_t = [0.0] * n_legs, [False] * n_legs, [(0.0, 0.0)] * n_legs
        f_loaded = cfg.f_min_n - 1e-6
        # foot_force_ratios on floats: |f_t| / f_z where f_z > its eps, else 0
        eps = FORCE_RATIO_EPS_N
        for leg, h, (fx, fy, fz) in zip(legs, hyp[n:], sol.forces_world_n.tolist(), strict=True):
            r = h / fz if fz > eps else 0.0
            asked_ratio[leg], asked_loaded[leg], asked_t[leg] = r, fz >= f_loaded, (fx, fy)
        for leg in unloading or ():
            asked_loaded[leg] = False
        self._asked_ratio, self._asked_loaded, self._asked_t_xy = asked_ratio, asked_loaded, asked_t

    def _com_margin(self) -> float:
        return triangle_margin(self.qp.com_xy, self.triangle_xy)

    def _safe_hold(self, state, q, contacts, phase, exc: QPFailure) -> JointCommand:
        """Last torques for up to 3 steps, then PD at the held posture plus static gravity torques."""
        self.n_qp_failures += 1
        self.fail_streak += 1
        self.last_failure = exc
        return safe_hold(self, state, q, contacts, {"qp_failed": True, "qp_status": exc.status, "phase": phase})


def triangle_margin(point_xy: np.ndarray, triangle_xy: np.ndarray) -> float:
    """``support_margin(point_xy, triangle_xy)`` to the bit, its inside case on Python floats (in numpy's order:
    the mean sums the rows in order, a dot of 2-vectors is x0 y0 + x1 y1; matches the array form bit for bit on the
    reference build, tests/test_wbc_float_paths.py): the CoM
    margin is reported at every step. Outside the triangle it is ``support_margin``'s own."""
    px, py = point_xy.tolist()
    tri = np.asarray(triangle_xy, float).tolist()
    (x0, y0), (x1, y1), (x2, y2) = tri
    cx, cy = (x0 + x1 + x2) / 3, (y0 + y1 + y2) / 3
    d_in = math.inf
    for i in range(3):
        (ax, ay), (bx, by) = tri[i], tri[(i + 1) % 3]
        ex, ey = bx - ax, by - ay
        length = math.sqrt(ex * ex + ey * ey)
        nx, ny = -ey / length, ex / length
        if nx * (cx - ax) + ny * (cy - ay) < 0:  # orient the normal inward, whatever the vertex order
            nx, ny = -nx, -ny
        d_in = min(d_in, nx * (px - ax) + ny * (py - ay))
    if d_in >= 0:
        return d_in
    return support_margin(point_xy, triangle_xy)


def safe_hold(ctrl, state: RobotState, q: np.ndarray, contacts: tuple[int, ...], info: dict) -> JointCommand:
    """After a failed QP: ``ctrl``'s last torques for up to 3 steps, then PD at the posture held since then
    plus static gravity torques on the feet in contact. ``ctrl`` carries ``robot``, ``last_tau``,
    ``fail_streak`` and ``hold_joint_pos`` (``wbc_qp`` and ``mpc_wbc`` share this fallback)."""
    if ctrl.last_tau is not None and ctrl.fail_streak <= 3:
        return JointCommand(torque_ff_nm=ctrl.last_tau, info=info)
    if ctrl.hold_joint_pos is None:
        ctrl.hold_joint_pos = state.joint_pos_rad.copy()
    feet = tuple(i for i in contacts if state.foot_contact[i]) or contacts
    tau = static_stance_torques(ctrl.robot, q, feet)
    return JointCommand(joint_pos_target_rad=ctrl.hold_joint_pos, torque_ff_nm=tau, info=info)


def com_brace(cfg: WbcConfig) -> CoMBrace | None:
    """The brace of ``cfg`` (its friction polygons the QP's octagons, its feet the QP's ``f_min_n``), or None."""
    if not cfg.brace:
        return None
    return CoMBrace(
        BraceConfig(
            safety=cfg.brace_safety,
            margin_m=cfg.brace_margin_m,
            f_min_n=cfg.f_min_n,
            speed_max_m_s=cfg.brace_speed_m_s,
        )
    )


def friction_estimator(cfg: WbcConfig, n_legs: int) -> FrictionEstimator | None:
    """The friction estimate of ``cfg`` (nominal ``cfg.mu``), or None where it is off."""
    if not cfg.friction_estimate:
        return None
    return FrictionEstimator(
        n_legs,
        FrictionEstimateConfig(
            nominal_mu=cfg.mu,
            min_mu=cfg.friction_min_mu,
            slip_speed_m_s=cfg.friction_slip_speed_m_s,
            slip_steps=cfg.friction_slip_steps,
        ),
    )


def _stance_posture(robot: RobotModel) -> np.ndarray:
    """(n_joints,) rad three-leg stance posture (swing foot lifted, CoM inside the stance triangle): the posture
    reference."""
    return np.asarray(three_leg_stance(robot).joint_pos_rad, float).copy()


def parse_arg(arg: str | None, cfg: WbcConfig | None = None) -> WbcConfig:
    """Config from a controller argument: comma-separated solver name and ``field=value`` overrides.

    E.g. ``osqp`` (or ``solver=osqp``), ``mu=0.1`` or ``osqp,mu=0.1,lean_gain=0``; unknown solvers or fields raise
    ``UnknownNameError`` with the valid names.
    """
    cfg = cfg or WbcConfig()
    if not arg:
        return cfg
    fields = {f.name: f for f in dataclasses.fields(WbcConfig)}
    changes: dict = {}
    for tok in (t.strip() for t in arg.split(",") if t.strip()):
        if "=" not in tok:
            if tok not in qpsolvers.available_solvers:
                raise UnknownNameError("QP solver", tok, installed_solvers())
            changes["solver"] = tok
            continue
        key, _, val = tok.partition("=")
        if key == "solver":  # ``solver=osqp``: the same as the bare name
            if val not in qpsolvers.available_solvers:
                raise UnknownNameError("QP solver", val, installed_solvers())
            changes["solver"] = val
            continue
        if key not in fields:
            raise UnknownNameError("wbc_qp setting", key, list(fields))
        default = getattr(cfg, key)
        try:
            changes[key] = setting_value(default, val)
        except ValueError:
            raise PedibenchError(f"wbc_qp setting {key}={val!r}: expected {type(default).__name__}") from None
    if "mu" in changes and "friction_estimate" not in changes:
        changes["friction_estimate"] = False  # a given friction is the QP's, fixed
    out = replace(cfg, **changes)
    check_ranges(out)
    return out


def make_wbc_qp(robot: RobotModel, arg: str | None = None) -> WbcQPController:
    """Factory: ``wbc_qp`` (DAQP), ``wbc_qp:<solver>`` and/or settings, e.g. ``wbc_qp:osqp,mu=0.1``."""
    ctrl = WbcQPController(robot, parse_arg(arg))
    if arg:
        ctrl.name = f"wbc_qp:{arg}"
    return ctrl


def bench(quick: bool = True, n_states: int | None = None, robot: str = DEFAULT_ROBOT, rig=None) -> dict[str, float]:
    """QP build + solve time per control step (ms), per installed solver, on states of a short sim.

    The states come from one closed-loop run (daqp if installed, else OSQP)
    through the CoM shift into the swing; each solver then replays them in
    order with a fresh controller, so warm starts see realistic successive
    problems. Keys ``wbc_qp_solve_ms_median[<solver>]`` and
    ``wbc_qp_solve_ms_p99[<solver>]``, plus unsuffixed keys for the fastest
    solver (by median). ``robot``: a robot name (``pedibench bench --robot``); the target is scaled
    by its ``length_scale``. ``rig``: the harness's ``BenchRig`` (``pedibench bench`` passes it), which runs
    the closed loop, so that this package needs no simulator.
    """
    from pedibench.robots.model import load_robot

    if rig is None:
        raise PedibenchError("wbc_qp bench: needs the harness's BenchRig (run it through `pedibench bench`)")
    model = load_robot(robot)
    solvers = installed_solvers()
    driver = make_wbc_qp(model, "daqp" if "daqp" in solvers else None)
    # control frame, in ANYmal C's close-range box (scaled to the robot)
    target = np.array([0.6, -0.25, -0.25]) * model.spec.length_scale
    n = n_states or (600 if quick else 1600)  # 1.5 s or 4 s at 400 Hz
    s0, states = rig.physics_step_states(driver, target, n)
    out: dict[str, float] = {}
    for name in solvers:
        ctrl = make_wbc_qp(model, name)
        ctrl.reset(model, s0)
        for s in states:
            ctrl.compute(s, target)
        ms = 1e3 * np.asarray(ctrl.solve_times_s[1:])  # the first call sets up the solver
        out[f"wbc_qp_solve_ms_median[{name}]"] = float(np.median(ms))
        out[f"wbc_qp_solve_ms_p99[{name}]"] = float(np.percentile(ms, 99))
    best = min(solvers, key=lambda k: out[f"wbc_qp_solve_ms_median[{k}]"])
    out["wbc_qp_solve_ms_median"] = out[f"wbc_qp_solve_ms_median[{best}]"]
    out["wbc_qp_solve_ms_p99"] = out[f"wbc_qp_solve_ms_p99[{best}]"]
    return out
