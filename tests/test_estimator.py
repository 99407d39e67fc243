"""The base-state estimator: drift bounds on a standing and a swaying robot, and what the legs add."""

from dataclasses import replace

import numpy as np

from pedibench.control.stand import make_stand
from pedibench.fidelity.estimator import KinematicKF
from pedibench.fidelity.plant import make_plant
from pedibench.fidelity.profile import EstimatorConfig, load_profile
from pedibench.fidelity.sensing import SensorSample
from pedibench.robots.model import load_robot
from pedibench.sim.world import ForceDisturbance, Simulator, WorldConfig


def _errors(disturbances=(), duration_s=6.0, seed=0):
    """(max |p_est - p|, RMS |v_est - v|, true horizontal base travel) for ``stand`` under ``realistic``."""
    sim = Simulator(WorldConfig(), disturbances)
    truth = sim.reset(seed=seed)
    plant = make_plant(sim, load_profile("realistic"), seed)
    ctrl = make_stand(sim.robot)
    ctrl.reset(sim.robot, plant.reset(truth))
    n = round(ctrl.control_dt_s / sim.cfg.physics_dt_s)
    p_err, v_err, xy = [], [], []
    start_xy = truth.base_pos_world[:2].copy()
    for _ in range(round(duration_s / ctrl.control_dt_s)):
        truth = sim.state()
        seen = plant.observe(truth)
        p_err.append(np.linalg.norm(seen.base_pos_world - truth.base_pos_world))
        v_err.append(np.linalg.norm(seen.base_linvel_world - truth.base_linvel_world))
        xy.append(np.linalg.norm(truth.base_pos_world[:2] - start_xy))
        plant.apply(ctrl.compute(seen, truth.foot_pos_world[1]))
        plant.step(n)
    assert not sim.fallen()
    return max(p_err), float(np.sqrt(np.mean(np.square(v_err)))), max(xy)


def test_drift_on_a_standing_robot():
    pos, vel, travel = _errors()
    assert pos < 0.015  # measured 0.007 m; issue target: < 0.05 m over a 6 s episode
    assert vel < 0.025  # m/s RMS; measured 0.013


def test_drift_on_a_swaying_robot():
    sway = (
        ForceDisturbance("base", (0.0, 150.0, 0.0), 1.0, 1.0, "half_sine"),
        ForceDisturbance("base", (0.0, -150.0, 0.0), 2.5, 1.0, "half_sine"),
        ForceDisturbance("base", (120.0, 0.0, 0.0), 4.0, 1.0, "half_sine"),
    )
    pos, vel, travel = _errors(sway)
    assert travel > 0.02  # it really sways (so the bounds below mean something)
    assert pos < 0.02  # measured 0.007 m
    assert vel < 0.03  # m/s RMS; measured 0.013


def _static_samples(robot, n, bias_accel, bias_gyro, seed=0):
    rng = np.random.default_rng(seed)
    q = robot.nominal_joint_pos_rad
    for k in range(n):
        yield SensorSample(
            time_s=k * 0.0025,
            joint_pos_rad=q + rng.normal(0, 1e-4, len(q)),
            joint_vel_rad_s=rng.normal(0, 0.02, len(q)),
            joint_torque_nm=np.zeros(len(q)),
            gyro_rad_s=bias_gyro + rng.normal(0, 0.003, 3),
            accel_m_s2=np.array([0.0, 0.0, 9.81]) + bias_accel + rng.normal(0, 0.02, 3),
            foot_contact=np.ones(4, bool),
            truth_base_pos_world=np.array([0.0, 0.0, 0.55]),
            truth_base_quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
            truth_base_linvel_world=np.zeros(3),
            truth_base_angvel_base=np.zeros(3),
            truth_foot_pos_world=None,
        )


def test_leg_kinematics_hold_what_the_imu_alone_lets_drift():
    robot = load_robot("anymal_c")
    bias_a, bias_g = np.array([0.05, -0.05, 0.0]), np.array([0.002, -0.002, 0.001])
    kf = KinematicKF(robot, EstimatorConfig(kind="kinematic_kf"), 0.0025)
    samples = list(_static_samples(robot, 2400, bias_a, bias_g))  # 6 s at 400 Hz
    kf.reset(samples[0])
    for s in samples[1:]:
        kf.update(s)
    drift = np.linalg.norm(kf.x[0:3] - [0.0, 0.0, 0.55])
    assert drift < 0.01
    up = kf.state(6.0).rotation_base_to_world[:, 2]
    assert up[2] > np.cos(np.radians(1.0))  # roll and pitch stay within 1 degree
    # The same bias dead-reckoned without the legs: 0.5 * a * t^2 (0.05 * sqrt 2 m/s^2 over 6 s) = 1.3 m.
    dead = 0.5 * np.linalg.norm(bias_a) * 6.0**2
    assert dead > 100 * drift
    assert np.all(np.abs(kf.gyro_bias[:2] - bias_g[:2]) < 0.002)


class _SlidingLegs:
    """Leg kinematics of a robot standing still whose listed feet slide along +x at ``speed_m_s``
    between ``start_s`` and ``stop_s``: what the encoders of a slipping leg report (the foot moves
    relative to the base), without an IK to plant it in joint space."""

    def __init__(self, legs, feet, speed_m_s, start_s, stop_s):
        self.r0, _ = legs.feet(legs.robot.nominal_joint_pos_rad, np.zeros(legs.robot.n_joints))
        self.feet, self.speed, self.start, self.stop = list(feet), speed_m_s, start_s, stop_s
        self.k = 0

    def feet_at(self, t_s):
        r, dr = self.r0.copy(), np.zeros_like(self.r0)
        moving = self.start <= t_s < self.stop
        travelled = self.speed * (min(max(t_s, self.start), self.stop) - self.start)
        r[self.feet, 0] += travelled
        dr[self.feet, 0] = self.speed if moving else 0.0
        return r, dr


GATE = load_profile("realistic").estimator.slip_gate_chi2  # the shipped setting


def _planted_slip(gate_chi2, feet=(0,), speed_m_s=0.5, duration_s=3.0):
    """(largest |base estimate - truth| m, samples gated per foot) with ``feet`` sliding 0.1 m at 1 s."""
    robot = load_robot("anymal_c")
    kf = KinematicKF(robot, EstimatorConfig(kind="kinematic_kf", slip_gate_chi2=gate_chi2), 0.0025)
    legs = _SlidingLegs(kf.legs, feet, speed_m_s, 1.0, 1.0 + 0.1 / speed_m_s)
    clock = {"t": 0.0}
    kf.legs.feet = lambda q, qd: legs.feet_at(clock["t"])  # the filter reads the legs through this call only
    samples = list(_static_samples(robot, round(duration_s / 0.0025), np.zeros(3), np.zeros(3)))
    kf.reset(samples[0])
    worst = 0.0
    for s in samples[1:]:
        clock["t"] = s.time_s
        kf.update(s)
        worst = max(worst, float(np.linalg.norm(kf.x[0:3] - [0.0, 0.0, 0.55])))
    return worst, kf.slip_count.copy()


def test_a_planted_slip_of_one_foot_is_rejected():
    trusted, count_off = _planted_slip(0.0)
    gated, count_on = _planted_slip(GATE)
    assert count_off.sum() == 0  # the gate off gates nothing
    # Ungated, the sliding foot drags the base estimate (measured 0.026 m for a 0.1 m slide).
    assert trusted > 0.015
    # Gated: the slide moves the sliding foot's foothold alone; the base estimate stays where it is
    # without any slide (measured 0.0003 m both ways).
    assert gated < 0.2 * trusted and gated < 0.004
    assert count_on[0] >= 0.5 * 0.2 / 0.0025  # gated for at least half of the 0.2 s slide
    assert np.all(count_on[1:] == 0)  # and only that foot


def test_the_gate_leaves_a_still_robot_and_a_majority_alone():
    # No slip: sensor noise alone must not trip the gate (false alarms under 0.5 % of the samples).
    _, still = _planted_slip(GATE, feet=(), duration_s=3.0)
    assert still.sum() < 0.005 * 4 * 3.0 / 0.0025
    # Three of four feet "slide" together: the gate never drops a majority of the stance legs (the
    # prediction is then the likelier outlier; a spread of the feet at touchdown looks like this).
    # The estimate follows the three, so the one still foot may be the one that disagrees.
    _, spread = _planted_slip(GATE, feet=(0, 1, 2))
    assert np.all(spread[:3] == 0)


def test_the_filter_reads_no_ground_truth_after_reset():
    # The gate must decide from measurements only: scrambling the truth fields that ride along in
    # the samples (for the ground-truth estimator) leaves the estimate bit-identical.
    robot = load_robot("anymal_c")
    samples = list(_static_samples(robot, 400, np.array([0.05, 0.0, 0.0]), np.zeros(3)))
    rng = np.random.default_rng(1)
    scrambled = [samples[0]] + [
        replace(
            s,
            truth_base_pos_world=rng.normal(size=3),
            truth_base_quat_wxyz=np.array([0.0, 1.0, 0.0, 0.0]),
            truth_base_linvel_world=rng.normal(size=3),
            truth_base_angvel_base=rng.normal(size=3),
        )
        for s in samples[1:]
    ]
    out = []
    for run in (samples, scrambled):
        kf = KinematicKF(robot, load_profile("realistic").estimator, 0.0025)
        kf.reset(run[0])
        for s in run[1:]:
            kf.update(s)
        out.append((kf.x.copy(), kf.quat.copy(), kf.slip_count.copy()))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
    assert np.array_equal(out[0][2], out[1][2])


class _WalkingLegs:
    """Leg kinematics of a level robot whose base moves along +x with ``pos_vel(t)`` over four planted
    feet: each foot, fixed in the world, moves by -x(t) in the base frame, at -v(t)."""

    def __init__(self, legs, pos_vel):
        self.r0, _ = legs.feet(legs.robot.nominal_joint_pos_rad, np.zeros(legs.robot.n_joints))
        self.pos_vel = pos_vel

    def feet_at(self, t_s):
        x, v = self.pos_vel(t_s)
        r, dr = self.r0.copy(), np.zeros_like(self.r0)
        r[:, 0] -= x
        dr[:, 0] = -v
        return r, dr


def _tilt_while_accelerating(accel_m_s2=1.0, duration_s=3.0):
    """Largest roll/pitch error (rad) of the filter while the base speeds up at ``accel_m_s2`` for half
    of ``duration_s`` and slows down for the other half (exact sensors)."""
    robot = load_robot("anymal_c")
    kf = KinematicKF(robot, load_profile("realistic").estimator, 0.0025)
    half = 0.5 * duration_s

    def accel(t):
        return accel_m_s2 if t < half else -accel_m_s2

    def pos_vel(t):
        if t < half:
            return 0.5 * accel_m_s2 * t * t, accel_m_s2 * t
        u = t - half
        x_half = 0.5 * accel_m_s2 * half * half
        return x_half + accel_m_s2 * half * u - 0.5 * accel_m_s2 * u * u, accel_m_s2 * (half - u)

    legs = _WalkingLegs(kf.legs, pos_vel)
    clock = {"t": 0.0}
    kf.legs.feet = lambda q, qd: legs.feet_at(clock["t"])
    q = robot.nominal_joint_pos_rad
    worst = 0.0
    for k in range(round(duration_s / 0.0025)):
        t = k * 0.0025
        x, v = pos_vel(t)
        s = SensorSample(
            time_s=t,
            joint_pos_rad=q,
            joint_vel_rad_s=np.zeros(len(q)),
            joint_torque_nm=np.zeros(len(q)),
            gyro_rad_s=np.zeros(3),
            accel_m_s2=np.array([accel(t), 0.0, 9.81]),
            foot_contact=np.ones(4, bool),
            truth_base_pos_world=np.array([x, 0.0, 0.55]),
            truth_base_quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
            truth_base_linvel_world=np.array([v, 0.0, 0.0]),
            truth_base_angvel_base=np.zeros(3),
            truth_foot_pos_world=None,
        )
        clock["t"] = t
        if k == 0:
            kf.reset(s)
            continue
        kf.update(s)
        up = kf.state(t).rotation_base_to_world[:, 2]
        worst = max(worst, float(np.arccos(np.clip(up[2], -1.0, 1.0))))
    return worst


def test_walking_accelerations_do_not_tilt_the_attitude():
    # The accelerometer reads gravity plus the base's own acceleration. Taken as gravity alone, 1 m/s^2
    # for 1.5 s pulls roll/pitch towards atan(1 / 9.81) = 0.10 rad with the attitude gain (measured
    # 0.055 rad before the base acceleration was taken out). With it taken out, from the velocity
    # estimate, the attitude stays within 0.004 rad (measured; mostly at the two steps of the
    # acceleration, which its 0.05 s low-pass follows with a lag).
    assert _tilt_while_accelerating() < 0.01


def _touchdown_drag(settle_s):
    """Largest base-position error (m) when foot 0 touches down at 1 s still sliding along +x (2 cm at
    0.5 m/s over 40 ms, an impact's skid), the other three standing; the slip gate off, to isolate the
    touchdown rule."""
    robot = load_robot("anymal_c")
    cfg = EstimatorConfig(kind="kinematic_kf", slip_gate_chi2=0.0, touchdown_trust_delay_s=settle_s)
    kf = KinematicKF(robot, cfg, 0.0025)
    legs = _SlidingLegs(kf.legs, (0,), 0.5, 1.0, 1.04)
    clock = {"t": 0.0}
    kf.legs.feet = lambda q, qd: legs.feet_at(clock["t"])
    samples = list(_static_samples(robot, round(2.0 / 0.0025), np.zeros(3), np.zeros(3)))
    kf.reset(samples[0])
    worst = 0.0
    for s in samples[1:]:
        clock["t"] = s.time_s
        contact = np.ones(4, bool)
        contact[0] = s.time_s >= 1.0 or s.time_s < 0.5  # foot 0 in swing from 0.5 s to 1 s
        kf.update(replace(s, foot_contact=contact))
        worst = max(worst, float(np.linalg.norm(kf.x[0:3] - [0.0, 0.0, 0.55])))
    return worst


def test_a_foot_is_trusted_only_once_it_has_settled():
    trusted_at_once = _touchdown_drag(0.0)
    settled = _touchdown_drag(0.06)
    # Trusted from its first contact sample, the skidding foot drags the base estimate along
    # (measured 0.0042 m); taken as in swing for its first 60 ms, it does not (measured 0.0003 m).
    assert trusted_at_once > 0.003
    assert settled < 0.3 * trusted_at_once and settled < 0.001


# A foot's height in contact against the time since its touchdown (s, m): the dip and rebound of a trotting
# mpc_wbc's stance feet under `realistic` (flat far-range episodes, mean over 1500 contact samples; true base
# pose + leg kinematics): 3.3 mm down by 30 ms, then 5.2 mm up again, settled by about 120 ms.
_CONTACT_DIP_S = np.array([0.0, 0.01, 0.03, 0.05, 0.07, 0.09, 0.11, 0.13, 1.0])
_CONTACT_DIP_M = np.array([0.0, 0.0, -3.3, -2.5, -0.5, 0.8, 1.6, 1.9, 2.0]) * 1e-3


class _TrottingLegs:
    """Leg kinematics of a base trotting straight ahead at ``speed_m_s`` on flat ground: diagonal pairs
    alternate every ``half_period_s``, a stance foot stays put but for the contact's dip and rebound, a
    swing foot moves ahead by a stride on a 6 cm arc. Returns (r, dr) in the base frame (level, no yaw)."""

    def __init__(self, legs, speed_m_s=0.5, half_period_s=0.35, base_z_m=0.55):
        self.r0, _ = legs.feet(legs.robot.nominal_joint_pos_rad, np.zeros(legs.robot.n_joints))
        self.v, self.T, self.z = speed_m_s, half_period_s, base_z_m
        self.pair = np.array([0, 1, 1, 0])  # LF, RF, LH, RH: LF+RH, then RF+LH

    def contact(self, t_s):
        return self.pair == int(t_s // self.T) % 2

    def _foot_world(self, t_s):
        phase = int(t_s // self.T)
        tau = t_s - phase * self.T  # time into this half period
        pos, vel = np.zeros((4, 3)), np.zeros((4, 3))
        for i in range(4):
            home = self.r0[i] + [0.0, 0.0, self.z]
            if self.pair[i] == phase % 2:  # stance since phase start: foothold where the last swing ended
                x = home[0] + self.v * (phase * self.T + 0.5 * self.T)
                z = np.interp(tau, _CONTACT_DIP_S, _CONTACT_DIP_M)
                dz = (np.interp(tau + 1e-4, _CONTACT_DIP_S, _CONTACT_DIP_M) - z) / 1e-4
                pos[i], vel[i] = [x, home[1], home[2] + z], [0.0, 0.0, dz]
            else:  # swing: from the last foothold to the next, one stride = 2 T v
                s = tau / self.T
                x0 = home[0] + self.v * ((phase - 1) * self.T + 0.5 * self.T)
                pos[i] = [x0 + 2 * self.T * self.v * s, home[1], home[2] + 0.06 * np.sin(np.pi * s)]
                vel[i] = [2 * self.v, 0.0, 0.06 * np.pi / self.T * np.cos(np.pi * s)]
        return pos, vel

    def feet_at(self, t_s):
        pos, vel = self._foot_world(t_s)
        base = np.array([self.v * t_s, 0.0, self.z])
        return pos - base, vel - [self.v, 0.0, 0.0]


def _trot_height_error(cfg, duration_s=8.0, seed=0):
    """Largest |base height estimate - truth| (m) over a simulated trot (noisy IMU and joints)."""
    robot = load_robot("anymal_c")
    kf = KinematicKF(robot, cfg, 0.0025)
    legs = _TrottingLegs(kf.legs)
    clock = {"t": 0.0}
    kf.legs.feet = lambda q, qd: legs.feet_at(clock["t"])
    rng = np.random.default_rng(seed)
    worst = 0.0
    for k, s in enumerate(_static_samples(robot, round(duration_s / 0.0025), np.zeros(3), np.zeros(3), seed)):
        t = s.time_s
        clock["t"] = t
        s = replace(
            s,
            foot_contact=legs.contact(t),
            truth_base_pos_world=np.array([legs.v * t, 0.0, legs.z]),
            truth_base_linvel_world=np.array([legs.v, 0.0, 0.0]),
            accel_m_s2=np.array([0.0, 0.0, 9.81]) + rng.normal(0, 0.012, 3),
        )
        if k == 0:
            kf.reset(s)
            continue
        kf.update(s)
        worst = max(worst, abs(float(kf.x[2] - legs.z)))
    return worst


def test_the_height_estimate_stays_within_bounds_over_a_trot():
    legacy = replace(load_profile("realistic").estimator, touchdown_trust_delay_s=0.06, vertical_leg_velocity=True)
    shipped = load_profile("realistic").estimator
    drift_legacy = _trot_height_error(legacy)
    drift = _trot_height_error(shipped)
    # The stance legs' vertical velocity reads the contact's dip and rebound as base motion, and a foot
    # trusted at 60 ms still rebounds 2.4 mm: the height walks away (measured 0.099 m over 8 s, as in the
    # closed-loop trot it was taken from). Trusted at 120 ms and without the legs' vertical velocity it
    # stays (measured 0.0060 m; either change alone: 0.010 m with the 120 ms wait only, 0.056 m without
    # the vertical velocity only).
    assert drift < 0.01
    assert drift_legacy > 3 * drift


class _DenseKF(KinematicKF):
    """The filter's update in its textbook dense form (the form the shipped, restructured update was
    derived from): full F P F^T, (I - K H) P, a general solve, the gate by matrix inverse. The two must
    agree to round-off on any input."""

    def update(self, s):
        from pedibench.core.state import quat_to_rotation
        from pedibench.fidelity.estimator import _ACC_LOWPASS_S, _quat_exp, _quat_mul, _skew

        c, dt, nf = self.cfg, self.dt, self.n_feet
        R = quat_to_rotation(self.quat)
        a = s.accel_m_s2
        f = a - self.acc_lin_world @ R
        norm = np.linalg.norm(f)
        e = _skew(f / norm) @ R[2] if 0.5 * self._g_norm < norm < 1.5 * self._g_norm else np.zeros(3)
        self.gyro_bias = self.gyro_bias - c.gyro_bias_gain_1_s2 * e * dt
        self.omega = s.gyro_rad_s - self.gyro_bias
        self.quat = _quat_mul(self.quat, _quat_exp((self.omega + c.attitude_gain_1_s * e) * dt))
        self.quat = self.quat / np.linalg.norm(self.quat)
        R = quat_to_rotation(self.quat)
        acc_world = R @ a + self.g
        x = self.x.copy()
        x[0:3] += x[3:6] * dt + 0.5 * dt * dt * acc_world
        x[3:6] += acc_world * dt
        touching = np.asarray(s.foot_contact, bool)
        self._since_reset_s += dt
        landing = self._since_reset_s < c.landing_trust_s
        self.contact_age_s = np.where(touching, np.inf if landing else self.contact_age_s + dt, 0.0)
        contact = touching & (self.contact_age_s > c.touchdown_trust_delay_s)
        F = np.eye(self.nx)
        F[0:3, 3:6] = dt * np.eye(3)
        q_acc = (c.accel_process_noise_m_s2 * dt) ** 2
        foot_sd = np.where(contact, c.stance_foot_noise_m_s, c.swing_foot_noise_m_s)
        Q = np.concatenate([np.full(3, 0.25 * q_acc * dt * dt), np.full(3, q_acc), np.repeat(foot_sd**2 * dt, 3)])
        P = F @ self.P @ F.T + np.diag(Q)
        r, dr = self.legs.feet(s.joint_pos_rad, s.joint_vel_rad_s)
        self.r_base, self.dr_base = r, dr
        v_from_leg = -(r @ _skew(self.omega).T + dr) @ R.T
        z = np.concatenate([(r @ R.T).reshape(-1), v_from_leg.reshape(-1)])
        vel_var = np.where(contact, c.leg_velocity_noise_m_s**2, 1e4)
        self.slipping = np.zeros(nf, bool)
        if c.slip_gate_chi2 > 0:
            y = v_from_leg - x[3:6]
            d2 = np.einsum("ij,ij->i", y @ np.linalg.inv(P[3:6, 3:6] + c.leg_velocity_noise_m_s**2 * np.eye(3)), y)
            out = contact & (d2 > c.slip_gate_chi2)
            self.slipping = out if 2 * out.sum() <= contact.sum() else np.zeros(nf, bool)
            self.slip_count += self.slipping
            vel_var[self.slipping] = 1e4
            for i in np.flatnonzero(self.slipping):
                P[6 + 3 * i : 9 + 3 * i, 6 + 3 * i : 9 + 3 * i] += np.eye(3) * (
                    (c.swing_foot_noise_m_s**2 - c.stance_foot_noise_m_s**2) * dt
                )
        vel_var = np.repeat(vel_var, 3)
        if not c.vertical_leg_velocity:
            vel_var[2::3] = 1e4
        Rm = np.concatenate([np.full(3 * nf, c.kinematics_noise_m**2), vel_var])
        if c.ground_height_noise_m > 0:
            z = np.concatenate([z, np.full(nf, self.ground_z)])
            trusted = contact & ~self.slipping
            Rm = np.concatenate([Rm, np.where(trusted, c.ground_height_noise_m**2, 1e4)])
        H = self.H
        S = H @ P @ H.T + np.diag(Rm)
        K = np.linalg.solve(S, H @ P).T
        self.x = x + K @ (z - H @ x)
        P = (np.eye(self.nx) - K @ H) @ P
        self.P = 0.5 * (P + P.T)
        v = self.x[3:6]
        self.acc_lin_world = self.acc_lin_world + (dt / (dt + _ACC_LOWPASS_S)) * (
            (v - self._v_post) / dt - self.acc_lin_world
        )
        self._v_post = v.copy()
        self.last = s


def _closed_loop_samples(duration_s=2.0):
    """The samples the filter received in a closed-loop `realistic` episode of `stand` pushed sideways
    (sensor noise, biases, latency), recorded to be replayed."""
    sim = Simulator(WorldConfig(), (ForceDisturbance("base", (0.0, 150.0, 0.0), 0.5, 0.5, "half_sine"),))
    truth = sim.reset(seed=3)
    plant = make_plant(sim, load_profile("realistic"), 3)
    got = []
    est_reset, est_update = plant.estimator.reset, plant.estimator.update
    plant.estimator.reset = lambda s: (got.append(s), est_reset(s))
    plant.estimator.update = lambda s: (got.append(s), est_update(s))
    ctrl = make_stand(sim.robot)
    ctrl.reset(sim.robot, plant.reset(truth))
    n = round(ctrl.control_dt_s / sim.cfg.physics_dt_s)
    for _ in range(round(duration_s / ctrl.control_dt_s)):
        seen = plant.observe(sim.state())
        plant.apply(ctrl.compute(seen, seen.foot_pos_world[1]))
        plant.step(n)
    return got


def _replay(kf, samples, legs=None):
    """The filter's outputs after every sample: (x, P, quat, gyro bias, slip counts, state feet, rates)."""
    clock = {"t": 0.0}
    if legs is not None:
        kf.legs.feet = lambda q, qd: legs.feet_at(clock["t"])
    out = []
    for k, s in enumerate(samples):
        clock["t"] = s.time_s
        kf.reset(s) if k == 0 else kf.update(s)
        acc, foot_vel = kf.rates()
        feet = kf.state(s.time_s).foot_pos_world
        parts = (kf.x, kf.P.ravel(), kf.quat, kf.gyro_bias, kf.slip_count, feet.ravel(), acc, foot_vel.ravel())
        out.append(np.concatenate(parts))
    return np.array(out)


def test_the_restructured_update_matches_the_dense_form():
    robot = load_robot("anymal_c")
    shipped = load_profile("realistic").estimator
    recorded = _closed_loop_samples()
    other = replace(shipped, ground_height_noise_m=0.01, vertical_leg_velocity=True)
    cases = [
        ("closed loop, realistic", shipped, recorded, None),
        ("closed loop, ground height + vertical legs", other, recorded, None),
    ]
    trot = [replace(s, foot_contact=np.ones(4, bool)) for s in _static_samples(robot, 800, np.zeros(3), np.zeros(3))]
    gated = 0
    for name, cfg, samples, legs_of in [
        *cases,
        ("planted slip, gate on", shipped, trot, lambda kf: _SlidingLegs(kf.legs, (0,), 0.5, 1.0, 1.2)),
        ("trot, gate off", replace(shipped, slip_gate_chi2=0.0), None, lambda kf: _TrottingLegs(kf.legs)),
    ]:
        dense, fast = _DenseKF(robot, cfg, 0.0025), KinematicKF(robot, cfg, 0.0025)
        if samples is None:  # the trot: its own contacts
            legs = _TrottingLegs(dense.legs)
            samples = [replace(s, foot_contact=legs.contact(s.time_s)) for s in trot]
        ref = _replay(dense, samples, legs_of(dense) if legs_of else None)
        got = _replay(fast, samples, legs_of(fast) if legs_of else None)
        gated += int(dense.slip_count.sum())
        err = np.abs(got - ref) / np.maximum(1.0, np.abs(ref))
        assert err.max() < 1e-12, (name, float(err.max()))  # measured <= 4e-14
    assert gated > 0  # the gate's branch was taken (and agreed)


def test_latency_prediction_matches_its_formula():
    # predict_state on floats against the same constant-rate prediction written with arrays
    from pedibench.core.state import EstimatedState, quat_to_rotation
    from pedibench.fidelity.estimator import _quat_exp, _quat_mul, predict_state

    rng = np.random.default_rng(4)
    for h in (0.0, 0.0025, 0.005, 0.02):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        s = EstimatedState(
            time_s=1.0,
            base_pos_world=rng.normal(size=3),
            base_quat_wxyz=q,
            base_linvel_world=rng.normal(size=3),
            base_angvel_base=rng.normal(size=3) * 3.0,
            joint_pos_rad=rng.normal(size=12),
            joint_vel_rad_s=rng.normal(size=12),
            joint_torque_nm=rng.normal(size=12),
            foot_pos_world=rng.normal(size=(4, 3)),
            foot_contact=np.ones(4, bool),
        )
        acc, foot_vel = rng.normal(size=3), rng.normal(size=(4, 3))
        got = predict_state(s, h, acc, foot_vel, 1.0 + h)
        quat = _quat_mul(q, _quat_exp(s.base_angvel_base * h))
        quat /= np.linalg.norm(quat)
        np.testing.assert_allclose(got.base_quat_wxyz, quat, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.rotation_base_to_world, quat_to_rotation(quat), rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.base_pos_world, s.base_pos_world + h * s.base_linvel_world + 0.5 * h * h * acc)
        np.testing.assert_allclose(got.foot_pos_world, s.foot_pos_world + h * foot_vel)
        assert got.time_s == 1.0 + h and got.base_angvel_base is s.base_angvel_base
