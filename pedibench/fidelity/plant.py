"""The robot as a controller sees it under a fidelity profile (``pedibench.fidelity.profile``).

``Plant`` wraps a ``Simulator`` for one episode: at every physics step it samples the sensors
(``pedibench.fidelity.sensing``), passes them through the observation latency to the estimator
(``pedibench.fidelity.estimator``), and runs the drives (``pedibench.fidelity.actuation``) on the command the
command delay has released. The episode runner gives the controller ``observe()`` instead of the
simulator's state; metrics keep the simulator's ground truth. With ``[estimator] latency_compensation`` the
state ``observe()`` returns is the estimate predicted forward over the latency (``estimator.predict_state``).
Under the ``ideal`` profile no ``Plant`` is built at all (``make_plant`` returns None), so ideal episodes are unchanged.
"""

from __future__ import annotations

import mujoco
import numpy as np

from pedibench.core.state import JointCommand, RobotState, quat_to_rotation
from pedibench.fidelity.actuation import CommandDelay, Drive, set_joint_properties
from pedibench.fidelity.estimator import make_estimator, predict_state
from pedibench.fidelity.profile import Profile
from pedibench.fidelity.sensing import Latency, Sensors, SensorSample
from pedibench.sim.world import Simulator, as_slice, steps_per_period


def _steps(dt: float, period: float) -> int:
    return 0 if period == 0 else steps_per_period(dt, period)


class Plant:
    def __init__(self, sim: Simulator, profile: Profile, seed: int):
        self.sim, self.profile = sim, profile
        dt = sim.cfg.physics_dt_s
        self.dt = dt
        robot = sim.robot
        set_joint_properties(sim, profile.actuation)
        self.per_step = not (profile.sensing.is_ideal and profile.estimator.is_ideal)
        self.sensors = Sensors(profile.sensing, robot.n_joints, seed)
        self.latency = Latency(_steps(dt, profile.sensing.latency_s))
        self.estimator = make_estimator(robot, profile.estimator, dt, tuple(sim.model.opt.gravity))
        self.drive = (
            Drive(profile.actuation, sim.kp, sim.kd, robot.effort_limit_nm)
            if profile.actuation.drive_in_python
            else None
        )
        self._delay_steps = _steps(dt, profile.actuation.command_delay_s)
        self._base_damping = sim.model.dof_damping[sim.joint_dof].copy()  # the profile's joint damping
        self._jnt = sim.model.dof_jntid[sim.joint_dof]
        self._effort = sim.model.jnt_actfrcrange[self._jnt, 1].copy()
        self._line_range = self._effort
        if self.drive is not None:
            self._line_range = np.maximum(self._effort, self.drive.slope * profile.actuation.velocity_limit_rad_s)
        self.delay: CommandDelay | None = None
        self._step = 0
        self._sampled_step = -1
        self._fresh: SensorSample | None = None  # the latest sample (what the drive's encoders read now)
        self._prev_linvel = np.zeros(3)
        self._g = np.asarray(sim.model.opt.gravity, float)
        self._unit: np.ndarray | None = None
        self._w_prev: np.ndarray | None = None
        self._tau_prev = np.zeros(robot.n_joints)
        self._minv = np.zeros(0)
        self._rows = np.arange(len(sim.joint_dof))
        # The joints' dof indices as a slice where they are contiguous (they are for every shipped robot):
        # a slice reads MuJoCo's arrays as a view, at a fraction of an index array's cost, 400 times a second.
        self._dofs = as_slice(sim.joint_dof)
        self._lined = True  # whether the model holds a step's line damping (then the next step rewrites it)

    # --------------------------------------------------------------- episode
    def reset(self, truth: RobotState) -> RobotState:
        """After ``sim.reset()``: start the sensors, estimator and drives; the controller's first state."""
        d = self.sim.data
        self._step = 0
        self._sampled_step = -1
        self._w_prev = None
        self._lined = True  # the first step writes the damping and force ranges, whatever a last episode left
        self._prev_linvel = np.asarray(truth.base_linvel_world, float).copy()
        initial = JointCommand(
            joint_pos_target_rad=d.ctrl[self.sim.pd_ids].copy(), torque_ff_nm=d.ctrl[self.sim.ff_ids].copy()
        )
        self.delay = CommandDelay(self._delay_steps, initial)
        if not self.per_step:
            return truth
        sample = self._sample(push=False)
        self.estimator.reset(sample)
        self.latency.push(self._step, sample)
        self.latency.due(self._step)  # the first sample is the estimator's start, whatever the latency
        return self._belief(truth.time_s)

    def observe(self, truth: RobotState) -> RobotState:
        """The controller's view of the robot now (``truth`` is the simulator's state at this instant)."""
        if not self.per_step:
            return truth
        self._sample()
        return self._belief(truth.time_s)

    def apply(self, cmd: JointCommand) -> None:
        assert self.delay is not None, "reset() first"
        if self.drive is None and self._delay_steps == 0:
            self.sim.apply(cmd)
        else:
            self.delay.push(self._step, cmd)

    def step(self, n_steps: int) -> None:
        sim = self.sim
        if not self.per_step and self.drive is None:
            sim.step(n_steps)
            self._step += n_steps
            return
        for _ in range(n_steps):
            if self.per_step:
                self._sample()
            if self.drive is not None:
                assert self.delay is not None, "reset() first"
                cmd = self.delay.at(self._step)
                q, qd = self._encoders()
                d, dofs = sim.data, self._dofs
                drift, gain = self._velocity_response()
                plan = self.drive.plan(cmd, q, qd, d.qpos[7 : sim.nq_robot], d.qvel[dofs], drift, gain)
                m = sim.model
                extra = plan.extra_damping_nm_s_per_rad
                lined = bool(extra.any())
                if lined or self._lined:  # a step without line damping after one without leaves the model as is
                    m.dof_damping[dofs] = self._base_damping + extra
                    # On the falling line the constant k * w_max exceeds the effort limit (the implicit
                    # damping takes it back): widen those joints' actuator-force clip for this step.
                    wide = np.where(extra > 0, self._line_range, self._effort)
                    m.jnt_actfrcrange[self._jnt, 0] = -wide
                    m.jnt_actfrcrange[self._jnt, 1] = wide
                self._lined = lined
                sim.apply_drive(plan.pd_on, plan.pd_target_rad, plan.torque_nm)
                self._w_prev = d.qvel[dofs].copy()
                sim.step(1)
                # The drive's effective torque over the step (the implicit line damping included).
                self._tau_prev = d.qfrc_actuator[dofs] - extra * d.qvel[dofs]
                self._step += 1
                continue
            sim.step(1)
            self._step += 1

    # -------------------------------------------------------------- internals
    def _belief(self, time_s: float) -> RobotState:
        """The estimate; with latency compensation carried from its newest sample's time to ``time_s``."""
        est = self.estimator
        state = est.state(time_s)
        horizon_s = time_s - est.last.time_s
        if not self.profile.estimator.latency_compensation or horizon_s <= 0:
            return state
        acc, foot_vel = est.rates()
        return predict_state(state, horizon_s, acc, foot_vel, time_s)

    def _encoders(self) -> tuple[np.ndarray, np.ndarray]:
        if self._fresh is not None and self._sampled_step == self._step:
            return self._fresh.joint_pos_rad, self._fresh.joint_vel_rad_s
        d, sim = self.sim.data, self.sim
        q_true = d.qpos[7 : sim.nq_robot]  # task-scene objects' coordinates follow the robot's
        q, qd, _, _ = self.sensors.measure_joints(q_true, d.qvel[self._dofs], d.qfrc_actuator[self._dofs])
        return q, qd

    def _velocity_response(self) -> tuple[np.ndarray, np.ndarray]:
        """Each joint's end-of-step velocity as ``drift + gain * tau``: the last step's velocity change
        without the drive's torque, plus the diagonal of M^-1 times this step's torque (MuJoCo's
        factorisation of M from the last step is reused)."""
        sim = self.sim
        m, d, dofs, dt = sim.model, sim.data, sim.joint_dof, self.dt
        if self._unit is None:
            self._unit = np.zeros((len(dofs), m.nv))
            self._unit[np.arange(len(dofs)), dofs] = 1.0
            self._minv = np.zeros_like(self._unit)
        if self._step == 0:
            mujoco.mj_forward(m, d)  # M of the start state
        mujoco.mj_solveM(m, d, self._minv, self._unit)
        gain = dt * self._minv[self._rows, dofs]
        w = d.qvel[self._dofs]
        if self._w_prev is None:
            return w.copy(), gain
        return 2 * w - self._w_prev - gain * self._tau_prev, gain

    def _true_feet(self) -> np.ndarray:
        """Feet (4, 3) m at this instant (``mj_step`` leaves ``site_xpos`` at the pre-step pose)."""
        mujoco.mj_kinematics(self.sim.model, self.sim.data)
        return self.sim.data.site_xpos[self.sim.foot_sites].copy()

    def _sample(self, push: bool = True):
        """Take this physics step's sensor sample once; feed due samples to the estimator."""
        if self._sampled_step == self._step:
            return self._fresh
        sim, d = self.sim, self.sim.data
        qpos, qvel = d.qpos, d.qvel
        quat = qpos[3:7].copy()
        R = quat_to_rotation(quat.tolist())  # on floats: a quarter of the cost on NumPy scalars, same values
        linvel = qvel[0:3].copy()
        acc_world = (linvel - self._prev_linvel) / self.dt if self._step > 0 else np.zeros(3)
        self._prev_linvel = linvel
        feet_now = sim.contacts()[0].copy()
        dofs = self._dofs
        sample = self.sensors.sample(
            float(d.time),
            qpos[7 : sim.nq_robot],  # task-scene objects' coordinates follow the robot's (the noisy copy is new)
            qvel[dofs],
            d.qfrc_actuator[dofs],
            qvel[3:6].copy(),
            R.T @ (acc_world - self._g),
            feet_now,
            qpos[0:3].copy(),
            quat,
            linvel,
            self._true_feet() if self.profile.estimator.kind != "kinematic_kf" else None,
        )
        self._fresh, self._sampled_step = sample, self._step
        if push:
            self.latency.push(self._step, sample)
            for s in self.latency.due(self._step):
                self.estimator.update(s)
        return sample


def make_plant(sim: Simulator, profile: Profile | None, seed: int) -> Plant | None:
    """A ``Plant`` for a non-ideal profile; None (after undoing any earlier profile's joint
    friction and damping on this simulator) for the ideal one."""
    if profile is None or profile.is_ideal:
        set_joint_properties(sim, Profile().actuation)
        return None
    return Plant(sim, profile, seed)
