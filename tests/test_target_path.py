"""Moving targets: a path's timing and points, the seeded sampler's bounds, and the same path for every controller."""

import math

import numpy as np
import pytest

from pedibench.core.frames import Frame
from pedibench.core.state import JointCommand
from pedibench.harness.episode import EpisodeSpec, episode_trace, run_episode
from pedibench.harness.experiment import load_experiment
from pedibench.harness.sweep import jobs_for
from pedibench.harness.target_path import PathSampler, TargetPath
from pedibench.sim.world import Simulator, WorldConfig

# start at (0, 0, 0) held until 1 s (+ 0.5 s hold); 3 m along x at 1.5 m/s (2 s); hold 1 s; 4 m along y at 2 m/s
# (2 s); hold 0.5 s: knots 0, 1.5, 3.5, 4.5, 6.5, 7.0 s
PATH = TargetPath(((0, 0, 0), (3, 0, 0), (3, 4, 0)), (1.5, 2.0), (0.5, 1.0, 0.5), start_s=1.0)


def test_knots_and_points_of_a_hand_made_path():
    t, p = PATH.knots()
    np.testing.assert_allclose(t, [0.0, 1.5, 3.5, 4.5, 6.5, 7.0], atol=1e-12)
    assert PATH.end_s == pytest.approx(7.0) and PATH.motion_end_s == pytest.approx(6.5)
    assert PATH.length_m == pytest.approx(7.0)
    np.testing.assert_allclose(PATH.target_at(0.0), [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(PATH.target_at(1.5), [0, 0, 0], atol=1e-12)  # the start hold
    np.testing.assert_allclose(PATH.target_at(2.5), [1.5, 0, 0], atol=1e-12)  # 1 s into the first segment
    np.testing.assert_allclose(PATH.target_at(4.0), [3, 0, 0], atol=1e-12)  # the hold at the corner
    np.testing.assert_allclose(PATH.target_at(5.0), [3, 1, 0], atol=1e-12)  # 0.5 s at 2 m/s
    np.testing.assert_allclose(PATH.target_at(100.0), [3, 4, 0], atol=1e-12)  # after the end: the last point
    np.testing.assert_allclose(PATH.target_at([2.5, 5.0]), [[1.5, 0, 0], [3, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(PATH.speed_at([1.0, 2.0, 4.0, 5.0, 6.9]), [0, 1.5, 0, 2.0, 0], atol=1e-12)


@pytest.mark.parametrize(
    "bad",
    [
        dict(waypoints_m=(), speeds_m_s=(), holds_s=()),
        dict(waypoints_m=((0, 0, 0), (1, 0, 0)), speeds_m_s=(0.0,), holds_s=(0, 0)),
        dict(waypoints_m=((0, 0, 0), (1, 0, 0)), speeds_m_s=(-1.0,), holds_s=(0, 0)),
        dict(waypoints_m=((0, 0, math.nan), (1, 0, 0)), speeds_m_s=(1.0,), holds_s=(0, 0)),
        dict(waypoints_m=((0, 0, 0), (1, 0, 0)), speeds_m_s=(1.0,), holds_s=(0, -1)),
        dict(waypoints_m=((0, 0, 0), (1, 0, 0)), speeds_m_s=(1.0, 1.0), holds_s=(0, 0)),
    ],
)
def test_bad_paths_are_refused(bad):
    with pytest.raises(ValueError):
        TargetPath(**bad)


SAMPLER = PathSampler(
    start_low=(0.45, -0.45, -0.35),
    start_high=(0.75, -0.05, -0.15),
    heading_deg=(-60.0, 60.0),
    length_m=(1.5, 2.5),
    speed_m_s=(0.2, 0.4),
    height_m=(-0.44, 0.66),
    hold_s=3.0,
    return_fraction=(0.25, 0.75),
    return_hold_s=2.0,
)


def test_sampler_is_seeded():
    a, b = SAMPLER.sample(0, 3, 1.0), SAMPLER.sample(0, 3, 1.0)
    assert a == b
    assert SAMPLER.sample(0, 4, 1.0) != a and SAMPLER.sample(1, 3, 1.0) != a


def test_sampled_paths_stay_inside_their_bounds():
    tol = 1e-9
    for i in range(300):
        p = SAMPLER.sample(7, i, 1.0)
        start, end, back = (np.array(w) for w in p.waypoints_m)
        assert np.all(start >= np.array(SAMPLER.start_low) - tol) and np.all(
            start <= np.array(SAMPLER.start_high) + tol
        )
        move = end - start
        length = math.hypot(move[0], move[1])
        assert 1.5 - tol <= length <= 2.5 + tol
        assert -60 - 1e-6 <= math.degrees(math.atan2(move[1], move[0])) <= 60 + 1e-6
        assert -0.44 - tol <= end[2] <= 0.66 + tol
        assert all(0.2 - tol <= v <= 0.4 + tol for v in p.speeds_m_s)
        frac = np.linalg.norm(back - end) / np.linalg.norm(start - end)  # on the way back, 25-75 % of the move
        np.testing.assert_allclose(np.cross(back - end, start - end), 0.0, atol=1e-9)
        assert 0.25 - 1e-9 <= frac <= 0.75 + 1e-9
        assert p.holds_s == (0.0, 3.0, 2.0) and p.start_s == 1.0
        assert p.end_s <= SAMPLER.longest_s(1.0) + 1e-9


def test_scaled_sampler_scales_lengths_and_speeds_not_times():
    s = SAMPLER.scaled(0.5)
    p, q = SAMPLER.sample(0, 0, 1.0), s.sample(0, 0, 1.0)
    np.testing.assert_allclose(np.array(q.waypoints_m), 0.5 * np.array(p.waypoints_m), atol=1e-12)
    assert q.end_s == pytest.approx(p.end_s, abs=1e-9)


def test_every_controller_and_scenario_meets_the_same_paths():
    exp = load_experiment("teleop_tracking", quick=True)
    jobs = list(jobs_for(exp, ["fixed_base_ik", "wbc_qp"], 0))
    by_ctrl: dict[str, dict] = {}
    for key, ctrl, spec, *_ in jobs:
        by_ctrl.setdefault(ctrl, {})[(key.scenario, key.episode)] = spec.path
    assert by_ctrl["fixed_base_ik"] == by_ctrl["wbc_qp"] and len(by_ctrl["wbc_qp"]) == 6
    assert all(isinstance(p, TargetPath) for p in by_ctrl["wbc_qp"].values())
    assert exp.target_paths(0) == exp.target_paths(0) and exp.target_paths(0) != exp.target_paths(1)
    for (_, i), p in by_ctrl["wbc_qp"].items():
        assert p == exp.target_paths(0)[i]  # the index's path, whichever ground it is run on


class Recorder:
    name = "recorder"
    target_frame, control_dt_s = Frame.CONTROL, 0.02

    def reset(self, robot, state):
        self.q, self.seen = robot.nominal_joint_pos_rad.copy(), []

    def compute(self, state, target):
        self.seen.append((state.time_s, np.array(target)))
        return JointCommand(joint_pos_target_rad=self.q)


def test_the_controller_sees_the_paths_point_at_each_call():
    path = TargetPath(((0.5, -0.2, -0.3), (0.8, -0.2, -0.1)), (0.5,), (0.1, 0.2), start_s=0.2)
    c = Recorder()
    spec = EpisodeSpec(world=WorldConfig(), duration_s=path.end_s, path=path)
    rec = run_episode(Simulator(spec.world), c, spec)
    for t, target in c.seen:
        np.testing.assert_allclose(target, path.target_at(t), atol=1e-12)
    # the record keeps the target over time (world frame; the control frame starts at the base)
    np.testing.assert_allclose(rec.target_world[-1] - rec.base_pos_world[0], [0.8, -0.2, -0.1], atol=1e-9)
    tr = episode_trace(rec)
    np.testing.assert_allclose(tr["target_m"][-1], [0.8, -0.2, -0.1], atol=1e-3)
