"""Sensor models: seeded, noise and bias of the configured size, quantised encoders, exact latency."""

import numpy as np
import pytest

from pedibench.fidelity.profile import SensingConfig
from pedibench.fidelity.sensing import Latency, Sensors

N = 12
CFG = SensingConfig(
    joint_pos_noise_rad=0.001,
    joint_pos_resolution_rad=0.0005,
    joint_vel_noise_rad_s=0.05,
    joint_torque_noise_nm=0.5,
    gyro_noise_rad_s=0.01,
    gyro_bias_rad_s=0.02,
    accel_noise_m_s2=0.05,
    accel_bias_m_s2=0.1,
)


def _sample(sensors, t=0.0, q=None):
    q = np.full(N, 0.3) if q is None else q
    return sensors.sample(
        t, q, np.zeros(N), np.zeros(N), np.zeros(3), np.array([0, 0, 9.81]), np.ones(4, bool),
        np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), None,
    )  # fmt: skip


def test_seeded_per_episode():
    a = [_sample(Sensors(CFG, N, 7)).gyro_rad_s for _ in range(2)]
    b = _sample(Sensors(CFG, N, 8)).gyro_rad_s
    assert np.array_equal(a[0], a[1]) and not np.array_equal(a[0], b)


def test_ideal_sensing_is_exact():
    s = _sample(Sensors(SensingConfig(), N, 0), q=np.linspace(-1, 1, N))
    assert np.array_equal(s.joint_pos_rad, np.linspace(-1, 1, N))
    assert np.array_equal(s.accel_m_s2, [0, 0, 9.81]) and np.array_equal(s.gyro_rad_s, np.zeros(3))


def test_noise_bias_and_quantisation_have_the_configured_size():
    sensors = Sensors(CFG, N, 3)
    samples = [_sample(sensors, t=0.0025 * k) for k in range(4000)]
    q = np.array([s.joint_pos_rad for s in samples])
    steps = q / CFG.joint_pos_resolution_rad
    assert np.allclose(steps, np.round(steps), atol=1e-9)  # on the encoder's grid
    # quantised noise: variance = noise^2 + resolution^2 / 12
    expected = np.sqrt(CFG.joint_pos_noise_rad**2 + CFG.joint_pos_resolution_rad**2 / 12)
    assert np.std(q - 0.3) == pytest.approx(expected, rel=0.05)
    qd = np.array([s.joint_vel_rad_s for s in samples])
    assert np.std(qd) == pytest.approx(CFG.joint_vel_noise_rad_s, rel=0.05)
    gyro = np.array([s.gyro_rad_s for s in samples])
    # the bias is one draw per episode: the mean is that draw, the spread around it is the white noise
    assert np.allclose(gyro.mean(0), sensors.gyro_bias_rad_s, atol=4 * CFG.gyro_noise_rad_s / np.sqrt(4000))
    assert np.std(gyro - sensors.gyro_bias_rad_s) == pytest.approx(CFG.gyro_noise_rad_s, rel=0.05)
    assert np.linalg.norm(sensors.gyro_bias_rad_s) > 0
    acc = np.array([s.accel_m_s2 for s in samples]) - [0, 0, 9.81]
    assert np.allclose(acc.mean(0), sensors.accel_bias_m_s2, atol=4 * CFG.accel_noise_m_s2 / np.sqrt(4000))
    biases = np.array([Sensors(CFG, N, k).accel_bias_m_s2 for k in range(400)])
    assert np.std(biases) == pytest.approx(CFG.accel_bias_m_s2, rel=0.1)  # drawn with the configured spread


def test_latency_releases_each_sample_after_exactly_its_steps():
    lat = Latency(2)
    sensors = Sensors(SensingConfig(), N, 0)
    out = []
    for step in range(6):
        lat.push(step, _sample(sensors, t=step * 0.0025))
        out.append([round(s.time_s / 0.0025) for s in lat.due(step)])
    assert out == [[], [], [0], [1], [2], [3]]
    lat0 = Latency(0)
    lat0.push(0, _sample(sensors))
    assert len(lat0.due(0)) == 1
