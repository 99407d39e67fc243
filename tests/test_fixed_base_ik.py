"""Tests for pedibench.baselines.fixed_base_ik: leg kinematics, DLS, workspace, controller, closed loop."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from fakes import standing_state
from pedibench.baselines.fixed_base_bench import bench
from pedibench.baselines.fixed_base_ik import (
    FixedBaseIKConfig,
    FixedBaseIKController,
    close_range_box_control,
    kinematic_workspace,
    make_fixed_base_ik,
)

from pedibench.control.protocol import make_controller
from pedibench.core.errors import InvalidTargetError, PedibenchError
from pedibench.core.frames import Frame
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

SWING = [3, 4, 5]


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


@pytest.fixture(scope="module")
def ctrl(robot) -> FixedBaseIKController:
    return make_fixed_base_ik(robot)


def _random_leg_q(chain, rng, n):
    return rng.uniform(chain.lower_rad, chain.upper_rad, (n, 3))


def test_chain_matches_pinocchio(robot, ctrl):
    m, d = robot.pin_model, robot.pin_model.createData()
    rng = np.random.default_rng(0)
    for q_leg in _random_leg_q(ctrl.chain, rng, 10):
        qj = robot.nominal_joint_pos_rad.copy()
        qj[SWING] = q_leg
        q = robot.pin_q([0, 0, 0], [1, 0, 0, 0], qj)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        fid = robot.foot_frame_ids[1]
        J_pin = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3][:, robot.pin_v_index[SWING]]
        foot_b, J_b = ctrl.chain.fk_jac(q_leg[None])
        foot_s, *cols = ctrl._scalar.fk_jac(*q_leg)
        np.testing.assert_allclose(foot_b[0], d.oMf[fid].translation, atol=1e-12)
        np.testing.assert_allclose(foot_s, d.oMf[fid].translation, atol=1e-12)
        np.testing.assert_allclose(J_b[0], J_pin, atol=1e-12)
        np.testing.assert_allclose(np.array(cols).T, J_pin, atol=1e-12)


def test_jacobian_matches_finite_differences(ctrl):
    rng = np.random.default_rng(1)
    h = 1e-6
    for q in _random_leg_q(ctrl.chain, rng, 10):
        _, J = ctrl.chain.fk_jac(q[None])
        J_fd = np.zeros((3, 3))
        for k in range(3):
            dq = np.zeros(3)
            dq[k] = h
            J_fd[:, k] = (ctrl.chain.fk_jac((q + dq)[None])[0][0] - ctrl.chain.fk_jac((q - dq)[None])[0][0]) / (2 * h)
        np.testing.assert_allclose(J[0], J_fd, atol=1e-8)


def test_converges_below_1mm_on_reachable_targets(ctrl):
    """Targets = FK of random joint angles within 0.6 rad of the stance leg: < 1 mm within 20 iterations."""
    rng = np.random.default_rng(2)
    q_stance = ctrl.stance.joint_pos_rad[SWING]
    q_goal = np.clip(q_stance + rng.uniform(-0.6, 0.6, (200, 3)), ctrl.chain.lower_rad, ctrl.chain.upper_rad)
    targets, _ = ctrl.chain.fk_jac(q_goal)
    worst_iters = 0
    for t in targets:
        q, err, iters = ctrl._scalar.solve(tuple(t), tuple(q_stance), 0.01, 1e-4, 20)
        assert err < 1e-3
        worst_iters = max(worst_iters, iters)
    assert worst_iters <= 20
    # and the batched solver agrees
    _, res = ctrl.chain.solve_batch(targets, q_stance, iters=20)
    assert np.max(res) < 1e-3


def test_error_decreases_each_iteration(ctrl):
    q_stance = tuple(ctrl.stance.joint_pos_rad[SWING])
    target = tuple(ctrl.target_in_stance_base(np.array([0.6, -0.25, -0.25])))
    errs = [ctrl._scalar.solve(target, q_stance, 0.01, 0.0, k)[1] for k in range(12)]
    assert all(b <= a + 1e-12 for a, b in zip(errs, errs[1:], strict=False))
    assert errs[-1] < 1e-6


def test_joint_limits_never_exceeded(ctrl):
    rng = np.random.default_rng(3)
    targets = rng.uniform([-0.5, -1.5, -1.5], [1.5, 1.0, 1.0], (300, 3))  # many far outside the workspace
    q_stance = ctrl.stance.joint_pos_rad[SWING]
    lo, hi = ctrl.chain.lower_rad, ctrl.chain.upper_rad
    for t in targets:
        q, err, _ = ctrl._scalar.solve(tuple(t), tuple(q_stance), 0.01, 1e-4, 30)
        assert np.all(np.asarray(q) >= lo) and np.all(np.asarray(q) <= hi)
        assert np.isfinite(err)
    q, _ = ctrl.chain.solve_batch(targets, q_stance)
    assert np.all(q >= lo) and np.all(q <= hi)
    # the IK limits lie within the URDF limits
    robot = ctrl.robot
    assert np.all(lo >= robot.joint_lower_rad[SWING]) and np.all(hi <= robot.joint_upper_rad[SWING])


def test_unreachable_target_flagged_finite_settled_and_closest(robot):
    c = make_fixed_base_ik(robot)
    c.reset(robot, standing_state(robot, time_s=0.0))
    target = np.array([1.5, -0.8, 0.3])  # ~1.3 m from the shoulder
    cmds = [c.compute(standing_state(robot, time_s=1.0 + 0.02 * k), target) for k in range(150)]
    for cmd in cmds:
        assert np.all(np.isfinite(cmd.joint_pos_target_rad)) and np.all(np.isfinite(cmd.torque_ff_nm))
    assert cmds[-1].info["unreachable"] is True
    last = np.array([cmd.joint_pos_target_rad for cmd in cmds[-20:]])
    assert np.max(np.abs(last - last[-1])) < 1e-9  # settled, no oscillation
    residual = cmds[-1].info["ik_residual_m"]
    # closest point: no configuration in a dense random sample gets closer (1 mm slack)
    rng = np.random.default_rng(4)
    feet, _ = c.chain.fk_jac(_random_leg_q(c.chain, rng, 50000))
    best = np.min(np.linalg.norm(feet - c.target_in_stance_base(target), axis=1))
    assert residual <= best + 1e-3
    # a reachable target is not flagged
    cmd = None
    for k in range(100):
        cmd = c.compute(standing_state(robot, time_s=4.0 + 0.02 * k), np.array([0.6, -0.25, -0.25]))
    assert cmd.info["unreachable"] is False and cmd.info["ik_residual_m"] < 1e-4


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0], [0.5, 0.0], [[0.5, 0, 0]], "x"])
def test_invalid_targets_rejected(robot, bad):
    c = make_fixed_base_ik(robot)
    c.reset(robot, standing_state(robot, time_s=0.0))
    with pytest.raises(InvalidTargetError):
        c.compute(standing_state(robot, time_s=2.0), bad)


def test_transition_phase_then_stance_legs_hold(robot):
    c = make_fixed_base_ik(robot)
    c.reset(robot, standing_state(robot, time_s=10.0))  # clock starts at reset, not at 0
    first = c.compute(standing_state(robot, time_s=10.0), np.array([0.6, -0.25, -0.25]))
    np.testing.assert_allclose(first.joint_pos_target_rad, robot.nominal_joint_pos_rad, atol=1e-12)
    assert first.info["in_transition"] is True
    for t in (10.5, 10.6):  # at rest on four feet from 10.5 s: the landing ends 0.05 s later
        landed = c.compute(standing_state(robot, time_s=t), np.array([0.6, -0.25, -0.25]))
        assert landed.info["in_transition"] is True
    assert c.landing.done and c.landing.duration_s == pytest.approx(0.6)
    later = c.compute(standing_state(robot, time_s=12.5), np.array([0.6, -0.25, -0.25]))
    stance_joints = [i for i in range(12) if i not in SWING]
    np.testing.assert_allclose(later.joint_pos_target_rad[stance_joints], c.stance.joint_pos_rad[stance_joints])
    assert c.target_frame is Frame.CONTROL


def test_target_frame_transform_consistent(ctrl, robot):
    # The stance swing foot, expressed in the control frame (base started at the nominal height), maps
    # back onto the chain's FK at the stance angles.
    foot_control = ctrl.stance.swing_foot_world - np.array([0, 0, robot.nominal_base_height_m])
    fk, _ = ctrl.chain.fk_jac(ctrl.stance.joint_pos_rad[SWING][None])
    np.testing.assert_allclose(ctrl.target_in_stance_base(foot_control), fk[0], atol=1e-9)


def test_kinematic_workspace(robot, ctrl):
    rng = np.random.default_rng(5)
    q_stance = ctrl.stance.joint_pos_rad[SWING]
    q = np.clip(q_stance + rng.uniform(-0.5, 0.5, (100, 3)), ctrl.chain.lower_rad, ctrl.chain.upper_rad)
    feet_base, _ = ctrl.chain.fk_jac(q)
    feet_control = feet_base + ctrl.stance_base_in_control
    far = feet_control + np.array([2.0, 0.0, 0.0])
    ok = kinematic_workspace(robot, np.vstack([feet_control, far]))
    assert ok.shape == (200,) and ok.dtype == bool
    assert ok[:100].all() and not ok[100:].any()
    # consistent with the controller's own solver on the close-range box
    lo, hi = close_range_box_control()
    box = rng.uniform(lo, hi, (40, 3))
    ws = kinematic_workspace(robot, box, tol_m=0.01)
    for t, w in zip(box, ws, strict=True):
        _, err, _ = ctrl._scalar.solve(tuple(ctrl.target_in_stance_base(t)), tuple(q_stance), 0.01, 1e-5, 60)
        assert (err <= 0.01) == w or abs(err - 0.01) < 1e-4
    assert np.array_equal(ctrl.reachable_in_base(box), kinematic_workspace(robot, box))
    with pytest.raises(PedibenchError):
        kinematic_workspace(robot, np.zeros(3))


def test_bench_reports_microseconds_per_call(monkeypatch):
    """Under a clock that moves 1 us per reading every timed call takes 1 us: each figure must read 1.0."""
    from itertools import count
    from types import SimpleNamespace

    from pedibench.baselines import fixed_base_bench

    ticks = count()
    monkeypatch.setattr(fixed_base_bench, "time", SimpleNamespace(perf_counter=lambda: next(ticks) * 1e-6))
    out = bench(quick=True)
    assert set(out) == {
        "fixed_base_ik_solve_us_median",
        "fixed_base_ik_solve_us_p99",
        "fixed_base_ik_compute_us_median",
    }
    for k, v in out.items():
        assert v == pytest.approx(1.0, rel=1e-6), k


def test_registered():
    c = make_controller("fixed_base_ik", load_robot("anymal_c"))
    assert isinstance(c, FixedBaseIKController)
    assert c.cfg == FixedBaseIKConfig()


def test_mujoco_closed_loop_close_range_target(robot):
    sim = Simulator(WorldConfig())
    c = make_controller("fixed_base_ik", robot)
    rec = run_episode(sim, c, EpisodeSpec(duration_s=4.5, targets=((0.0, (0.6, -0.25, -0.25)),)))
    assert not rec.fallen and rec.t_s[-1] == pytest.approx(4.5)
    assert np.linalg.norm(rec.swing_foot_world[-1] - rec.target_world[-1]) < 0.05
    assert np.all(rec.foot_contact[-1][[0, 2, 3]])
    assert rec.info_counts.get("unreachable", 0) == 0  # never flagged, not only at the end
    # landing, then the whole stance transition, then IK: the transition is played once, in full
    t_transition = rec.info_counts["in_transition"] * c.control_dt_s
    assert c.transition.duration_s <= t_transition <= c.transition.duration_s + 0.5


def test_no_cycle_on_unreachable_target_near_singularity(ctrl):
    """Regression: from this stretched-leg start, undamped-enough DLS steps used to 2-cycle."""
    target = tuple(ctrl.target_in_stance_base(np.array([1.5, -0.8, 0.3])))
    q0 = (0.72, -1.8052032886704987, -0.05)
    errs = [ctrl._scalar.solve(target, q0, 0.01, 0.0, k)[1] for k in range(40)]
    assert all(b <= a + 1e-12 for a, b in zip(errs, errs[1:], strict=False))
    assert errs[-1] < errs[0] - 0.01  # and it actually moves toward the closest point (0.767 m)


@pytest.mark.parametrize("robot_name", ["anymal_c", "go2"])
def test_the_close_range_box_is_the_experiments(robot_name):
    """The controller's design box is experiments/close_range_tracking.toml's, scaled alike (bit for bit)."""
    from pedibench.harness.experiment import load_experiment

    t = load_experiment("close_range_tracking", robot=robot_name).targets
    lo, hi = close_range_box_control(robot_name)
    assert np.array_equal(lo, np.array(t.low)) and np.array_equal(hi, np.array(t.high))
