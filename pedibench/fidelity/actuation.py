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

from pedibench.core.state import JointCommand
from pedibench.fidelity.profile import ActuationConfig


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
    # minimum(maximum()) is np.clip's result at a fraction of its call cost (this runs at 400 Hz).
    up = np.minimum(np.maximum((velocity_limit_rad_s - joint_vel_rad_s) / span, -1.0), 1.0) * effort_limit_nm
    down = -np.minimum(np.maximum((velocity_limit_rad_s + joint_vel_rad_s) / span, -1.0), 1.0) * effort_limit_nm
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


class DrivePlan:
    """What the drives put into one physics step (see ``Drive.plan``)."""

    __slots__ = ("pd_on", "pd_target_rad", "torque_nm", "extra_damping_nm_s_per_rad", "desired_nm")

    def __init__(self, pd_on, pd_target_rad, torque_nm, extra_damping_nm_s_per_rad, desired_nm):
        self.pd_on = pd_on
        self.pd_target_rad = pd_target_rad
        self.torque_nm = torque_nm
        self.extra_damping_nm_s_per_rad = extra_damping_nm_s_per_rad
        self.desired_nm = desired_nm


class Drive:
    """The PD loop of the drives at every physics step, on the drive's encoder reading.

    The torque the drive wants is ``tau = kp (q* - q_enc) + kd (qd* - qd_enc) + tau_ff``. Within the
    envelope it is applied through MuJoCo's PD actuator (so the ``kd`` term is integrated implicitly,
    exactly as in the ideal world) plus a torque that makes up the encoder's difference from the truth.
    Where it exceeds the envelope, the bound is applied instead: a constant at the effort limit, or, on
    the falling part of the torque-speed line, ``k (w_max - w)`` as a constant plus an implicit joint
    damping ``k`` (the back-EMF is a damping; evaluated explicitly it would make light links chatter
    around the limit at 400 Hz).
    """

    def __init__(self, cfg: ActuationConfig, kp: np.ndarray, kd: np.ndarray, effort_limit_nm: np.ndarray):
        self.cfg = cfg
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        self.effort = np.asarray(effort_limit_nm, float)
        v, w = cfg.velocity_limit_rad_s, cfg.full_torque_speed_rad_s
        self.slope = self.effort / (v - w) if v > 0 else np.zeros_like(self.effort)

    def plan(
        self,
        cmd: JointCommand,
        joint_pos_rad: np.ndarray,
        joint_vel_rad_s: np.ndarray,
        true_joint_pos_rad: np.ndarray,
        true_joint_vel_rad_s: np.ndarray,
        vel_drift_rad_s: np.ndarray | None = None,
        vel_per_nm: np.ndarray | None = None,
    ) -> DrivePlan:
        """The step's actuation for ``cmd`` at the measured (encoder) and true joint state.

        ``vel_drift_rad_s + vel_per_nm * tau`` predicts each joint's velocity at the end of the step
        under torque ``tau`` (the simulator's linearisation, see ``Plant``); the envelope is evaluated
        there, so a light link cannot jump across the falling line within one step. Without them the
        envelope is evaluated at the current velocity.
        """
        n = len(self.kp)
        ff = np.zeros(n) if cmd.torque_ff_nm is None else np.array(cmd.torque_ff_nm, float)
        w = np.asarray(true_joint_vel_rad_s, float)
        if cmd.joint_pos_target_rad is not None:
            target = np.asarray(cmd.joint_pos_target_rad, float)
            qd_ref = (
                np.zeros(n) if cmd.joint_vel_target_rad_s is None else np.asarray(cmd.joint_vel_target_rad_s, float)
            )
            desired = self.kp * (target - joint_pos_rad) + self.kd * (qd_ref - joint_vel_rad_s) + ff
            # MuJoCo's PD computes kp (q* - q) - kd w on the truth: add what the encoders make differ.
            torque = desired - (self.kp * (target - true_joint_pos_rad) - self.kd * w)
            pd_on = np.ones(n, bool)
        else:
            target = np.zeros(n)
            desired = ff
            torque = ff.copy()
            pd_on = np.zeros(n, bool)
        extra = np.zeros(n)
        c, eff = self.cfg, self.effort
        if c.velocity_limit_rad_s <= 0:
            clipped = np.abs(desired) > eff
            pd_on &= ~clipped
            torque = np.where(clipped, np.clip(desired, -eff, eff), torque)
            return DrivePlan(pd_on, target, torque, extra, np.clip(desired, -eff, eff))
        vmax, knee, k = c.velocity_limit_rad_s, c.full_torque_speed_rad_s, self.slope
        drift = w if vel_drift_rad_s is None else np.asarray(vel_drift_rad_s, float)
        gain = np.zeros(n) if vel_per_nm is None else np.asarray(vel_per_nm, float)
        w_end = drift + gain * desired
        lo, hi = torque_limits(w_end, eff, vmax, knee)
        above, below = desired > hi, desired < lo
        over = above | below  # lo <= hi, so a joint is over at most one bound
        applied = np.minimum(np.maximum(desired, lo), hi)  # np.clip(desired, lo, hi)
        if over.any():
            # Per joint, sign = +1 over the upper bound, -1 under the lower one (elsewhere unused).
            sign = np.where(above, 1.0, -1.0)
            # On the falling line the torque is sign * k (vmax - sign * w_end): solve for w_end implicitly.
            tau_line = sign * k * (vmax - sign * drift) / (1.0 + k * gain)
            w_line = sign * (drift + gain * tau_line)
            on_line = over & (w_line >= knee) & (w_line <= 2 * vmax - knee)
            flat = over & ~on_line
            pd_on &= ~over
            bound_flat = np.where(w_line < knee, sign * eff, -sign * eff)
            torque = np.where(on_line, sign * k * vmax, np.where(flat, bound_flat, torque))
            extra = np.where(on_line, k, extra)
            applied = np.where(on_line, tau_line, np.where(flat, bound_flat, applied))
        return DrivePlan(pd_on, target, torque, extra, applied)


def set_joint_properties(sim, cfg: ActuationConfig) -> None:
    """Write the profile's joint damping and friction into ``sim.model``; under an ideal actuation,
    restore the values the model was built with (``Plant`` also changes damping and actuator-force
    ranges per step). A simulator that was never given a non-ideal actuation is left untouched."""
    if cfg.is_ideal:
        sim.restore_joint_properties()
    else:
        sim.set_joint_properties(cfg.damping_nm_s_per_rad, cfg.friction_nm)
