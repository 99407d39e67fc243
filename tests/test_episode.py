"""The runner, with fake controllers: rates, frames, info counting, bad targets."""

import numpy as np
import pytest

from pedibench.core.errors import InvalidTargetError
from pedibench.core.frames import Frame
from pedibench.core.state import JointCommand
from pedibench.harness.episode import EpisodeSpec, episode_metrics, run_episode
from pedibench.sim.world import Simulator, WorldConfig


class Recorder:
    name = "recorder"

    def __init__(self, frame=Frame.CONTROL, dt=0.02):
        self.target_frame, self.control_dt_s = frame, dt
        self.targets, self.resets = [], 0

    def reset(self, robot, state):
        self.resets += 1
        self.q = robot.nominal_joint_pos_rad.copy()

    def compute(self, state, target):
        self.targets.append(np.array(target))
        return JointCommand(joint_pos_target_rad=self.q, info={"flag": len(self.targets) % 2 == 0, "x": 3})


@pytest.fixture(scope="module")
def sim():
    return Simulator(WorldConfig())


def test_rate_and_frame(sim):
    c = Recorder(Frame.CONTROL, dt=0.02)
    spec = EpisodeSpec(duration_s=1.0, targets=((0.0, (0.6, -0.25, -0.25)), (0.5, (0.5, -0.2, -0.3))))
    rec = run_episode(sim, c, spec)
    assert c.resets == 1 and len(c.targets) == 50 and rec.n_calls == 50
    np.testing.assert_allclose(c.targets[0], [0.6, -0.25, -0.25], atol=1e-12)
    np.testing.assert_allclose(c.targets[-1], [0.5, -0.2, -0.3], atol=1e-12)  # schedule switched at 0.5 s
    assert rec.info_counts == {"flag": 25}  # only True flags are counted
    assert len(rec.t_s) == 51 and rec.t_s[-1] == pytest.approx(1.0)


def test_per_physics_step_controller_is_recorded_at_50_hz(sim):
    c = Recorder(Frame.WORLD, dt=None)
    rec = run_episode(sim, c, EpisodeSpec(duration_s=0.5))
    assert len(c.targets) == 200  # 400 Hz
    assert len(rec.t_s) == 26
    # No target given: hold the swing foot where it started (world frame).
    np.testing.assert_allclose(c.targets[0], rec.swing_foot_world[0], atol=1e-12)


def test_metrics_row(sim):
    spec = EpisodeSpec(duration_s=1.0)
    m = episode_metrics(run_episode(sim, Recorder(), spec), spec, (0, 2, 3))
    assert set(m) >= {
        "final_error_m",
        "fallen",
        "stance_kept",
        "base_displacement_m",
        "compute_us_median",
        "info_counts",
    }
    assert not m["fallen"] and m["stance_kept"] and m["final_error_m"] < 0.03


@pytest.mark.parametrize("bad", [(np.nan, 0, 0), (np.inf, 0, 0), (1.0, 2.0)])
def test_bad_targets_are_rejected(bad):
    with pytest.raises(InvalidTargetError):
        EpisodeSpec(targets=((0.0, bad),))


def test_record_buffer_fits_any_duration(sim):
    rec = run_episode(sim, Recorder(Frame.WORLD, dt=None), EpisodeSpec(duration_s=0.51))
    assert rec.t_s[-1] == pytest.approx(0.51) and len(rec.t_s) == 27
