"""wbc_qp's high-reach mode (baselines/wbc_high_reach.py): the reach-pose solver on a 1.25 m button target,
the mode staying off (bit-identical commands) for a close target, and a button_press episode it wins."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from pedibench.baselines.wbc_high_reach import solve_reach_pose
from pedibench.baselines.wbc_qp import WbcConfig, WbcQPController, make_wbc_qp

from pedibench.control.stance import support_margin, three_leg_stance
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

# The button_press foot-frame target (scene script, shank_up): sphere centre at the button's centre
# height 1.25 m, pressed 3 mm past the end stop of a button whose wall stands 0.75 m ahead.
BUTTON_FRAME_TARGET = np.array([0.725, -0.2, 1.27])


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


def test_reach_pose_for_a_1_25_m_button(robot):
    st = three_leg_stance(robot)
    feet = robot.foot_positions(st.q_pin)
    pose = solve_reach_pose(robot, feet, 0.0, BUTTON_FRAME_TARGET, st.q_pin, st.joint_pos_rad, margin_m=0.04)
    assert pose.success
    # recomputed from the returned configuration, not from the solver's own bookkeeping
    solved = robot.foot_positions(pose.q_pin)
    stance = list(robot.spec.stance_indices)
    np.testing.assert_allclose(solved[stance], feet[stance], atol=1e-6)
    assert np.linalg.norm(solved[robot.spec.swing_index] - BUTTON_FRAME_TARGET) < 5e-3
    com = pin.centerOfMass(robot.pin_model, robot.pin_model.createData(), pose.q_pin)
    assert support_margin(com[:2], feet[stance, :2]) >= 0.04 - 1e-6
    # the hip had to rise: a level base reaches 0.65 m from a hip at ~0.53 m, short of 1.27 m
    assert pose.hip_world[2] > 0.65
    # ... and brought the target back within the level base's reach ball of the planned hip
    assert np.linalg.norm(BUTTON_FRAME_TARGET - pose.hip_world) < WbcConfig().reach_radius_m
    roll, pitch, _ = pin.rpy.matrixToRpy(pose.rotation_base_to_world)
    assert abs(roll) > np.radians(5) and pitch < 0  # rolled away from the RF side and pitched nose up
    knees = [robot.joint_names.index(robot.spec.knee_joint(leg)) for leg in robot.spec.legs]
    bend = np.sign(robot.nominal_joint_pos_rad[knees]) * pose.joint_pos_rad[knees]
    assert bend.min() >= 0.1 - 1e-6
    assert np.all(pose.joint_pos_rad >= robot.joint_lower_rad) and np.all(pose.joint_pos_rad <= robot.joint_upper_rad)


def _run(robot, cfg: WbcConfig, target_control: np.ndarray, n_steps: int):
    sim = Simulator(WorldConfig())
    s0 = sim.reset()
    ctrl = WbcQPController(robot, cfg)
    ctrl.reset(robot, s0)
    taus = []
    for _ in range(n_steps):
        cmd = ctrl.compute(sim.state(), target_control)
        taus.append(cmd.torque_ff_nm.copy())
        sim.apply(cmd)
        sim.step(1)
    return ctrl, np.array(taus)


def test_mode_stays_off_for_a_close_target(robot):
    """A close-range target: the mode never triggers, and the torques equal those with the mode off, to the bit."""
    target = np.array([0.6, -0.25, -0.25])  # control frame, the close-range box
    n = 1000  # 2.5 s: landing, the shift and 1 s of swing
    on, tau_on = _run(robot, WbcConfig(), target, n)
    _, tau_off = _run(robot, WbcConfig(high_reach=False), target, n)
    assert on.high_reach is not None and not on.high_reach.active and on.high_reach.n_plans == 0
    assert np.array_equal(tau_on, tau_off)


def test_button_press_episode_succeeds(robot):
    """One full button_press episode (8 s simulated, ~15 s here) with wbc_qp: the button clicks, gently,
    and the robot stands."""
    from pedibench.harness.episode import run_episode
    from pedibench.harness.experiment import load_experiment
    from pedibench.harness.scenes import score

    exp = load_experiment("button_press")
    sc_, _, spec, _ = exp.episodes(robot, 0)[0]
    sim = Simulator(spec.world, spec.disturbances)
    reads, times = [], []

    def on_control(state, _target):
        if int(round(state.time_s * 400)) % 20 == 0:
            times.append(state.time_s)
            reads.append(sim.scene.read(sim.data))

    ctrl = make_wbc_qp(robot)
    rec = run_episode(sim, ctrl, spec, on_control=on_control)
    peak = max(r["force_n"] for r in reads)
    out = score(spec.world.scene, times, reads, rec.fallen, peak)
    assert ctrl.high_reach.engaged
    assert out["success"], (max(r["travel_m"] for r in reads), peak)
    assert out["peak_force_n"] < 40.0 and not rec.fallen
