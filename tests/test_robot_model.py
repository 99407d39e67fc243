"""The Pinocchio and MuJoCo models built from one URDF agree."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig


@pytest.fixture(scope="module")
def sim():
    return Simulator(WorldConfig())


def _random_configs(robot, n, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.maximum(robot.joint_lower_rad, -2.5)
    hi = np.minimum(robot.joint_upper_rad, 2.5)
    for _ in range(n):
        pos = rng.uniform(-1, 1, 3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        yield pos, quat, rng.uniform(lo, hi)


def _set(sim, pos, quat, q):
    sim.data.qpos[:3], sim.data.qpos[3:7], sim.data.qpos[7:] = pos, quat, q
    mujoco.mj_forward(sim.model, sim.data)


def test_total_mass_equal(sim):
    robot = sim.robot
    assert robot.total_mass_kg == pytest.approx(52.13485, abs=1e-4)
    robot_bodies = [b for b in range(1, sim.model.nbody)]
    assert float(sim.model.body_mass[robot_bodies].sum()) == pytest.approx(robot.total_mass_kg, abs=1e-9)


def test_foot_sites_match_pinocchio_frames(sim):
    robot = sim.robot
    data = robot.pin_model.createData()
    for pos, quat, q in _random_configs(robot, 25):
        _set(sim, pos, quat, q)
        p_pin = robot.foot_positions(robot.pin_q(pos, quat, q), data)
        p_mj = sim.data.site_xpos[sim.foot_sites]
        np.testing.assert_allclose(p_mj, p_pin, atol=1e-6, rtol=0)


def test_joint_limits_equal(sim):
    robot, m = sim.robot, sim.model
    for i, name in enumerate(robot.joint_names):
        j = m.joint(name)
        np.testing.assert_allclose(j.range, [robot.joint_lower_rad[i], robot.joint_upper_rad[i]], atol=1e-12)
        np.testing.assert_allclose(m.jnt_actfrcrange[j.id], [-80, 80], atol=1e-12)
    haa_rf = m.joint("RF_HAA").range
    np.testing.assert_allclose(haa_rf, [-0.49, 0.72], atol=1e-12)


def test_joint_order_mapped_by_name(sim):
    robot = sim.robot
    # Pinocchio orders legs LF, LH, RF, RH; pedibench and MuJoCo LF, RF, LH, RH.
    pin_names = [robot.pin_model.names[int(j)] for j in robot.pin_joint_ids]
    assert pin_names == list(robot.joint_names)
    assert [sim.model.joint(i + 1).name for i in range(12)] == list(robot.joint_names)
    pin_order = [robot.pin_model.names[j] for j in range(2, robot.pin_model.njoints)]
    assert pin_order[3:6] == ["LH_HAA", "LH_HFE", "LH_KFE"]  # so positional mapping would be wrong
    q = np.arange(12.0)
    assert np.array_equal(robot.joints_from_pin_q(robot.pin_q([0, 0, 0], [1, 0, 0, 0], q)), q)


def test_foot_jacobians_agree(sim):
    """Linear foot Jacobians w.r.t. the joints (world axes) and the base angular velocity."""
    robot, m, d = sim.robot, sim.model, sim.data
    pdata = robot.pin_model.createData()
    jacp = np.zeros((3, m.nv))
    for pos, quat, q in _random_configs(robot, 20, seed=1):
        _set(sim, pos, quat, q)
        qp = robot.pin_q(pos, quat, q)
        pin.computeJointJacobians(robot.pin_model, pdata, qp)
        pin.updateFramePlacements(robot.pin_model, pdata)
        for leg, fid in enumerate(robot.foot_frame_ids):
            J_pin = pin.getFrameJacobian(robot.pin_model, pdata, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            mujoco.mj_jacSite(m, d, jacp, None, sim.foot_sites[leg])
            np.testing.assert_allclose(jacp[:, 6:], J_pin[:, robot.pin_v_index], atol=1e-9)
            # Both express the base angular velocity in the base frame.
            np.testing.assert_allclose(jacp[:, 3:6], J_pin[:, 3:6], atol=1e-9)


def test_nominal_pose_from_srdf():
    robot = load_robot("anymal_c")
    np.testing.assert_allclose(robot.nominal_joint_pos_rad[3:6], [0.1, 0.7, -1.0])  # RF in the SRDF "standing" state
    feet = robot.foot_positions(robot.nominal_pin_q())
    assert np.all(feet[:, 2] > 0) and np.all(feet[:, 2] < 0.03)  # FOOT frames just above the sphere bottoms
