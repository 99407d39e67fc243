"""Tests of the placo whole-body IK (``pedibench.baselines.placo_wbik``)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from pedibench.baselines import placo_wbik
from pedibench.baselines.placo_wbik import PlacoWbikConfig, make_placo_wbik, stance_workspace

from pedibench.control.protocol import make_controller
from pedibench.control.stance import support_margin
from pedibench.core.errors import PedibenchError
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig, steps_per_period

ROBOT = load_robot("anymal_c")
INSIDE = np.array([[0.6, -0.25, -0.25], [0.5, -0.15, -0.3], [0.55, -0.35, -0.2]])  # control frame, m
OUTSIDE = np.array([[2.0, 0.0, 0.0], [0.0, -1.0, 0.5], [0.6, -0.25, -1.0]])  # far ahead, far right-up, underground


def test_placo_model_matches_pinocchio():
    rw = placo_wbik.placo_robot(ROBOT)
    assert rw.total_mass() == pytest.approx(ROBOT.total_mass_kg, abs=1e-6)
    ik = placo_wbik._Ik(ROBOT, PlacoWbikConfig(), 0.02)
    # the same configuration, mapped by joint name, puts the feet at the same places in both models
    q = ik.pin_q()
    feet = ROBOT.foot_positions(q)
    for leg in range(4):
        assert np.allclose(ik.frame_pos(leg), feet[leg], atol=1e-9)
    com = pin.centerOfMass(ROBOT.pin_model, ROBOT.pin_model.createData(), q)
    assert np.allclose(np.asarray(ik.rw.com_world()), com, atol=1e-9)


def test_workspace_reaches_inside_and_reports_outside():
    targets = np.vstack([INSIDE, OUTSIDE])
    ok, residual = stance_workspace(ROBOT, targets, return_residuals=True)
    assert ok[:3].all()
    assert np.all(residual[:3] < 0.01)  # m, kinematic residual inside the workspace
    assert not ok[3:].any()
    assert np.all(residual[3:] > 0.05)


def test_workspace_solution_is_statically_stable():
    cfg = PlacoWbikConfig()
    ik = placo_wbik._Ik(ROBOT, cfg, 0.02)
    target = INSIDE[0] + np.array([0, 0, ROBOT.nominal_base_height_m])
    for _ in range(40):
        ik.step(target)
    q = ik.pin_q()
    feet = ROBOT.foot_positions(q)
    nominal = ROBOT.foot_positions(ROBOT.nominal_pin_q())
    assert np.abs(feet[[0, 2, 3]] - nominal[[0, 2, 3]]).max() < 1e-4  # stance feet did not move
    com = pin.centerOfMass(ROBOT.pin_model, ROBOT.pin_model.createData(), q)
    assert support_margin(com[:2], nominal[[0, 2, 3], :2]) >= cfg.com_margin_m - 1e-3
    j = ROBOT.joints_from_pin_q(q)
    assert np.all(j >= ROBOT.joint_lower_rad - 1e-6) and np.all(j <= ROBOT.joint_upper_rad + 1e-6)
    assert np.linalg.norm(feet[1] - target) < 0.01


def test_workspace_rejects_bad_input():
    with pytest.raises(PedibenchError):
        stance_workspace(ROBOT, np.array([[np.nan, 0, 0]]))
    with pytest.raises(PedibenchError):
        stance_workspace(ROBOT, np.zeros((4, 2)))


def test_short_simulation_reaches_target():
    sim = Simulator(WorldConfig())
    s = sim.reset()
    ctrl = make_controller("placo_wbik", sim.robot)
    ctrl.reset(sim.robot, s)
    target_world = ctrl.frame.to_world(INSIDE[0])
    n = steps_per_period(sim.cfg.physics_dt_s, ctrl.control_dt_s)
    errs = {}
    for _ in range(int(round(4.0 / ctrl.control_dt_s))):
        s = sim.state()
        cmd = ctrl.compute(s, ctrl.frame.from_world(target_world))
        assert cmd.joint_pos_target_rad.shape == (12,) and np.all(np.isfinite(cmd.torque_ff_nm))
        sim.apply(cmd)
        sim.step(n)
        errs[round(sim.data.time, 3)] = float(np.linalg.norm(sim.state().foot_pos_world[1] - target_world))
    assert errs[1.0] > 0.25
    assert errs[1.0] > errs[1.4] > errs[1.8]
    assert errs[4.0] < 0.03  # m; the PD follows the IK posture, with a small sag
    assert not sim.fallen()
    assert not cmd.info["unreachable"]


def test_factory():
    assert make_placo_wbik(ROBOT).control_dt_s == 0.02
    with pytest.raises(PedibenchError):
        make_placo_wbik(ROBOT, "unexpected")


def test_bench_keys():
    out = placo_wbik.bench(quick=True)
    assert out["placo_wbik_solve_ms_median"] > 0
    assert out["placo_wbik_workspace_ms_per_target"] > 0
