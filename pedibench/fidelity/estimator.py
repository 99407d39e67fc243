"""Base-state estimation from what the robot measures: IMU, joint encoders and foot contacts.

``KinematicKF`` is the proprioceptive estimator of legged robots in the form of the MIT Cheetah 3
linear Kalman filter (Bledt et al. 2018), with the foothold-in-the-state idea of Bloesch et al.
2013 (ANYmal's predecessor StarlETH):

- **Attitude**: a complementary (Mahony et al. 2008) filter integrates the gyro, pulls roll and
  pitch towards the accelerometer's gravity direction and integrates a gyro-bias estimate. Yaw is
  unobservable from these sensors and drifts with the residual gyro bias, as on a robot. The
  accelerometer reads gravity plus the base's own acceleration; that acceleration, taken from the
  filter's velocity estimate (low-passed derivative, ``_ACC_LOWPASS_S``), is removed before the
  gravity direction is used (a velocity-aided attitude filter). Without it a walking robot's
  accelerations (speeding up, turning) tilted the estimate by up to 0.03-0.06 rad.
- **Position and velocity**: a linear KF over x = [base position (3), base velocity (3), four foot
  positions (12)], all in the world (odometry) frame. Prediction integrates the IMU acceleration
  rotated by the attitude estimate (plus gravity); foot states are random walks, slow in contact
  and fast in swing. Updates, at every sample: each foot's position relative to the base from leg
  kinematics (``foot - base = R r(q)``), and, for feet in contact, the base velocity from the leg
  (``v = -R (w x r + J(q) qd)``: a stance foot does not move).

**Slip gate** (``slip_gate_chi2`` > 0): the measurement model assumes a contact foot does not move.
A foot that slides breaks it twice: its leg velocity reads ``v_base - v_foot``, and its foothold state,
held nearly fixed, drags the base position estimate along with the foot. Following the outlier
rejection of Bloesch et al. 2013 ("State Estimation for Legged Robots on Unstable and Slippery
Terrain", IROS: a Mahalanobis-distance threshold on each leg's innovation; the papers were not
re-read for this, see docs/realism.md) and the slip handling of the foothold-in-the-state filter
(Bloesch et al., RSS 2012, "Consistent Fusion of Leg Kinematics and IMU": a foothold's process noise
lets it move),
each contact foot's leg-velocity innovation ``y = v_leg - v_pred`` is tested before the update:
``y^T S^-1 y > slip_gate_chi2`` (``S = P_vv + R_leg``) marks the foot as slipping for this sample,
its velocity measurement is dropped and its foothold gets the swing process noise, so the leg's
relative-position measurement moves the foothold, not the base. Only a minority of the contact
feet is ever gated: when more than half of them disagree with the prediction, the prediction is the
likelier outlier and every leg is kept. The gate uses measured quantities only (no ground truth).

**Touchdown wait**: a foot that has just touched down still skids and bounces while its contact flag
is set (leg-velocity errors of 0.5-1.2 m/s RMS in the first 10 ms of a trotting ``mpc_wbc``'s stances,
docs/realism.md); it counts as a stance foot only after ``touchdown_trust_delay_s`` of unbroken contact, and
is tracked as a swing foot until then. Contacts in the first ``landing_trust_s`` after reset are the robot
settling onto the feet it starts on and count at once.

**Height**: in contact a foot still dips (3 mm in the first 30 ms, the impact compressing the contact) and
rebounds (5 mm by about 120 ms) before it stays put. Read as base motion, through the legs' vertical
velocity or a foothold pinned mid-rebound, that lowered the height estimate by about 5 mm per stance while
trotting. With ``vertical_leg_velocity`` false the stance legs' vertical velocity is not used (horizontal is);
with ``touchdown_trust_delay_s`` past the rebound the foothold is pinned where the foot stays (docs/realism.md).
``ground_height_noise_m`` > 0 adds the MIT Cheetah 3 filter's foot-height measurement: a stance foothold lies
on the ground level of the start (right on flat ground only).

**Latency compensation** (``predict_state``): the estimate describes the time of its newest sample, a
latency ago; the plant carries it forward to the controller's time with the estimated rates (``rates()``).
The states built here are ``EstimatedState`` (``is_estimate``): a controller that differentiates them can
tell them from the simulator's exact state.

Nothing measures absolute position, so the base position is odometry: it drifts when stance feet
slip and with the integrated noise. The filter starts from the true pose (the odometry frame is the
world frame at the start of an episode, as a robot's is where it boots).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

# EstimatedState and is_estimate are defined beside RobotState (core.state); importable here too.
from pedibench.core.state import EstimatedState, RobotState, is_estimate, quat_to_rotation  # noqa: F401
from pedibench.fidelity.profile import EstimatorConfig
from pedibench.fidelity.sensing import SensorSample
from pedibench.robots.model import RobotModel

_ACC_LOWPASS_S = 0.05  # time constant of the base-acceleration estimate that aids the attitude filter


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _skew(w: np.ndarray) -> np.ndarray:
    """(3, 3) matrix S with S @ x = w x x."""
    x, y, z = np.asarray(w, float).tolist()  # floats: NumPy scalars would cost several times more
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _quat_exp(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation vector (rad)."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.array([1.0, *(0.5 * rotvec)])
    s = np.sin(0.5 * angle) / angle
    return np.array([np.cos(0.5 * angle), *(s * rotvec)])


# The estimator runs at every physics step (400 Hz) under a non-ideal profile, so its small 3- and 4-vector
# steps are done on Python floats below: a NumPy call on a 3-vector costs about 1 us, the float arithmetic
# tens of ns, with the same IEEE double operations (the outputs agree with the array form to round-off).


def _rotation(w: float, x: float, y: float, z: float) -> np.ndarray:
    """(3, 3) rotation matrix of the unit quaternion (w, x, y, z) given as floats (``quat_to_rotation``'s)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _rotate_quat(
    w: float, x: float, y: float, z: float, rx: float, ry: float, rz: float
) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) turned by the rotation vector (rx, ry, rz) rad in its own (body)
    frame, ``q * exp(r)``, normalised."""
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        bw, bx, by, bz = 1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz
    else:
        s = math.sin(0.5 * angle) / angle
        bw, bx, by, bz = math.cos(0.5 * angle), s * rx, s * ry, s * rz
    qw = w * bw - x * bx - y * by - z * bz
    qx = w * bx + x * bw + y * bz - z * by
    qy = w * by - x * bz + y * bw + z * bx
    qz = w * bz + x * by - y * bx + z * bw
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw / n, qx / n, qy / n, qz / n


def _solve_spd(S: np.ndarray, B: np.ndarray) -> np.ndarray:
    """S^-1 B for a symmetric positive definite S (LAPACK's Cholesky solve; a third of ``np.linalg.solve``'s
    call overhead at the filter's sizes)."""
    _, x, info = lapack.dposv(S, B)
    if info != 0:  # not positive definite (cannot happen with positive noise variances): the general solve
        return np.linalg.solve(S, B)
    return x


class LegKinematics:
    """Feet relative to the base, in the base frame, from measured joint positions and velocities."""

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.model = robot.pin_model
        self.data = self.model.createData()
        self.q = robot.pin_q([0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], robot.nominal_joint_pos_rad)
        self.v = np.zeros(self.model.nv)
        self.frames = robot.foot_frame_ids
        self._world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def feet(self, joint_pos_rad: np.ndarray, joint_vel_rad_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(r (4, 3) m, dr (4, 3) m/s): feet in the base frame and their velocity from the joints alone."""
        r = self.robot
        self.q[r.pin_q_index] = joint_pos_rad
        self.v[r.pin_v_index] = joint_vel_rad_s
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, self.q, self.v)
        pos = np.empty((len(self.frames), 3))
        vel = np.empty((len(self.frames), 3))
        for i, f in enumerate(self.frames):
            pos[i] = pin.updateFramePlacement(m, d, f).translation
            vel[i] = pin.getFrameVelocity(m, d, f, self._world).linear
        return pos, vel


def predict_state(
    state: RobotState, horizon_s: float, acc_world_m_s2: np.ndarray, foot_vel_world_m_s: np.ndarray, time_s: float
) -> RobotState:
    """``state`` carried ``horizon_s`` forward (latency compensation), stamped ``time_s``.

    Constant acceleration for the base position and velocity, constant angular velocity for the
    attitude, constant joint velocities for the joints, the feet moved by their velocity (the base's
    plus the legs'). Angular and joint velocities, torques and contacts are kept: nothing measured
    says how they change.
    """
    h = float(horizon_s)
    wx, wy, wz = (state.base_angvel_base * h).tolist()  # the attitude step on floats (see _rotation)
    qw, qx, qy, qz = np.asarray(state.base_quat_wxyz, float).tolist()
    quat = np.array(_rotate_quat(qw, qx, qy, qz, wx, wy, wz), dtype=float)
    return EstimatedState(
        time_s=time_s,
        base_pos_world=state.base_pos_world + h * state.base_linvel_world + (0.5 * h * h) * acc_world_m_s2,
        base_quat_wxyz=quat,
        base_linvel_world=state.base_linvel_world + h * acc_world_m_s2,
        base_angvel_base=state.base_angvel_base,
        joint_pos_rad=state.joint_pos_rad + h * state.joint_vel_rad_s,
        joint_vel_rad_s=state.joint_vel_rad_s,
        joint_torque_nm=state.joint_torque_nm,
        foot_pos_world=state.foot_pos_world + h * foot_vel_world_m_s,
        foot_contact=state.foot_contact,
        base_rotation=_rotation(*quat.tolist()) if h != 0.0 else state.rotation_base_to_world,
    )


def _foot_velocity_world(
    R: np.ndarray, v_world: np.ndarray, omega_base: np.ndarray, r_base: np.ndarray, dr_base: np.ndarray
) -> np.ndarray:
    """(n_feet, 3) m/s, world frame: the base's velocity plus the legs' (``w x r + dr``) rotated."""
    return v_world + (r_base @ _skew(omega_base).T + dr_base) @ R.T


class GroundTruthEstimator:
    """The simulator's base state (as it was at the sample's time), with the measured joints."""

    def __init__(self, robot: RobotModel, dt_s: float = 0.0):
        self.last: SensorSample | None = None
        self.prev: SensorSample | None = None
        self.robot = robot
        self.dt = float(dt_s)
        self._legs: LegKinematics | None = None  # built on the first prediction only

    def reset(self, sample: SensorSample) -> None:
        self.last, self.prev = sample, None

    def update(self, sample: SensorSample) -> None:
        self.prev, self.last = self.last, sample

    def rates(self) -> tuple[np.ndarray, np.ndarray]:
        """(base acceleration (3,) m/s^2, foot velocities (n_feet, 3) m/s), world frame, at the last sample."""
        s, p = self.last, self.prev
        assert s is not None, "reset() first"
        acc = np.zeros(3)
        if p is not None and s.time_s > p.time_s:
            acc = (np.asarray(s.truth_base_linvel_world) - p.truth_base_linvel_world) / (s.time_s - p.time_s)
        if self._legs is None:
            self._legs = LegKinematics(self.robot)
        r, dr = self._legs.feet(s.joint_pos_rad, s.joint_vel_rad_s)
        R = quat_to_rotation(s.truth_base_quat_wxyz)
        return acc, _foot_velocity_world(R, s.truth_base_linvel_world, s.truth_base_angvel_base, r, dr)

    def state(self, time_s: float) -> RobotState:
        s = self.last
        assert s is not None and s.truth_foot_pos_world is not None, "reset() with a sample of the true feet first"
        return EstimatedState(
            time_s=time_s,
            base_pos_world=s.truth_base_pos_world,
            base_quat_wxyz=s.truth_base_quat_wxyz,
            base_linvel_world=s.truth_base_linvel_world,
            base_angvel_base=s.truth_base_angvel_base,
            joint_pos_rad=s.joint_pos_rad,
            joint_vel_rad_s=s.joint_vel_rad_s,
            joint_torque_nm=s.joint_torque_nm,
            foot_pos_world=s.truth_foot_pos_world,
            foot_contact=s.foot_contact,
        )


class KinematicKF:
    """IMU + leg kinematics + contacts -> base pose, velocity and footholds (see the module doc).

    The update runs at every physics step, so what does not change between samples (the measurement
    matrix and its transpose, the constant process and measurement noises, index sets) is built once
    here, and the small vector steps are done on floats (see ``_rotation``).
    """

    def __init__(self, robot: RobotModel, cfg: EstimatorConfig, dt_s: float, gravity_m_s2=(0.0, 0.0, -9.81)):
        self.cfg = cfg
        self.dt = float(dt_s)
        self.g = np.asarray(gravity_m_s2, float)
        self._g_norm = float(np.linalg.norm(self.g))
        self.legs = LegKinematics(robot)
        self.n_feet = len(robot.foot_frame_ids)
        nf = self.n_feet
        self.nx = 6 + 3 * nf
        # Measurements: foot - base (3 per foot), then base velocity from each leg (3 per foot).
        H = np.zeros((6 * nf, self.nx))
        for i in range(nf):
            H[3 * i : 3 * i + 3, 0:3] = -np.eye(3)
            H[3 * i : 3 * i + 3, 6 + 3 * i : 9 + 3 * i] = np.eye(3)
            H[3 * nf + 3 * i : 3 * nf + 3 * i + 3, 3:6] = np.eye(3)
        if cfg.ground_height_noise_m > 0:
            # Foothold heights (one row per foot): a stance foot lies on the ground level of the start.
            Hg = np.zeros((nf, self.nx))
            Hg[np.arange(nf), 6 + 3 * np.arange(nf) + 2] = 1.0
            H = np.vstack([H, Hg])
        self.H = H
        self._Ht = np.ascontiguousarray(H.T)
        self.ground_z = 0.0  # m, odometry frame: the ground level the feet started on
        # Constant parts of the process noise Q (the diagonal of P's prediction) and of the measurement noise.
        dt = self.dt
        q_acc = (cfg.accel_process_noise_m_s2 * dt) ** 2
        self._q_base = np.concatenate([np.full(3, 0.25 * q_acc * dt * dt), np.full(3, q_acc)])
        self._q_foot = (cfg.stance_foot_noise_m_s**2 * dt, cfg.swing_foot_noise_m_s**2 * dt)  # per foot coordinate
        self._slip_extra = (cfg.swing_foot_noise_m_s**2 - cfg.stance_foot_noise_m_s**2) * dt
        self._untrusted_var = 1e4  # a measurement left out: its variance made huge (its rows stay in H)
        m = H.shape[0]
        self._z = np.zeros(m)  # the measurement vector, filled per sample (ground rows: the start's level)
        self._Rm = np.full(m, cfg.kinematics_noise_m**2)  # its noise variances (velocity and ground rows per sample)
        self.x = np.zeros(self.nx)
        self.P = np.eye(self.nx)
        self.quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._R, self._R_of = np.eye(3), self.quat  # the rotation of self.quat (recomputed if quat is replaced)
        self.gyro_bias = np.zeros(3)
        self.omega = np.zeros(3)
        self.r_base = np.zeros((nf, 3))
        self.dr_base = np.zeros((nf, 3))  # the feet's velocity relative to the base, base frame (last sample)
        self.acc_world = np.zeros(3)  # the last sample's IMU acceleration in the world frame, m/s^2
        self.slipping = np.zeros(nf, bool)  # the slip gate's verdict on the last sample, per foot
        self.slip_count = np.zeros(nf, int)  # samples each foot was gated out since reset
        self.acc_lin_world = np.zeros(3)  # low-passed derivative of the velocity estimate, m/s^2 (attitude aid)
        self._v_post = np.zeros(3)
        self.contact_age_s = np.zeros(nf)  # time each foot has been in contact (0 out of contact)
        self._since_reset_s = 0.0
        self.last: SensorSample | None = None

    # ------------------------------------------------------------------ api
    def reset(self, sample: SensorSample) -> None:
        """Start at the sample's true pose and velocity (the odometry frame is the world at start)."""
        nf = self.n_feet
        self.quat = np.array(sample.truth_base_quat_wxyz, float)
        self.gyro_bias = np.zeros(3)
        self.omega = sample.gyro_rad_s.copy()
        R = self._rotation()
        r, dr = self.legs.feet(sample.joint_pos_rad, sample.joint_vel_rad_s)
        self.r_base, self.dr_base = r, dr
        self.acc_world = np.zeros(3)
        p = np.array(sample.truth_base_pos_world, float)
        feet = p + r @ R.T
        self.ground_z = float(feet[:, 2].mean())
        self.x = np.concatenate([p, np.asarray(sample.truth_base_linvel_world, float), feet.reshape(-1)])
        self.P = np.diag([1e-6] * 3 + [1e-4] * 3 + [1e-4] * (3 * nf))
        self.slipping = np.zeros(nf, bool)
        self.slip_count = np.zeros(nf, int)
        self.acc_lin_world = np.zeros(3)
        self._v_post = self.x[3:6].copy()
        # The robot starts on its feet (an episode sets it down 2 mm above the ground): trusted at once.
        self.contact_age_s = np.full(nf, np.inf)
        self._since_reset_s = 0.0
        self.last = sample

    def update(self, s: SensorSample) -> None:
        """One prediction over ``dt_s`` with the sample's IMU, then the leg-kinematics correction."""
        c, dt, nf, nx = self.cfg, self.dt, self.n_feet, self.nx
        # --- attitude (Mahony): gravity direction from the accelerometer corrects roll and pitch
        qw, qx, qy, qz = self.quat.tolist()
        R = self._rotation()
        a = s.accel_m_s2
        # Gravity's direction is what the accelerometer reads less the base's own acceleration: that
        # acceleration is taken from the velocity estimate (legs + IMU), so walking does not tilt the estimate.
        fx, fy, fz = (a - self.acc_lin_world @ R).tolist()
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        g = self._g_norm
        ex = ey = ez = 0.0
        if 0.5 * g < norm < 1.5 * g:
            fx, fy, fz = fx / norm, fy / norm, fz / norm
            ux, uy, uz = R[2].tolist()  # world z in the base frame (R.T @ e_z)
            ex, ey, ez = fy * uz - fz * uy, fz * ux - fx * uz, fx * uy - fy * ux  # f x up
        kb, ka = c.gyro_bias_gain_1_s2, c.attitude_gain_1_s
        bx, by, bz = self.gyro_bias.tolist()
        bx, by, bz = bx - kb * ex * dt, by - kb * ey * dt, bz - kb * ez * dt
        self.gyro_bias = np.array([bx, by, bz])
        gx, gy, gz = s.gyro_rad_s.tolist()
        wx, wy, wz = gx - bx, gy - by, gz - bz
        self.omega = np.array([wx, wy, wz])
        quat = _rotate_quat(qw, qx, qy, qz, (wx + ka * ex) * dt, (wy + ka * ey) * dt, (wz + ka * ez) * dt)
        self.quat = np.array(quat)
        R = self._R = _rotation(*quat)
        self._R_of = self.quat
        # --- prediction
        acc_world = R @ a + self.g
        self.acc_world = acc_world
        x = self.x.copy()
        x[0:3] += x[3:6] * dt + 0.5 * dt * dt * acc_world
        x[3:6] += acc_world * dt
        touching = np.asarray(s.foot_contact, bool)
        # A foot that has just touched down still moves (impact, skid, bounce): it is taken as a stance
        # foot only after touchdown_trust_delay_s of unbroken contact; until then it is tracked as in swing
        # (a bounce starts the wait again). In the first landing_trust_s after reset, contacts are the
        # robot settling onto the feet it started on, trusted at once.
        self._since_reset_s += dt
        landing = self._since_reset_s < c.landing_trust_s
        self.contact_age_s = np.where(touching, np.inf if landing else self.contact_age_s + dt, 0.0)
        contact = touching & (self.contact_age_s > c.touchdown_trust_delay_s)
        # P <- F P F^T + Q with F = [[I, dt I, 0], [0, I, 0], [0, 0, I]]: only the position rows and
        # columns change (F's one off-diagonal block), done as two slice updates instead of two products.
        P = self.P.copy()
        P[0:3] += dt * P[3:6]
        P[:, 0:3] += dt * P[:, 3:6]
        diag = P.reshape(-1)[:: nx + 1]  # a view of P's diagonal
        diag[0:6] += self._q_base
        diag[6:] += np.repeat(np.where(contact, *self._q_foot), 3)
        # --- correction from the legs
        r, dr = self.legs.feet(s.joint_pos_rad, s.joint_vel_rad_s)
        self.r_base, self.dr_base = r, dr
        rel_world = r @ R.T
        skew_w = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
        v_from_leg = -(r @ skew_w.T + dr) @ R.T
        untrusted = self._untrusted_var
        z, Rm = self._z, self._Rm
        z[0 : 3 * nf] = rel_world.reshape(-1)
        z[3 * nf : 6 * nf] = v_from_leg.reshape(-1)
        vel_var = Rm[3 * nf : 6 * nf].reshape(nf, 3)  # a view: the legs' velocity rows, per foot
        vel_var[:] = np.where(contact, c.leg_velocity_noise_m_s**2, untrusted)[:, None]
        if c.slip_gate_chi2 > 0:
            self.slipping = self._gate(contact, v_from_leg, P, x[3:6])
            if self.slipping.any():
                self.slip_count += self.slipping
                vel_var[self.slipping] = untrusted
                for i in np.flatnonzero(self.slipping):
                    diag[6 + 3 * i : 9 + 3 * i] += self._slip_extra
        if not c.vertical_leg_velocity:
            vel_var[:, 2] = untrusted  # the contact's compression and rebound, not base motion (module doc)
        if c.ground_height_noise_m > 0:
            z[6 * nf :] = self.ground_z
            trusted = contact & ~self.slipping if c.slip_gate_chi2 > 0 else contact
            Rm[6 * nf :] = np.where(trusted, c.ground_height_noise_m**2, untrusted)
        H = self.H
        PHt = P @ self._Ht
        S = H @ PHt
        S.reshape(-1)[:: S.shape[0] + 1] += Rm
        K = _solve_spd(S, PHt.T).T
        self.x = x + K @ (z - H @ x)
        P -= K @ PHt.T  # (I - K H) P, with H P = (P H^T)^T
        self.P = 0.5 * (P + P.T)
        v = self.x[3:6]
        self.acc_lin_world += (dt / (dt + _ACC_LOWPASS_S)) * ((v - self._v_post) / dt - self.acc_lin_world)
        self._v_post = v.copy()
        self.last = s

    def _rotation(self) -> np.ndarray:
        """(3, 3) base-to-world rotation of ``self.quat`` (kept from the last update unless quat was replaced)."""
        if self._R_of is not self.quat:
            self._R, self._R_of = _rotation(*self.quat.tolist()), self.quat
        return self._R

    def rates(self) -> tuple[np.ndarray, np.ndarray]:
        """(base acceleration (3,) m/s^2, foot velocities (n_feet, 3) m/s), world frame, at the last sample:
        the low-passed acceleration of the velocity estimate (the IMU's own is too spiky at impacts to
        extrapolate with), and the feet from the estimate and the legs."""
        R = self._rotation()
        return self.acc_lin_world.copy(), _foot_velocity_world(R, self.x[3:6], self.omega, self.r_base, self.dr_base)

    def _gate(self, contact: np.ndarray, v_from_leg: np.ndarray, P: np.ndarray, v_pred: np.ndarray) -> np.ndarray:
        """(n_feet,) bool: contact feet whose leg velocity is an outlier against the predicted base
        velocity ``v_pred`` (covariance ``P``'s velocity block; squared Mahalanobis distance above
        ``slip_gate_chi2``); see the module doc."""
        c = self.cfg
        out = np.zeros(self.n_feet, bool)
        if not contact.any():
            return out
        # S = P_vv + sigma^2 I (3 x 3, symmetric positive definite), inverted by cofactors.
        n2 = c.leg_velocity_noise_m_s**2
        (a, b, d), (_, e, f), (_, _, i) = P[3:6, 3:6].tolist()
        a, e, i = a + n2, e + n2, i + n2
        A, B, C = e * i - f * f, f * d - b * i, b * f - e * d  # cofactors (the adjugate is symmetric)
        E, F, I = a * i - d * d, b * d - a * f, a * e - b * b
        det = a * A + b * B + d * C
        chi2 = c.slip_gate_chi2 * det  # d2 > chi2  <=>  y^T adj(S) y > chi2 det (det > 0)
        vx, vy, vz = v_pred.tolist()
        for k, (lx, ly, lz) in enumerate(v_from_leg.tolist()):
            if contact[k]:
                x, y, z = lx - vx, ly - vy, lz - vz
                q = A * x * x + E * y * y + I * z * z + 2.0 * (B * x * y + C * x * z + F * y * z)
                out[k] = q > chi2
        if 2 * out.sum() > contact.sum():
            # More than half the stance legs disagree with the prediction: then the prediction is the
            # likelier outlier (an impact, or feet spreading symmetrically at touchdown), not the legs.
            out[:] = False
        return out

    def state(self, time_s: float) -> RobotState:
        """The estimate as a ``RobotState`` (joints as measured, feet from the estimate + kinematics)."""
        s = self.last
        assert s is not None, "reset() first"
        R = self._rotation()
        p = self.x[0:3].copy()
        return EstimatedState(
            time_s=time_s,
            base_pos_world=p,
            base_quat_wxyz=self.quat.copy(),
            base_linvel_world=self.x[3:6].copy(),
            base_angvel_base=self.omega.copy(),
            joint_pos_rad=s.joint_pos_rad,
            joint_vel_rad_s=s.joint_vel_rad_s,
            joint_torque_nm=s.joint_torque_nm,
            foot_pos_world=p + self.r_base @ R.T,
            foot_contact=s.foot_contact,
            base_rotation=R,
        )


def make_estimator(robot: RobotModel, cfg: EstimatorConfig, dt_s: float, gravity_m_s2=(0.0, 0.0, -9.81)):
    if cfg.kind == "kinematic_kf":
        return KinematicKF(robot, cfg, dt_s, gravity_m_s2)
    return GroundTruthEstimator(robot, dt_s)
