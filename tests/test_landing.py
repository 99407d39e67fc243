"""Tests for pedibench.control.landing: blind touchdown on the robot's own state."""

from __future__ import annotations

import numpy as np
import pytest
from fakes import standing_state

from pedibench.control.landing import Landing, LandingConfig
from pedibench.core.errors import PedibenchError
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, TerrainConfig, WorldConfig


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


def test_hanging_foot_probes_down_and_others_hold(robot):
    land = Landing(robot, LandingConfig(min_hold_s=0.1, probe_speed_m_s=0.2, max_probe_m=0.15))
    contact = np.array([True, True, False, True])  # LH hangs
    s0 = standing_state(robot, foot_contact=contact)
    land.reset(s0)
    q0 = land.q_hold_rad.copy()
    for k in range(1, 26):  # 0.5 s at 50 Hz
        cmd = land.command(standing_state(robot, time_s=0.02 * k, foot_contact=contact))
    lh = list(robot.spec.leg_joint_indices("LH"))
    others = [i for i in range(12) if i not in lh]
    np.testing.assert_allclose(cmd.joint_pos_target_rad[others], q0[others], atol=0)
    # LH extended: its foot moved down by speed x (0.5 - 0.1 s) in the nominal pose's kinematics
    q = robot.nominal_pin_q()
    q_cmd = robot.pin_q(q[:3], [1, 0, 0, 0], cmd.joint_pos_target_rad)
    drop = robot.foot_positions(q)[2, 2] - robot.foot_positions(q_cmd)[2, 2]
    assert 0.06 < drop < 0.09  # 0.08 m to first order (the fake state never moves, so the Jacobian is fixed)
    n_probing = sum(0.02 * k >= 0.1 - 1e-12 for k in range(1, 26))  # calls from min_hold_s on, 0.02 s each
    assert land.probed_m[2] == pytest.approx(0.2 * 0.02 * n_probing, abs=1e-9) and not land.done


def test_probe_depth_is_bounded_and_landing_times_out(robot):
    land = Landing(robot, LandingConfig(min_hold_s=0.1, max_s=1.0, max_probe_m=0.05))
    contact = np.array([True, True, False, True])
    land.reset(standing_state(robot, foot_contact=contact))
    for k in range(1, 60):
        land.command(standing_state(robot, time_s=0.02 * k, foot_contact=contact))
        if land.done:
            break
    assert land.probed_m[2] == pytest.approx(0.05)
    assert land.done and land.duration_s == pytest.approx(1.0)


def test_rest_on_all_feet_ends_landing(robot):
    land = Landing(robot, LandingConfig(min_hold_s=0.15, rest_s=0.05))
    land.reset(standing_state(robot))
    t = 0.0
    while not land.done:
        t += 0.0025
        land.command(standing_state(robot, time_s=t))
    assert land.duration_s == pytest.approx(0.2, abs=0.003)
    np.testing.assert_allclose(land.feet_world, standing_state(robot).foot_pos_world)


def test_invalid_config():
    with pytest.raises(PedibenchError):
        LandingConfig(min_hold_s=1.0, max_s=0.5)


def test_lands_on_rough_ground_with_all_feet_down(robot):
    sim = Simulator(WorldConfig(terrain=TerrainConfig(kind="rough", seed=1), friction=0.8))
    s = sim.reset()
    land = Landing(robot)
    land.reset(s)
    while not land.done:
        sim.apply(land.command(s))
        sim.step(8)
        s = sim.state()
    assert land.duration_s < LandingConfig().max_s  # came to rest, did not time out
    assert s.foot_contact.all() and not sim.fallen()
