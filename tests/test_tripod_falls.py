"""Tests of what keeps ``mpc_wbc``'s walk on three legs standing: a held target that passes behind the hip
starts a walk, a walk that begins from ``wbc_qp``'s reach first stands still on three feet, and a high outward
target does not roll the held trunk over (the abduction clamp)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pedibench.baselines.mpc_wbc import make_mpc_wbc

from pedibench.core.frames import yaw_rotation
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

ROBOT = load_robot("anymal_c")
CLOSE = np.array([0.6, -0.25, -0.25])  # in front of RF, inside wbc_qp's reach (control frame)


def _held_on_three_legs():
    """A controller put in ``hold3`` on a standing state, its target CLOSE."""
    ctrl = make_mpc_wbc(ROBOT)
    state = Simulator(WorldConfig()).reset()
    ctrl.reset(ROBOT, state)
    ctrl.compute(state, CLOSE)  # sets the planned target and the step
    ctrl._enter_walk3(state)
    ctrl.gait.stop()
    ctrl._enter("hold3", state.time_s)
    return ctrl, state


def _beside_hip(ctrl, state, forward_m: float) -> np.ndarray:
    """(3,) world: a point forward_m ahead of RF's hip in the heading frame, 5 cm inward, 0.2 m below."""
    hip = state.base_pos_world + state.rotation_base_to_world @ ctrl.hip_offset
    return hip + yaw_rotation(ctrl._yaw(state)) @ np.array([forward_m, 0.05, -0.2])


def test_a_target_behind_the_hip_is_told_in_the_heading_frame():
    ctrl, state = _held_on_three_legs()
    assert ctrl.behind_hip(state, _beside_hip(ctrl, state, -0.02))
    assert not ctrl.behind_hip(state, _beside_hip(ctrl, state, 0.02))
    # the same points for a base turned by 90 deg (left): "behind" turns with the heading
    quat = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    turned = dataclasses.replace(state, base_quat_wxyz=quat, base_rotation=None)
    assert ctrl.behind_hip(turned, _beside_hip(ctrl, turned, -0.02))
    assert not ctrl.behind_hip(turned, _beside_hip(ctrl, turned, 0.02))


@pytest.mark.parametrize("forward_m, walks", [(-0.10, True), (0.15, False)])
def test_a_held_target_that_passes_behind_the_hip_starts_a_walk(forward_m, walks):
    # wbc_qp's clamp admits both points (within its reach ball), so needs_walk does not walk for either;
    # behind the hip the foot would reach back under the trunk, so the robot walks on three legs instead
    ctrl, state = _held_on_three_legs()
    target_world = _beside_hip(ctrl, state, forward_m)
    assert not ctrl.needs_walk(state, target_world)
    ctrl.compute(state, ctrl.frame.from_world(target_world))
    assert ctrl.mode == ("walk3" if walks else "hold3")
    assert ctrl.n_walks3 == (2 if walks else 1)


def test_a_walk_from_the_reach_stands_still_on_three_feet_before_its_first_step():
    # gait=walk3 from a standing start: wbc_qp lifts RF, then the walk on three legs begins; for
    # walk3_settle_s no stance foot lifts and the velocity command stays zero, then the gait steps
    ctrl = make_mpc_wbc(ROBOT, "gait=walk3")
    sim = Simulator(WorldConfig())
    state = sim.reset()
    ctrl.reset(ROBOT, state)
    target = np.array([1.6, -0.35, -0.2])
    t_walk3 = t_step = None
    v_settle = []
    for _ in range(int(round(2.6 / sim.cfg.physics_dt_s))):
        state = sim.state()
        cmd = ctrl.compute(state, target)
        t = state.time_s
        if cmd.info["mode"] == "walk3" and t_walk3 is None:
            t_walk3 = t
        if t_walk3 is not None and t_step is None:
            if ctrl.gait.swinging.any():
                t_step = t
            else:
                v_settle.append(float(np.linalg.norm(ctrl.walk.v_cmd)))
        sim.apply(cmd)
        sim.step(1)
        assert not sim.fallen(), f"fell at t = {t:.2f} s"
        assert not state.foot_contact[ROBOT.spec.swing_index] or t_walk3 is None
    assert t_walk3 is not None and t_step is not None, "the walk on three legs did not begin and step"
    settle = ctrl.cfg.walk3_settle_s
    assert settle > 0
    assert t_step - t_walk3 == pytest.approx(settle, abs=2 * sim.cfg.physics_dt_s)
    assert max(v_settle) == 0.0  # held at rest while the three feet stand
    assert ctrl.walk.goal_xy is not None and np.linalg.norm(ctrl.walk.v_cmd) > 0.0  # then it walks


def _teleop_flat_18(arg: str | None):
    """teleop_tracking flat #18 (seed 0) to 15.5 s: in hold3 its target goes high and far outward of RF's hip."""
    from pedibench.harness.episode import run_episode
    from pedibench.harness.experiment import load_experiment

    exp = load_experiment("teleop_tracking")
    spec = next(s for sc, i, s, _ in exp.episodes(ROBOT, 0) if sc.name == "flat" and i == 18)
    spec = dataclasses.replace(spec, duration_s=15.5)
    ctrl = make_mpc_wbc(ROBOT, arg)
    roll_deg = []

    def on_control(state, _target):
        if 12.0 <= state.time_s and ctrl.mode == "hold3":  # where the unclamped trunk rolled over
            R = state.rotation_base_to_world
            roll_deg.append(abs(np.degrees(np.arctan2(R[2, 1], R[2, 2]))))

    rec = run_episode(Simulator(spec.world, spec.disturbances), ctrl, spec, on_control=on_control)
    return rec, max(roll_deg, default=0.0)


def test_a_high_outward_target_on_three_legs_does_not_roll_the_trunk_over():
    # RF's abduction at its end stop: without the clamp the foot task rolled the trunk 14 deg in 0.7 s and the
    # robot fell at 14.9 s; with it the trunk stays level (tripod.LevelLegReach)
    rec, roll = _teleop_flat_18(None)
    assert not rec.fallen and 0.0 < roll < 3.0
    rec_off, roll_off = _teleop_flat_18("foot3_level_reach=false")
    assert rec_off.fallen or roll_off > 10.0
