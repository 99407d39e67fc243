"""DAgger rollouts in the core ``Simulator``: the teacher labels every visited state while the teacher or the
student (a β mixture) drives, and each round's targets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pedibench.core.errors import PedibenchError

from .distill_config import CLOSE_BOX_CONTROL_M, FAR_BOX_CONTROL_M, DistillConfig
from .distill_student import applied_torque_nm, student_meta, torque_to_action
from .observations import obs_dim, observation_from_state


# ------------------------------------------------------------------ rollouts
@dataclass
class EpisodeData:
    obs: np.ndarray  # (K, 48)
    labels: np.ndarray  # (K, 12) clipped teacher actions
    label_qp_failed: np.ndarray  # (K,) bool: the teacher call that gave this label had a failed QP
    executed: np.ndarray  # (K, 12) the action executed at each step (teacher's + DART noise, or student's)
    fallen: bool
    final_error_m: float
    teacher_share: float  # share of steps that executed the teacher's action
    teacher_qp_failed: int  # teacher calls (400 Hz) whose QP failed (answered by its safe hold)
    teacher_error: str | None  # the teacher raised this: the episode ended there

    def keep_mask(self, drop_failed_qp: bool, drop_before_fall_steps: int) -> np.ndarray:
        """(K,) bool: the samples to fit (the label filters of ``DistillConfig``)."""
        keep = np.ones(len(self.obs), bool)
        if drop_failed_qp:
            keep &= ~self.label_qp_failed
        if self.fallen and drop_before_fall_steps > 0:
            keep[max(0, len(keep) - drop_before_fall_steps) :] = False
        return keep


class DaggerRollout:
    """Episodes in the core world: the student's 1 s stance prelude, then a teacher/student mixture."""

    def __init__(
        self,
        world=None,
        teacher_foot_fade_m: float = 0.05,
        action_clip: float = 3.0,
        teacher_at_policy_rate: bool = False,
    ):
        from pedibench.control.stance import stance_transition
        from pedibench.sim.world import Simulator, WorldConfig

        from .env import EnvConfig

        self.sim = Simulator(world or WorldConfig())
        self.robot = self.sim.robot
        env_cfg = EnvConfig()
        self.meta = student_meta(self.robot, (256, 128, 128), {}, action_clip)
        self.teacher_foot_fade_m = float(teacher_foot_fade_m)
        self.teacher_at_policy_rate = bool(teacher_at_policy_rate)
        self.default = np.asarray(self.meta["default_joint_pos_rad"], float)
        self.ff = np.asarray(self.meta["torque_ff_nm"], float)
        self.scale = float(self.meta["action"]["scale"])
        self.clip = float(self.meta["action"]["clip"])
        start = self.meta["start"]
        self.transition = stance_transition(
            self.robot, start["lift_m"], start["margin_m"], start["transition_shift_s"], start["transition_lift_s"]
        )
        self.kp, self.kd = self.sim.kp, self.sim.kd
        self.policy_dt_s = env_cfg.policy_dt_s

    def episode(
        self,
        target_control_m,
        duration_s: float,
        beta: float,
        student,
        rng,
        seed: int,
        noise_std: float = 0.0,
        noise_rng=None,
    ) -> EpisodeData:
        """One episode; ``student`` (obs -> action) may be None when ``beta == 1``.

        ``noise_std`` > 0 (DART): a teacher-driven step executes ``clip(label + N(0, noise_std^2))``,
        drawn from ``noise_rng``; the label (and the mixture draw from ``rng``) are unchanged.
        """
        from pedibench.control.protocol import make_controller
        from pedibench.core.frames import ControlFrame, express
        from pedibench.core.state import JointCommand
        from pedibench.sim.world import steps_per_period

        sim, robot = self.sim, self.robot
        state = sim.reset(seed=seed)
        target_world = ControlFrame.lock(state).to_world(np.asarray(target_control_m, float))
        n_sub = steps_per_period(sim.cfg.physics_dt_s, self.policy_dt_s)
        n_pre = int(round(self.transition.duration_s / self.policy_dt_s))
        for k in range(n_pre):  # the learned controller's prelude, at its 50 Hz
            q, tau = self.transition.at(k * self.policy_dt_s)
            sim.apply(JointCommand(joint_pos_target_rad=q, torque_ff_nm=tau))
            sim.step(n_sub)
        # through the registry, as any controller: mpc_wbc with its reaching QP's foot fade set
        teacher = make_controller(f"mpc_wbc:wbc_reach.foot_fade_m={self.teacher_foot_fade_m!r}", robot)
        state = sim.state()
        teacher.reset(robot, state)
        # the target in the teacher's frame, locked where it starts (what a controller is given)
        target_teacher = express(target_world, teacher.target_frame, state, ControlFrame.lock(state))
        n_steps = int(round((duration_s - self.transition.duration_s) / self.policy_dt_s))
        obs_l, lab_l, fail_l, exe_l = [], [], [], []
        last = np.zeros(len(self.default))
        fallen, n_teacher, n_fail, teacher_error = False, 0, 0, None
        for _ in range(n_steps):
            state = sim.state()
            if sim.fallen():
                fallen = True
                break
            obs = observation_from_state(state, target_world, last, self.default)
            try:
                cmd = teacher.compute(state, target_teacher)
            except PedibenchError as exc:  # e.g. no stance plan on the feet where the student put them
                teacher_error = str(exc)
                break
            failed = bool((cmd.info or {}).get("qp_failed"))
            n_fail += int(failed)
            tau = applied_torque_nm(cmd, state.joint_pos_rad, state.joint_vel_rad_s, self.kp, self.kd)
            label = np.clip(
                torque_to_action(
                    tau, state.joint_pos_rad, state.joint_vel_rad_s, self.default, self.ff, self.kp, self.kd, self.scale
                ),
                -self.clip,
                self.clip,
            )
            obs_l.append(obs)
            lab_l.append(label)
            fail_l.append(failed)
            use_teacher = beta >= 1.0 or rng.random() < beta
            if use_teacher and noise_std > 0:
                a = np.clip(label + noise_rng.normal(0.0, noise_std, len(label)), -self.clip, self.clip)
            elif use_teacher:
                a = label
            else:
                a = np.clip(np.asarray(student(obs), float), -self.clip, self.clip)
            exe_l.append(a)
            n_teacher += int(use_teacher)
            last = a
            sim.apply(JointCommand(joint_pos_target_rad=self.default + self.scale * a, torque_ff_nm=self.ff))
            if self.teacher_at_policy_rate:
                sim.step(n_sub)
                continue
            sim.step(1)
            for _ in range(n_sub - 1):  # the teacher keeps its own 400 Hz clock on the true state
                try:
                    sub = teacher.compute(sim.state(), target_teacher)
                except PedibenchError as exc:
                    teacher_error = str(exc)
                    break
                n_fail += int(bool((sub.info or {}).get("qp_failed")))
                sim.step(1)
            if teacher_error is not None:  # the episode ends with the labels so far
                break
        state = sim.state()
        fallen = fallen or sim.fallen()
        err = float(np.linalg.norm(state.foot_pos_world[robot.spec.swing_index] - target_world))
        k = len(obs_l)
        return EpisodeData(
            np.array(obs_l).reshape(k, obs_dim(robot.spec.n_joints)),
            np.array(lab_l).reshape(k, len(self.default)),
            np.array(fail_l, bool).reshape(k),
            np.array(exe_l).reshape(k, len(self.default)),
            fallen,
            err,
            n_teacher / max(k, 1),
            n_fail,
            teacher_error,
        )


def round_targets(cfg: DistillConfig, round_idx: int) -> list[tuple[np.ndarray, float]]:
    """(target (3,) m control frame, duration s) of every episode of a round."""
    rng = np.random.default_rng([cfg.seed, round_idx, 0])
    n_far = int(round(cfg.far_fraction * cfg.episodes_per_round))
    out = []
    for i in range(cfg.episodes_per_round):
        far = i < n_far
        low, high = FAR_BOX_CONTROL_M if far else CLOSE_BOX_CONTROL_M
        out.append((rng.uniform(low, high), cfg.far_duration_s if far else cfg.close_duration_s))
    return out
