"""The drive model: what happens between a controller's ``JointCommand`` and the joint torque.

Ideal actuation (the default) is MuJoCo's PD actuator inside ``mj_step``: the torque reaches the
effort limit at any speed, instantly. A profile's ``[actuation]`` table adds, per joint:

- a **torque-speed envelope** (``torque_limits``): the effort limit up to
  ``full_torque_speed_rad_s``, falling linearly to zero at ``velocity_limit_rad_s`` (back-EMF of
  the motor at its supply voltage), and a braking torque beyond it, so the motor cannot drive a
  joint past its velocity limit (an external load still can, against full braking);
- a **command delay** (``CommandDelay``): a command reaches the drive ``command_delay_s`` after
  the controller returned it;
- **viscous damping and Coulomb friction** of the joint, through MuJoCo's own ``damping`` and
  ``frictionloss`` (implicit and exact, no Python per step).

With an envelope or a delay the PD ``tau = kp (q* - q) + kd (qd* - qd) + tau_ff`` runs in Python
at every physics step (400 Hz, the drive's loop) on the drive's own encoder reading, and its
clipped torque is applied through the torque actuators.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from pedibench.profile import ActuationConfig
from pedibench.state import JointCommand


def torque_limits(
    joint_vel_rad_s: np.ndarray,
    effort_limit_nm: np.ndarray,
    velocity_limit_rad_s: float,
    full_torque_speed_rad_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) torque bounds (N m) at the given joint velocities (12,).

    Driving torque (same sign as the velocity) is the effort limit up to ``full_torque_speed_rad_s``
    and falls linearly to 0 at ``velocity_limit_rad_s``; past the limit the bound changes sign,
    i.e. the drive must brake, with up to the effort limit. Braking torque is always available.
    """
    span = velocity_limit_rad_s - full_torque_speed_rad_s
    up = np.clip((velocity_limit_rad_s - joint_vel_rad_s) / span, -1.0, 1.0) * effort_limit_nm
    down = -np.clip((velocity_limit_rad_s + joint_vel_rad_s) / span, -1.0, 1.0) * effort_limit_nm
    return down, up


class CommandDelay:
    """A FIFO that releases each command ``delay_steps`` physics steps after it was pushed."""

    def __init__(self, delay_steps: int, initial: JointCommand):
        self.delay_steps = int(delay_steps)
        self._queue: deque[tuple[int, JointCommand]] = deque()
        self.active = initial

    def push(self, step: int, cmd: JointCommand) -> None:
        self._queue.append((step + self.delay_steps, cmd))

    def at(self, step: int) -> JointCommand:
        """The command the drive holds at physics step ``step``."""
        q = self._queue
        while q and q[0][0] <= step:
            self.active = q.popleft()[1]
        return self.active


class Drive:
    """The PD loop of the drives, run per physics step on the drive's encoder reading."""

    def __init__(self, cfg: ActuationConfig, kp: np.ndarray, kd: np.ndarray, effort_limit_nm: np.ndarray):
        self.cfg = cfg
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.effort = np.asarray(effort_limit_nm, float)

    def torque(
        self,
        cmd: JointCommand,
        joint_pos_rad: np.ndarray,
        joint_vel_rad_s: np.ndarray,
        true_joint_vel_rad_s: np.ndarray,
    ) -> np.ndarray:
        """(12,) N m for ``cmd`` at the measured joint state, clipped to the envelope at the true speed."""
        tau = np.zeros_like(self.kp) if cmd.torque_ff_nm is None else np.array(cmd.torque_ff_nm, float)
        if cmd.joint_pos_target_rad is not None:
            tau += self.kp * (np.asarray(cmd.joint_pos_target_rad, float) - joint_pos_rad)
            qd_ref = 0.0 if cmd.joint_vel_target_rad_s is None else np.asarray(cmd.joint_vel_target_rad_s, float)
            tau += self.kd * (qd_ref - joint_vel_rad_s)
        c = self.cfg
        if c.velocity_limit_rad_s > 0:
            lo, hi = torque_limits(true_joint_vel_rad_s, self.effort, c.velocity_limit_rad_s, c.full_torque_speed_rad_s)
        else:
            lo, hi = -self.effort, self.effort
        return np.clip(tau, lo, hi)


def set_joint_properties(sim, cfg: ActuationConfig) -> None:
    """Write the profile's joint damping and friction into ``sim.model`` (restoring the built values
    when both are zero). A simulator that was never given non-zero values is left untouched."""
    m = sim.model
    dofs = sim.joint_dof
    saved = getattr(sim, "_built_joint_props", None)
    if cfg.damping_nm_s_per_rad == 0 and cfg.friction_nm == 0:
        if saved is not None:
            m.dof_damping[dofs], m.dof_frictionloss[dofs] = saved
            sim._built_joint_props = None
        return
    if saved is None:
        sim._built_joint_props = (m.dof_damping[dofs].copy(), m.dof_frictionloss[dofs].copy())
    m.dof_damping[dofs] = cfg.damping_nm_s_per_rad
    m.dof_frictionloss[dofs] = cfg.friction_nm
