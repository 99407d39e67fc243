"""The whole-body controllers' model of the joints' damping and friction (``pedibench.baselines.drive_model``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pedibench.baselines.drive_model import IDENTIFIED, JointDriveModel, drive_for, identified_drive
from pedibench.baselines.wbc_problem import WholeBodyQP
from pedibench.baselines.wbc_qp import WbcConfig, make_wbc_qp, parse_arg
from pedibench.baselines.wbc_tasks import BASE_NV

from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.core.state import EstimatedState
from pedibench.fidelity.profile import ActuationConfig, Profile
from pedibench.harness.episode import EpisodeSpec, run_episode
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

ROBOT = load_robot("anymal_c")
SWING = ROBOT.spec.swing_index


def _exact_state():
    return Simulator(WorldConfig()).reset(seed=0)


def test_passive_torque_is_damping_plus_smoothed_coulomb_friction():
    drive = JointDriveModel(damping_nm_s_per_rad=1.0, friction_nm=0.1, friction_smoothing_rad_s=0.05)
    qd = np.array([-3.0, -0.05, 0.0, 0.01, 2.0])
    expected = 1.0 * qd + 0.1 * np.tanh(qd / 0.05)
    np.testing.assert_allclose(drive.passive_torque_nm(qd), expected, rtol=0, atol=1e-15)
    # opposes the motion: the joints must add it; at speed the friction is its full 0.1 N m
    assert drive.passive_torque_nm(np.array([5.0]))[0] == pytest.approx(5.1, abs=1e-12)
    assert drive.passive_torque_nm(np.zeros(3)).tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("field", ["damping_nm_s_per_rad", "friction_nm", "friction_smoothing_rad_s"])
@pytest.mark.parametrize("bad", [-0.1, float("nan")])
def test_drive_model_refuses_negative_or_nan_values_naming_the_field(field, bad):
    with pytest.raises(ValueError, match=field):
        JointDriveModel(**{field: bad})


def test_auto_uses_the_identified_drive_on_an_estimated_state_only():
    exact = _exact_state()
    estimated = EstimatedState(**{f: getattr(exact, f) for f in exact.__dataclass_fields__})
    anymal = IDENTIFIED["anymal_c"]
    assert identified_drive(ROBOT) == anymal and anymal.damping_nm_s_per_rad == 1.0 and anymal.friction_nm == 0.1
    assert drive_for("auto", ROBOT, exact) is None  # the ideal profile: exact state, ideal joints
    assert drive_for("auto", ROBOT, estimated) == anymal
    assert drive_for("identified", ROBOT, exact) == anymal
    assert drive_for("off", ROBOT, estimated) is None
    with pytest.raises(UnknownNameError, match="drive_model"):
        drive_for("guess", ROBOT, exact)


def test_wbc_qp_setting_is_checked():
    assert parse_arg("drive_model=identified").drive_model == "identified"
    with pytest.raises(PedibenchError, match="drive_model"):
        parse_arg("drive_model=guess")


def test_the_qp_adds_the_passive_torque_to_the_joint_rows_only():
    """nle's joint rows grow by d qd + f tanh(qd / v_f) of the joint velocities; the base rows are untouched."""
    rng = np.random.default_rng(3)
    q = ROBOT.pin_q([0.0, 0.0, 0.53], [1.0, 0.0, 0.0, 0.0], ROBOT.nominal_joint_pos_rad + rng.normal(0, 0.05, 12))
    v = rng.normal(0, 2.0, ROBOT.pin_model.nv)
    plain, modelled = WholeBodyQP(ROBOT, WbcConfig()), WholeBodyQP(ROBOT, WbcConfig())
    modelled.drive = JointDriveModel(damping_nm_s_per_rad=1.0, friction_nm=0.1)
    plain._terms(q, v)
    modelled._terms(q, v)
    np.testing.assert_array_equal(modelled.nle[:BASE_NV], plain.nle[:BASE_NV])
    np.testing.assert_allclose(
        modelled.nle[BASE_NV:] - plain.nle[BASE_NV:], modelled.drive.passive_torque_nm(v[BASE_NV:]), rtol=0, atol=1e-12
    )


def _reach(drive_model: str) -> tuple[float, float, float]:
    """wbc_qp reaching a raised target on joints with the realistic profile's damping and friction (exact state):
    the largest lag of the foot behind its reference in the swing (m), the largest force the base-wrench observer
    reads (N) and the final error (m)."""
    prof = Profile(name="drive", actuation=ActuationConfig(damping_nm_s_per_rad=1.0, friction_nm=0.1))
    spec = EpisodeSpec(duration_s=4.0, targets=((0.0, (0.45, -0.3, 0.25)),), profile=prof)
    sim = Simulator(spec.world, ())
    ctrl = make_wbc_qp(ROBOT, f"drive_model={drive_model}")
    lag, force = [], []

    class Probe:  # reads the controller after each call
        control_dt_s, target_frame = ctrl.control_dt_s, ctrl.target_frame

        def reset(self, robot, state):
            ctrl.reset(robot, state)

        def compute(self, state, target):
            cmd = ctrl.compute(state, target)
            if ctrl._begun and ctrl.swing_p is not None:
                lag.append(float(np.linalg.norm(ctrl.swing_p - state.foot_pos_world[SWING])))
                force.append(float(np.linalg.norm(ctrl.observer.estimate[:3])))
            return cmd

    rec = run_episode(sim, Probe(), spec)
    assert not rec.fallen
    return max(lag), max(force), float(rec.error_m[-1])


def test_modelled_damping_keeps_the_swing_foot_on_its_reference_and_the_observer_quiet():
    """Measured: lag 0.089 m off, 0.007 m identified; observer 48 N off, 12 N identified; final 2.3 mm, 0.3 mm."""
    lag_off, force_off, _ = _reach("off")
    lag_id, force_id, final_id = _reach("identified")
    assert lag_off > 0.05  # the unmodelled damping: the foot trails its reference
    assert lag_id < 0.02 and lag_id < 0.25 * lag_off
    assert force_id < 0.5 * force_off  # the lost torque no longer reads as a push on the base
    assert final_id < 0.005


def test_the_identified_drive_reaches_the_mpc_wbc_configs():
    """mpc_wbc's locomotion QPs and its reach take the setting of their own whole-body configs."""
    from pedibench.baselines.mpc_wbc import MpcWbcController
    from pedibench.baselines.mpc_wbc_config import MpcWbcConfig

    base = MpcWbcConfig()
    cfg = replace(
        base,
        wbc_walk=replace(base.wbc_walk, drive_model="identified"),
        wbc_walk3=replace(base.wbc_walk3, drive_model="off"),
        wbc_reach=replace(base.wbc_reach, drive_model="identified"),
    )
    ctrl = MpcWbcController(ROBOT, cfg)
    state = _exact_state()
    ctrl.reset(ROBOT, state)
    assert ctrl.loco.wbc4.drive == IDENTIFIED["anymal_c"] and ctrl.loco.wbc3.drive is None
    ctrl.reach.reset(ROBOT, state)  # as its reach mode begins
    assert ctrl.reach.qp.drive == IDENTIFIED["anymal_c"]
    default = MpcWbcController(ROBOT)
    default.reset(ROBOT, _exact_state())
    assert default.loco.wbc4.drive is None and default.reach.qp.drive is None  # exact state: ideal joints
