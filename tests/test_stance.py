"""Tests for pedibench.stance: the three-leg stance posture and the transition into it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pedibench.errors import PedibenchError
from pedibench.robot_model import load_robot
from pedibench.stance import (
    ThreeLegStance,
    _closest_point_with_margin,
    stance_transition,
    support_margin,
    three_leg_stance,
)
from pedibench.state import JointCommand
from pedibench.world import Simulator, WorldConfig


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


@pytest.fixture(scope="module")
def stance(robot) -> ThreeLegStance:
    return three_leg_stance(robot)


def test_support_margin_known_triangle():
    tri = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    assert support_margin(np.array([0.5, 0.25]), tri) == pytest.approx(0.25, abs=1e-12)
    assert support_margin(np.array([0.5, 0.25]), tri[::-1]) == pytest.approx(0.25, abs=1e-12)  # order-free
    assert support_margin(np.array([-1.0, 0.5]), tri) == pytest.approx(-1.0, abs=1e-12)
    assert support_margin(np.array([-3.0, -4.0]), tri) == pytest.approx(-5.0, abs=1e-12)  # to the vertex


def test_closest_point_with_margin():
    tri = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    p = _closest_point_with_margin(np.array([1.0, -1.0]), tri, 0.1)
    assert support_margin(p, tri) == pytest.approx(0.1, abs=1e-9)
    assert p == pytest.approx([1.0, 0.1], abs=1e-9)
    inside = np.array([0.5, 0.5])
    assert _closest_point_with_margin(inside, tri, 0.1) == pytest.approx(inside)
    with pytest.raises(PedibenchError):
        _closest_point_with_margin(inside, tri, 1.0)  # larger than the inradius 0.586


def test_stance_feet_at_nominal_and_swing_lifted(robot, stance):
    feet_nom = robot.foot_positions(robot.nominal_pin_q())
    assert np.max(np.abs(stance.stance_feet_world - feet_nom[[0, 2, 3]])) < 1e-4
    assert np.max(np.abs(stance.swing_foot_world - (feet_nom[1] + [0, 0, 0.08]))) < 1e-4
    # the stored world quantities agree with the configuration
    feet = robot.foot_positions(stance.q_pin)
    assert np.max(np.abs(feet[[0, 2, 3]] - stance.stance_feet_world)) < 1e-12
    assert robot.joints_from_pin_q(stance.q_pin) == pytest.approx(stance.joint_pos_rad, abs=1e-12)


def test_stance_margin_level_and_limits(robot, stance):
    assert stance.com_margin_m >= 0.06
    tri = stance.stance_feet_world[:, :2]
    assert support_margin(stance.com_world[:2], tri) == pytest.approx(stance.com_margin_m, abs=1e-6)
    assert np.abs(stance.base_quat_wxyz[1:]).max() < 1e-5  # level, no yaw
    assert np.all(stance.joint_pos_rad >= robot.joint_lower_rad)
    assert np.all(stance.joint_pos_rad <= robot.joint_upper_rad)
    # nominal CoM is on the LF-RH diagonal: close to zero margin, so the shift was needed
    com_nom = pin.centerOfMass(robot.pin_model, robot.pin_model.createData(), robot.nominal_pin_q())
    assert support_margin(com_nom[:2], tri) < 0.03


def test_larger_margin_and_cache(robot):
    s = three_leg_stance(robot, lift_m=0.05, margin_m=0.09)
    assert s.com_margin_m >= 0.09
    assert three_leg_stance(robot, lift_m=0.05, margin_m=0.09) is s


def test_impossible_margin_raises(robot):
    with pytest.raises(PedibenchError):
        three_leg_stance(robot, margin_m=0.5)


def test_mujoco_transition_holds_three_leg_stance(robot, stance):
    """Nominal -> stance over 1 s, then hold 3 s: no fall, LF/LH/RH always in contact, RF up."""
    sim = Simulator(WorldConfig())
    sim.reset()
    tr = stance_transition(robot)
    n = 8  # 50 Hz commands at dt 0.0025
    dt = n * sim.cfg.physics_dt_s
    feet_start = sim.state().foot_pos_world.copy()
    feet_hold = None
    contact_ok = True
    for k in range(int(round((tr.duration_s + 3.0) / dt))):
        t = k * dt
        q_t, tau_t = tr.at(t)
        sim.apply(JointCommand(joint_pos_target_rad=q_t, torque_ff_nm=tau_t))
        sim.step(n)
        assert not sim.fallen()
        if t > tr.duration_s:
            feet_hold = sim.state().foot_pos_world.copy() if feet_hold is None else feet_hold
            contact_ok &= bool(np.all(sim.state().foot_contact[[0, 2, 3]]))
    s = sim.state()
    assert contact_ok
    assert not s.foot_contact[1]
    assert s.foot_pos_world[1, 2] - feet_start[1, 2] > 0.05  # RF really lifted (0.08 commanded)
    # stance feet: the legs settle ~2 cm inward under PD in the first 0.2 s, then stay put
    assert np.max(np.linalg.norm(s.foot_pos_world[[0, 2, 3], :2] - feet_start[[0, 2, 3], :2], axis=1)) < 0.04
    assert np.max(np.linalg.norm(s.foot_pos_world[[0, 2, 3], :2] - feet_hold[[0, 2, 3], :2], axis=1)) < 0.01
    # base ends near the solved posture (PD sag allowed)
    assert np.linalg.norm(s.base_pos_world - stance.base_pos_world) < 0.04
