"""Registry behaviour and a conformance run over every registered controller."""

import numpy as np
import pytest

from pedibench.control.protocol import ENTRY_POINT_GROUP, Controller, available_controllers, make_controller, registry
from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.core.state import JointCommand
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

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


def _not_a_controller(robot, arg):
    return object()


def _with_entry_points(monkeypatch, **extra: str) -> None:
    """Add ``name=value`` entry points to the controller group (on top of the installed ones)."""
    import importlib.metadata as md

    real = md.entry_points

    def entry_points(**kw):
        eps = list(real(**kw))
        if kw.get("group") == ENTRY_POINT_GROUP:
            eps += [md.EntryPoint(name=n, value=v, group=ENTRY_POINT_GROUP) for n, v in extra.items()]
        return eps

    monkeypatch.setattr(md, "entry_points", entry_points)


def test_a_broken_entry_point_is_listed_with_its_reason_and_refused_by_name(monkeypatch, capsys, tmp_path):
    from pedibench.cli import main

    _with_entry_points(
        monkeypatch,
        missing_extra="pedibench_no_such_package.ctrl:make",  # an optional extra that is not installed
        typo="pedibench.control.stand:make_stnad",  # the module imports, the factory is not there
        stand="pedibench_no_such_package:make",  # a plug-in may not replace a built-in
    )
    reg = registry()
    assert reg["missing_extra"].factory is None and reg["typo"].factory is None
    assert reg["missing_extra"].error.startswith("ModuleNotFoundError: ") and "pedibench_no_such_package" in (
        reg["missing_extra"].error
    )
    assert reg["typo"].error.startswith("AttributeError: ") and "make_stnad" in reg["typo"].error
    assert reg["missing_extra"].source == "pedibench_no_such_package.ctrl:make"
    assert reg["stand"].source == "builtin" and reg["stand"].factory is not None
    assert "missing_extra" not in available_controllers() and "stand" in available_controllers()
    with pytest.raises(PedibenchError, match="'typo' is registered but cannot load: AttributeError"):
        make_controller("typo", load_robot("anymal_c"))
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "  missing_extra  (unavailable: ModuleNotFoundError: " in out
    code = main(["run", "stand_still", "-c", "typo", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "'typo' is registered but cannot load" in err


def test_a_factory_that_returns_no_controller_is_refused(monkeypatch):
    _with_entry_points(monkeypatch, odd=f"{__name__}:_not_a_controller")
    assert registry()["odd"].factory is _not_a_controller
    with pytest.raises(PedibenchError, match="'odd' does not implement the Controller protocol"):
        make_controller("odd", load_robot("anymal_c"))


class Spy:
    """Wraps a controller and checks every command it returns."""

    def __init__(self, inner, n_joints: int):
        self.inner = inner
        self.n_joints = n_joints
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
                assert np.shape(f) == (self.n_joints,) and np.all(np.isfinite(f))
        self.n += 1
        return cmd


@pytest.mark.parametrize("name", [n for n in available_controllers() if n not in PARAMETRIC])
def test_every_registered_controller_runs_a_short_episode(name):
    sim = Simulator(WorldConfig())
    ctrl = make_controller(name, sim.robot)
    assert isinstance(ctrl, Controller)
    spy = Spy(ctrl, sim.robot.spec.n_joints)
    rec = run_episode(sim, spy, EpisodeSpec(duration_s=1.0, targets=((0.0, (0.6, -0.25, -0.25)),)))
    assert spy.n > 0 and not rec.fallen
