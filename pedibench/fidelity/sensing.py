"""Sensor models: joint encoders and the IMU as a robot gives them, and observation latency.

A ``SensorSample`` is taken from the simulator at every physics step (400 Hz). Noise is drawn from
a generator seeded per episode (``Sensors(cfg, n_joints, seed)``), so an episode is deterministic.
IMU biases are drawn once per episode and held. ``Latency`` delays samples by a whole number of
physics steps before the estimator (and so the controller) sees them.

Frames: ``gyro_rad_s`` and ``accel_m_s2`` are in the base (IMU) frame; ``accel_m_s2`` is the
specific force (what an accelerometer reads: (0, 0, +9.81) when the base is level and at rest).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from pedibench.fidelity.profile import SensingConfig


@dataclass(frozen=True)
class SensorSample:
    """What the robot measures at ``time_s``; ``truth_*`` ride along for the ground-truth estimator."""

    time_s: float
    joint_pos_rad: np.ndarray  # (12,)
    joint_vel_rad_s: np.ndarray  # (12,)
    joint_torque_nm: np.ndarray  # (12,)
    gyro_rad_s: np.ndarray  # (3,) base frame
    accel_m_s2: np.ndarray  # (3,) base frame, specific force
    foot_contact: np.ndarray  # (4,) bool (contact detection is taken as exact)
    truth_base_pos_world: np.ndarray
    truth_base_quat_wxyz: np.ndarray
    truth_base_linvel_world: np.ndarray
    truth_base_angvel_base: np.ndarray
    truth_foot_pos_world: np.ndarray | None  # only the ground-truth estimator needs it


class Sensors:
    """Encoder noise and quantisation, joint velocity / torque noise, IMU white noise plus bias."""

    def __init__(self, cfg: SensingConfig, n_joints: int, seed: int):
        self.cfg = cfg
        self.n = n_joints
        self.rng = np.random.default_rng([int(seed), 0x5E115])  # its own stream, apart from pushes/targets
        self.gyro_bias_rad_s = self.rng.normal(0.0, 1.0, 3) * cfg.gyro_bias_rad_s
        self.accel_bias_m_s2 = self.rng.normal(0.0, 1.0, 3) * cfg.accel_bias_m_s2
        n = n_joints
        self._scale = np.concatenate(
            [
                np.full(n, cfg.joint_pos_noise_rad),
                np.full(n, cfg.joint_vel_noise_rad_s),
                np.full(n, cfg.joint_torque_noise_nm),
                np.full(3, cfg.gyro_noise_rad_s),
                np.full(3, cfg.accel_noise_m_s2),
            ]
        )

    def measure_joints(self, q, qd, tau) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Noisy (q, qd, tau) and the IMU's noise (6,) for one sample (one draw per sample)."""
        n = self.n
        noise = self.rng.standard_normal(3 * n + 6) * self._scale
        q_m = q + noise[:n]
        res = self.cfg.joint_pos_resolution_rad
        if res > 0:
            q_m = np.round(q_m / res) * res
        return q_m, qd + noise[n : 2 * n], tau + noise[2 * n : 3 * n], noise[3 * n :]

    def sample(
        self,
        time_s: float,
        joint_pos_rad: np.ndarray,
        joint_vel_rad_s: np.ndarray,
        joint_torque_nm: np.ndarray,
        angvel_base_rad_s: np.ndarray,
        specific_force_base_m_s2: np.ndarray,
        foot_contact: np.ndarray,
        base_pos_world: np.ndarray,
        base_quat_wxyz: np.ndarray,
        base_linvel_world: np.ndarray,
        foot_pos_world: np.ndarray | None,
    ) -> SensorSample:
        q, qd, tau, imu = self.measure_joints(joint_pos_rad, joint_vel_rad_s, joint_torque_nm)
        return SensorSample(
            time_s=time_s,
            joint_pos_rad=q,
            joint_vel_rad_s=qd,
            joint_torque_nm=tau,
            gyro_rad_s=angvel_base_rad_s + self.gyro_bias_rad_s + imu[:3],
            accel_m_s2=specific_force_base_m_s2 + self.accel_bias_m_s2 + imu[3:],
            foot_contact=foot_contact,
            truth_base_pos_world=base_pos_world,
            truth_base_quat_wxyz=base_quat_wxyz,
            truth_base_linvel_world=base_linvel_world,
            truth_base_angvel_base=angvel_base_rad_s,
            truth_foot_pos_world=foot_pos_world,
        )


class Latency:
    """Samples come out ``delay_steps`` physics steps after they went in (0 = at once)."""

    def __init__(self, delay_steps: int):
        self.delay_steps = int(delay_steps)
        self._queue: deque[tuple[int, SensorSample]] = deque()

    def push(self, step: int, sample: SensorSample) -> None:
        self._queue.append((step + self.delay_steps, sample))

    def due(self, step: int) -> list[SensorSample]:
        """Samples released at or before physics step ``step``, oldest first."""
        out = []
        q = self._queue
        while q and q[0][0] <= step:
            out.append(q.popleft()[1])
        return out
