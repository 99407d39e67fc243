"""Observation layout and frames of the learned policy (learned/observations.py)."""

import dataclasses

import numpy as np
import pytest
from pedibench.learned.observations import (
    OBS_SCALES,
    build_observations,
    obs_dim,
    obs_layout,
    obs_slices,
    observation_from_state,
    quat_to_rotation_batch,
)

from pedibench.core.state import RobotState, quat_to_rotation


def _quat_from_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _state(rng, quat=None, pos=None):
    quat = _quat_from_axis_angle(rng.normal(size=3), 0.4) if quat is None else quat
    return RobotState(
        time_s=0.0,
        base_pos_world=np.array([0.3, -0.2, 0.55]) if pos is None else pos,
        base_quat_wxyz=quat,
        base_linvel_world=rng.normal(size=3),
        base_angvel_base=rng.normal(size=3),
        joint_pos_rad=rng.normal(size=12),
        joint_vel_rad_s=rng.normal(size=12),
        joint_torque_nm=np.zeros(12),
        foot_pos_world=np.zeros((4, 3)),
        foot_contact=np.ones(4, bool),
    )


N_JOINTS = 12  # ANYmal C, the robot of the shipped policy


def test_layout_is_48_contiguous_blocks():
    sl = obs_slices(N_JOINTS)
    assert obs_dim(N_JOINTS) == 48
    assert [n for n, _ in obs_layout(N_JOINTS)] == list(sl)
    ends = [s.stop for s in sl.values()]
    starts = [s.start for s in sl.values()]
    assert starts[0] == 0 and ends[-1] == 48 and starts[1:] == ends[:-1]


def test_layout_follows_the_joint_count():
    """Three blocks (joint positions, velocities, last action) have one entry per joint."""
    for n in (8, 12, 18):
        assert obs_dim(n) == 12 + 3 * n
        sl = obs_slices(n)
        assert all(sl[b].stop - sl[b].start == n for b in ("joint_pos_rel", "joint_vel", "last_action"))
    assert set(OBS_SCALES) == set(sl)


def test_blocks_hold_the_scaled_base_frame_quantities():
    rng = np.random.default_rng(0)
    s = _state(rng)
    default = rng.normal(size=12)
    last = rng.normal(size=12)
    target = np.array([0.9, -0.5, 0.2])
    obs = observation_from_state(s, target, last, default)
    sl = obs_slices(N_JOINTS)
    R = quat_to_rotation(s.base_quat_wxyz)
    np.testing.assert_allclose(obs[sl["base_linvel_base"]], 2.0 * R.T @ s.base_linvel_world, atol=1e-12)
    np.testing.assert_allclose(obs[sl["base_angvel_base"]], 0.25 * s.base_angvel_base, atol=1e-12)
    np.testing.assert_allclose(obs[sl["projected_gravity"]], R.T @ [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(obs[sl["joint_pos_rel"]], s.joint_pos_rad - default, atol=1e-12)
    np.testing.assert_allclose(obs[sl["joint_vel"]], 0.05 * s.joint_vel_rad_s, atol=1e-12)
    np.testing.assert_allclose(obs[sl["foot_command_base"]], R.T @ (target - s.base_pos_world), atol=1e-12)
    np.testing.assert_allclose(obs[sl["last_action"]], last, atol=1e-12)


def test_rotating_base_and_command_together_keeps_the_base_frame_command():
    rng = np.random.default_rng(1)
    s = _state(rng)
    target = np.array([0.8, -0.3, 0.3])
    Q = _quat_from_axis_angle([0.3, -0.5, 1.0], 1.1)  # arbitrary rotation of the whole scene about the origin
    RQ = quat_to_rotation(Q)
    s2 = dataclasses.replace(
        s,
        base_pos_world=RQ @ s.base_pos_world,
        base_quat_wxyz=_quat_mul(Q, s.base_quat_wxyz),
        base_linvel_world=RQ @ s.base_linvel_world,
    )
    o1 = observation_from_state(s, target, np.zeros(12), np.zeros(12))
    o2 = observation_from_state(s2, RQ @ target, np.zeros(12), np.zeros(12))
    sl = obs_slices(N_JOINTS)
    for blk in ("foot_command_base", "base_linvel_base", "base_angvel_base", "joint_pos_rel"):
        np.testing.assert_allclose(o2[sl[blk]], o1[sl[blk]], atol=1e-10)
    # Gravity is not rotated with the scene: it must change (the test would be vacuous otherwise).
    assert np.linalg.norm(o2[sl["projected_gravity"]] - o1[sl["projected_gravity"]]) > 0.1
    # A yaw rotation plus translation leaves the whole observation unchanged.
    Y = _quat_from_axis_angle([0, 0, 1], -2.0)
    RY = quat_to_rotation(Y)
    shift = np.array([1.5, -0.7, 0.05])
    s3 = dataclasses.replace(
        s,
        base_pos_world=RY @ s.base_pos_world + shift,
        base_quat_wxyz=_quat_mul(Y, s.base_quat_wxyz),
        base_linvel_world=RY @ s.base_linvel_world,
    )
    o3 = observation_from_state(s3, RY @ target + shift, np.zeros(12), np.zeros(12))
    np.testing.assert_allclose(o3, o1, atol=1e-10)


def test_batched_rotation_matches_core_and_rejects_wrong_block_sizes():
    rng = np.random.default_rng(2)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = quat_to_rotation_batch(q)
    for i in range(5):
        np.testing.assert_allclose(R[i], quat_to_rotation(q[i]), atol=1e-12)
    z3, z12 = np.zeros((2, 3)), np.zeros((2, 12))
    with pytest.raises(ValueError, match="joint_vel"):
        build_observations(z3, z3, z3, z12, np.zeros((2, 11)), z3, z12, np.zeros(12))


def test_noise_is_uniform_within_the_port_bounds():
    n = 2000
    z3, z12 = np.zeros((n, 3)), np.zeros((n, 12))
    obs = build_observations(z3, z3, z3, z12, z12, z3, z12, np.zeros(12), noise_rng=np.random.default_rng(0))
    sl = obs_slices(N_JOINTS)
    # joint velocity noise +-1.5 rad/s, scaled by 0.05
    jv = obs[:, sl["joint_vel"]]
    assert np.abs(jv).max() <= 1.5 * 0.05 + 1e-12
    assert np.abs(jv).max() > 0.9 * 1.5 * 0.05
    assert np.all(obs[:, sl["foot_command_base"]] == 0.0)  # the command is noise-free
