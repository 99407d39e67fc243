"""Registry behaviour and a conformance run over every registered controller."""

import numpy as np
import pytest

from pedibench.controller import Controller, available_controllers, make_controller, registry
from pedibench.episode import EpisodeSpec, run_episode
from pedibench.errors import UnknownNameError
from pedibench.robot_model import load_robot
from pedibench.state import JointCommand
from pedibench.world import Simulator, WorldConfig

# Factories that need an argument (e.g. onnx:PATH) are covered by their own tests.
PARAMETRIC = {n for n, e in registry().items() if getattr(e.factory, "requires_arg", False)}


def test_onnx_declares_that_it_needs_a_path():
    if "onnx" in available_controllers():
        assert "onnx" in PARAMETRIC


def test_unknown_name_lists_valid_ones():
    with pytest.raises(UnknownNameError) as e:
        make_controller("nope", load_robot("anymal_c"))
    assert "stand" in e.value.valid and "valid controllers:" in str(e.value)


def test_registry_lists_entry_points_even_when_unloadable():
    reg = registry()
    assert "stand" in reg and reg["stand"].factory is not None
    for name, entry in reg.items():
        assert (entry.factory is None) == (entry.error is not None), name


class Spy:
    """Wraps a controller and checks every command it returns."""

    def __init__(self, inner):
        self.inner = inner
        self.name, self.target_frame, self.control_dt_s = inner.name, inner.target_frame, inner.control_dt_s
        self.n = 0

    def reset(self, robot, state):
        self.inner.reset(robot, state)

    def compute(self, state, target):
        cmd = self.inner.compute(state, target)
        assert isinstance(cmd, JointCommand)
        fields = [cmd.joint_pos_target_rad, cmd.joint_vel_target_rad_s, cmd.torque_ff_nm]
        assert any(f is not None for f in fields)
        for f in fields:
            if f is not None:
                assert np.shape(f) == (12,) and np.all(np.isfinite(f))
        self.n += 1
        return cmd


@pytest.mark.parametrize("name", [n for n in available_controllers() if n not in PARAMETRIC])
def test_every_registered_controller_runs_a_short_episode(name):
    sim = Simulator(WorldConfig())
    ctrl = make_controller(name, sim.robot)
    assert isinstance(ctrl, Controller)
    spy = Spy(ctrl)
    rec = run_episode(sim, spy, EpisodeSpec(duration_s=1.0, targets=((0.0, (0.6, -0.25, -0.25)),)))
    assert spy.n > 0 and not rec.fallen
