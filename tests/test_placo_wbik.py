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
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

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
    ctrl = make_controller("placo_wbik", sim.robot)
    rec = run_episode(sim, ctrl, EpisodeSpec(duration_s=4.0, targets=((0.0, tuple(INSIDE[0])),)))
    err = rec.error_m

    def at(t_s: float) -> float:
        return float(err[np.argmin(np.abs(rec.t_s - t_s))])

    assert at(1.0) > 0.25
    assert at(1.0) > at(1.4) > at(1.8)
    assert at(4.0) < 0.03  # m; the PD follows the IK posture, with a small sag
    assert not rec.fallen and rec.info_counts.get("unreachable", 0) == 0


def test_factory():
    assert make_placo_wbik(ROBOT).control_dt_s == 0.02
    with pytest.raises(PedibenchError):
        make_placo_wbik(ROBOT, "unexpected")


def test_bench_reports_milliseconds_per_step_and_per_target(monkeypatch):
    """Under a clock that moves 1 ms per reading, each timed IK step takes 1 ms and the workspace call (100
    targets in quick mode) 1 ms: the figures must read 1.0 ms and 0.01 ms, whatever the machine."""
    from itertools import count
    from types import SimpleNamespace

    ticks = count()
    monkeypatch.setattr(placo_wbik, "time", SimpleNamespace(perf_counter=lambda: next(ticks) * 1e-3))
    out = placo_wbik.bench(quick=True)
    assert set(out) == {"placo_wbik_solve_ms_median", "placo_wbik_workspace_ms_per_target"}
    assert out["placo_wbik_solve_ms_median"] == pytest.approx(1.0, rel=1e-9)
    assert out["placo_wbik_workspace_ms_per_target"] == pytest.approx(0.01, rel=1e-9)
