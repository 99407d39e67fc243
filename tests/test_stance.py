"""Tests for pedibench.control.stance: the three-leg stance posture and the transition into it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from pedibench.control.stance import (
    ThreeLegStance,
    _closest_point_with_margin,
    stance_transition,
    support_margin,
    three_leg_stance,
)
from pedibench.core.errors import PedibenchError
from pedibench.core.state import JointCommand
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig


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


# ----------------------------------------------------------------------------- uneven ground
def _uneven_feet(robot, dz, slope_x=0.0):
    """Nominal feet with heights changed by ``dz`` (4,) m, on a ground plane tilted ``slope_x`` (dz/dx)."""
    feet = robot.foot_positions(robot.nominal_pin_q()).copy()
    feet[:, 2] += np.asarray(dz) + slope_x * feet[:, 0]
    return feet


@pytest.mark.parametrize(
    "dz, slope_x, yaw",
    [
        ([0.05, -0.04, -0.06, 0.07], 0.0, 0.0),  # the paper's terrain spans +-0.08 m
        ([0.0, 0.0, 0.0, 0.0], 0.2, 0.3),  # an 11 degree slope, robot turned by 0.3 rad
        ([0.08, -0.08, -0.06, 0.07], 0.0, -0.5),  # the extremes of the paper's terrain
    ],
)
def test_stance_on_uneven_footprint(robot, dz, slope_x, yaw):
    from pedibench.control.stance import stance_on_feet
    from pedibench.core.frames import yaw_rotation

    feet = _uneven_feet(robot, dz, slope_x)
    st = stance_on_feet(robot, feet, yaw, lift_m=0.08, margin_m=0.06)
    stance_legs = robot.spec.stance_indices
    # the stance feet stay exactly where they stand, the swing foot is lifted straight up
    np.testing.assert_allclose(st.stance_feet_world, feet[list(stance_legs)], atol=1e-6)
    np.testing.assert_allclose(st.swing_foot_world, feet[robot.spec.swing_index] + [0, 0, 0.08], atol=1e-6)
    # level base with the requested heading, CoM inside the real triangle with the margin
    R = pin.Quaternion(*st.base_quat_wxyz[[0]], *st.base_quat_wxyz[1:]).toRotationMatrix()
    np.testing.assert_allclose(R, yaw_rotation(yaw), atol=1e-6)
    assert st.com_margin_m >= 0.06 - 1e-9
    assert support_margin(st.com_world[:2], feet[list(stance_legs), :2]) == pytest.approx(st.com_margin_m, abs=1e-9)
    # base height relative to the stance feet: within 5 cm of the nominal leg length above their mean
    nominal = three_leg_stance(robot)
    h = st.base_pos_world[2] - st.stance_feet_world[:, 2].mean()
    h_nominal = nominal.base_pos_world[2] - nominal.stance_feet_world[:, 2].mean()
    assert abs(h - h_nominal) < 0.05
    assert np.all(st.joint_pos_rad >= robot.joint_lower_rad) and np.all(st.joint_pos_rad <= robot.joint_upper_rad)


def test_stance_on_feet_rejects_bad_input(robot):
    from pedibench.control.stance import stance_on_feet

    with pytest.raises(PedibenchError, match="feet_world"):
        stance_on_feet(robot, np.zeros((3, 3)))
    feet = _uneven_feet(robot, [0, 0, 0, 0])
    feet[0, 0] = np.nan
    with pytest.raises(PedibenchError, match="feet_world"):
        stance_on_feet(robot, feet)


def test_stance_on_nominal_feet_is_the_flat_stance(robot, stance):
    from pedibench.control.stance import stance_on_feet

    st = stance_on_feet(robot, robot.foot_positions(robot.nominal_pin_q()))
    np.testing.assert_allclose(st.joint_pos_rad, stance.joint_pos_rad, atol=1e-6)
    np.testing.assert_allclose(st.base_pos_world, stance.base_pos_world, atol=1e-6)


def test_foothold_transition_keeps_feet_pinned(robot):
    """Every knot of the Cartesian transition keeps the stance feet on their footholds (to 0.1 mm)."""
    from fakes import standing_state

    from pedibench.control.stance import stance_transition_from

    feet = _uneven_feet(robot, [0.03, -0.02, -0.05, 0.04])
    q0 = robot.nominal_pin_q()
    state = standing_state(robot, foot_pos_world=feet)
    # a measured posture consistent with these feet: legs solved for them at the nominal base pose
    from pedibench.control.stance import _legs_ik

    q_meas, err = _legs_ik(robot, q0, feet)
    assert err < 1e-6
    state = standing_state(robot, foot_pos_world=feet, joint_pos_rad=robot.joints_from_pin_q(q_meas))
    hold = state.joint_pos_rad + 0.01  # the PD target sits above the measured joints (sag)
    tr, st = stance_transition_from(robot, state, hold)
    np.testing.assert_allclose(tr.at(0.0)[0], hold, atol=1e-9)  # continuous with the held command
    np.testing.assert_allclose(tr.at(tr.duration_s)[0], st.joint_pos_rad, atol=1e-5)
    stance_legs = list(robot.spec.stance_indices)
    for k in range(len(tr.t_s)):
        if tr.t_s[k] < tr.shift_s:
            continue  # the sag offset fades out during the shift
        q = robot.pin_q([0, 0, 0], [1, 0, 0, 0], tr.q_rad[k])
        # the base pose of the knot is not stored: the leg geometry relative to each other is
        rel = robot.foot_positions(q)[stance_legs]
        np.testing.assert_allclose(rel - rel[0], feet[stance_legs] - feet[stance_legs][0], atol=1e-4)
