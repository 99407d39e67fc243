"""The walking low level of ``mpc_wbc``: each physics step the convex MPC (when due) and the locomotion QP.

``LocomotionQP`` is ``WholeBodyQP`` (``wbc_problem``) plus two task terms of ``wbc_tasks``
(``foot_position_task`` for several swing feet with their own references, and ``force_tracking_task`` on
the MPC's forces of the stance feet); the contact set is the caller's. ``Locomotion`` holds the MPC, the
two locomotion QPs (four legs, three legs) and what one step leaves for the next: the MPC plan, the CoM
reference, the ground heights where the feet last stood, the last torques for the safe hold. The planner
(``mpc_wbc.MpcWbcController``) gives it the mode, the gait and the velocity command each step.

Failures: an MPC solve that fails (``MpcFailure``) is counted (``n_mpc_failures``, ``info["mpc_failed"]``)
and the stance forces fall back to the previous solution's next step, or to the weight split evenly over
the stance feet; a whole-body QP failure is retried once on the feet that touch the ground, then holds the
last torques for a few steps, then PD at the held posture with static gravity torques
(``info["qp_failed"]``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin
from pedibench.baselines.convex_mpc import ConvexMpc, MpcFailure, MpcSolution, rpy_from_rotation, srb_state
from pedibench.baselines.drive_model import drive_for
from pedibench.baselines.friction_estimate import FORCE_RATIO_EPS_N, FrictionEstimator, slide_against
from pedibench.baselines.gait import Gait, SwingRef
from pedibench.baselines.mpc_wbc_config import THREE_LEG_MODES, MpcWbcConfig
from pedibench.baselines.support_geometry import incenter
from pedibench.baselines.wbc_config import WbcConfig
from pedibench.baselines.wbc_problem import TaskRefs, WholeBodyQP, joint_vector_pin
from pedibench.baselines.wbc_qp import safe_hold
from pedibench.baselines.wbc_tasks import CostTerm, VariableLayout, foot_position_task, force_tracking_task

from pedibench.core.errors import QPFailure
from pedibench.core.frames import yaw_rotation
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import RobotModel

FEED_GAP_S = 0.01  # a pause this long in _feed_friction's calls (not walking, or not feeding) resets its memory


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


def _yaw(state: RobotState) -> float:
    R = state.rotation_base_to_world
    return float(math.atan2(R[1, 0], R[0, 0]))


class Locomotion:
    """MPC + locomotion QP per physics step, for one episode (made at the planner's ``reset``).

    ``inertia_body``: (3, 3) kg m^2 about the CoM, base frame; ``com_height_m``: the CoM's nominal height
    above the feet (the MPC's height reference).
    """

    gait: Gait  # the planner's gait in use, given to each step

    def __init__(
        self, robot: RobotModel, cfg: MpcWbcConfig, inertia_body: np.ndarray, com_height_m: float, state: RobotState
    ):
        self.robot, self.cfg, self.com_height_m = robot, cfg, com_height_m
        self.mpc = ConvexMpc(robot.total_mass_kg, inertia_body, cfg.mpc)
        self.wbc4 = LocomotionQP(robot, cfg.wbc_walk, cfg.w_swing, cfg.swing_kp, cfg.swing_kd, cfg.w_force_track)
        self.wbc3 = LocomotionQP(robot, cfg.wbc_walk3, cfg.w_swing, cfg.swing_kp, cfg.swing_kd, cfg.w_force_track)
        # the joints' damping and friction in the model (baselines/drive_model.py)
        self.wbc4.drive = drive_for(cfg.wbc_walk.drive_model, robot, state)
        self.wbc3.drive = drive_for(cfg.wbc_walk3.drive_model, robot, state)
        self.wbc = self.wbc4  # the one in use: wbc3 once the planner walks on three legs (use_three_legs)
        # the planner's friction estimate (wbc_qp's, shared across reaches), fed by the walking stance feet too
        self.friction: FrictionEstimator | None = None
        self._asked: dict[int, tuple[float, float, float]] = {}  # leg -> the force (N, world) the last QP asked
        self._contact_since: dict[int, float] = {}  # leg -> when it last became a contact of the walking QP (s)
        self._feed_t: float | None = None  # when _feed_friction last ran (s): a gap starts its memory afresh
        self.com_des_xy: np.ndarray | None = None  # integrated command: the MPC's position reference
        self.com_des_t = state.time_s
        self.mpc_sol: MpcSolution | None = None
        self.mpc_t = -np.inf  # time of the plan in use
        self.mpc_next_t = -np.inf
        self.ground_z = np.array(state.foot_pos_world[:, 2], float)  # last contact height per leg
        self.last_contact_t = np.full(robot.spec.n_legs, state.time_s)
        self.last_wbc = None
        self.last_tau: np.ndarray | None = None
        self.fail_streak = 0
        self.hold_joint_pos: np.ndarray | None = None
        self.n_mpc_failures = 0
        self.n_qp_failures = 0
        self.n_qp_retries = 0
        self.mpc_solve_times_s: list[float] = []
        # this step's inputs (step)
        self.mode = "init"
        self.v_cmd = np.zeros(2)
        self.yaw_rate_cmd = 0.0
        self.carried_kg = 0.0

    def set_friction(self, mu: float) -> None:
        """The ground's friction coefficient as ``wbc_qp``'s estimate has it (``friction_estimate``): the walking
        QPs' cones below their own ``mu`` (octagons there, as in ``wbc_qp``) and the MPC's pyramids below its
        ``mu``. At or above the nominal values nothing changes."""
        for qp in (self.wbc4, self.wbc3):
            qp.mu = min(mu, qp.cfg.mu)
            qp.friction_sides = 8 if qp.mu < qp.cfg.mu else 4
        mpc_mu = min(mu, self.cfg.mpc.mu)
        if mpc_mu != self.mpc.cfg.mu:  # the MPC builds its friction rows once per contact count: a new one
            n = self.mpc.n_solves
            self.mpc = ConvexMpc(
                self.robot.total_mass_kg, self.mpc.inertia_body, dataclasses.replace(self.cfg.mpc, mu=mpc_mu)
            )
            self.mpc.n_solves = n

    def use_three_legs(self) -> None:
        """Walk with the three-legged QP from now on (its heavier orientation task)."""
        self.wbc = self.wbc3

    def restart_com_reference(self) -> None:
        """The MPC's position reference starts again from the CoM (a new walk, a re-plant)."""
        self.com_des_xy = None

    def step(
        self,
        state: RobotState,
        mode: str,
        gait: Gait,
        v_cmd: np.ndarray,
        yaw_rate_cmd: float,
        carried_kg: float,
        lifted_ref: Callable[[], SwingRef],
    ) -> JointCommand:
        """One physics step of MPC (when due) + whole-body QP in the planner's ``mode``, following ``gait``
        and its command (``v_cmd`` (2,) m/s world, ``yaw_rate_cmd`` rad/s); ``carried_kg`` hangs at the
        lifted foot, whose reference ``lifted_ref()`` gives (asked once per lifted leg)."""
        cfg, r = self.cfg, self.robot
        t = state.time_s
        self.mode, self.gait = mode, gait
        self.v_cmd, self.yaw_rate_cmd, self.carried_kg = v_cmd, yaw_rate_cmd, carried_kg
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
        yaw = _yaw(state)
        self.gait.plan_footholds(
            t, state.base_pos_world[:2], yaw, state.base_linvel_world[:2], self.v_cmd, self.yaw_rate_cmd
        )
        swinging = np.flatnonzero(self.gait.swinging)
        foothold_z = self._ground_mean() - self._touchdown_drop_m()
        for i in swinging:  # blind: a foothold is as high as the ground where the legs stand
            self.gait.foothold[i, 2] = foothold_z
        info: dict = {"mode": self.mode, "mpc_failed": False, "qp_failed": False}
        if t >= self.mpc_next_t - 1e-9:
            self.mpc_next_t = t + cfg.mpc_period_s
            self._solve_mpc(state, info)
        forces = self._current_forces(t, stance)
        contacts = tuple(int(i) for i in np.flatnonzero(stance))
        self.wbc.swing_refs = {int(i): self.gait.swing_ref(int(i), t) for i in swinging}
        for i in np.flatnonzero(self.gait.lifted):
            self.wbc.swing_refs[int(i)] = lifted_ref()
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
        if self.friction is not None and cfg.walk_friction_estimate:
            self._feed_friction(state, v, sol)
        self.fail_streak = 0
        self.hold_joint_pos = None
        lim = cfg.wbc_walk.torque_limit_nm
        tau = sol.tau_nm
        if f_load is not None:  # the joints hold the load: J_s' f_load less torque (wbc_qp does the same)
            tau = tau - r.joints_from_pin_v(self.wbc.foot_jacobian(r.spec.swing_index).T @ f_load)
        tau = np.clip(tau, -lim, lim)
        self.last_tau = tau
        return JointCommand(torque_ff_nm=tau, info=info)

    def _feed_friction(self, state: RobotState, v: np.ndarray, sol) -> None:
        """Walking stance feet that slide lower the friction estimate, as ``wbc_qp``'s standing ones do
        (``WbcQPController._update_friction``): each foot's horizontal speed now, the force the previous QP asked
        of it (a foot that has just touched down was asked nothing: it does not count until the next step),
        whether it slides against that force and level. A foot counts only ``walk_friction_settle_s`` after it
        became a contact: the state estimate of a foot that has just touched down is not yet still. The planner
        sets the cones from it before the next step."""
        assert self.friction is not None
        wc = self.wbc.cfg
        legs = sol.contacts
        vel = (sol.problem["Jc"] @ v).reshape(len(legs), 3).tolist()
        contact = np.asarray(state.foot_contact, bool).tolist()
        spd, ratio, loaded, against = [], [], [], []
        f_loaded = wc.f_min_n - 1e-6
        t = state.time_s
        if self._feed_t is None or t - self._feed_t > FEED_GAP_S:
            # not fed since (a reach, a three-legged walk, rough ground): what the feet did then is not known here
            self._asked, self._contact_since = {}, {}
        self._feed_t = t
        # a foot counts from walk_friction_settle_s after it became a contact that touches the ground
        since = {leg: self._contact_since.get(leg, t) if contact[leg] else t for leg in legs}
        self._contact_since = since
        settled = t - self.cfg.walk_friction_settle_s + 1e-9
        for k, leg in enumerate(legs):
            vx, vy, vz = vel[k]
            s_k = math.hypot(vx, vy)
            fx, fy, fz = self._asked.get(leg, (0.0, 0.0, 0.0))
            spd.append(s_k)
            ratio.append(math.hypot(fx, fy) / fz if fz > FORCE_RATIO_EPS_N else 0.0)
            loaded.append(fz >= f_loaded and contact[leg] and since[leg] <= settled)
            against.append(slide_against(vx, vy, fx, fy) and abs(vz) <= wc.friction_level_slope * s_k)
        self.friction.update(state.time_s, legs, spd, ratio, loaded, against)
        self._asked = {leg: tuple(f) for leg, f in zip(legs, sol.forces_world_n.tolist(), strict=True)}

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

    def _touchdown_drop_m(self) -> float:
        """How far (m) below the stance feet's mean height a swing aims: ``rough_touchdown_drop_m`` once the
        heights where the walking legs last stood spread more than ``rough_spread_m`` (rough ground), else 0."""
        spread = float(np.ptp(self.ground_z[~self.gait.lifted]))
        return self.cfg.rough_touchdown_drop_m if spread > self.cfg.rough_spread_m else 0.0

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
            self.com_des_xy = incenter(tri)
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
