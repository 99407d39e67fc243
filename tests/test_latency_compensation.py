"""Latency compensation: the state a controller gets is carried forward over the observation latency."""

from dataclasses import replace

import numpy as np
import pytest

from pedibench.control.stand import make_stand
from pedibench.core.state import RobotState
from pedibench.fidelity.estimator import EstimatedState, is_estimate, predict_state
from pedibench.fidelity.plant import make_plant
from pedibench.fidelity.profile import EstimatorConfig, Profile, SensingConfig
from pedibench.sim.world import ForceDisturbance, Simulator, WorldConfig

SWAY = (
    ForceDisturbance("base", (0.0, 150.0, 0.0), 0.5, 0.6, "half_sine"),
    ForceDisturbance("base", (120.0, 0.0, 0.0), 1.2, 0.6, "half_sine"),
)


def _profile(compensate: bool, latency_s: float = 0.005) -> Profile:
    """Exact sensors and the ground-truth estimator, only delayed: the error is the latency's alone."""
    return Profile(
        name="delayed",
        sensing=SensingConfig(latency_s=latency_s),
        estimator=EstimatorConfig(kind="ground_truth", latency_compensation=compensate),
    )


def _errors(profile: Profile, duration_s: float = 2.0) -> dict[str, float]:
    """RMS error of what the controller sees against the truth at the same instant (stand, swayed)."""
    sim = Simulator(WorldConfig(), SWAY)
    truth = sim.reset(seed=0)
    plant = make_plant(sim, profile, 0)
    ctrl = make_stand(sim.robot)
    ctrl.reset(sim.robot, plant.reset(truth))
    n = round(ctrl.control_dt_s / sim.cfg.physics_dt_s)
    err: dict[str, list[float]] = {"base_m": [], "tilt_rad": [], "joints_rad": [], "feet_m": [], "vel_m_s": []}
    for _ in range(round(duration_s / ctrl.control_dt_s)):
        truth = sim.state()
        seen = plant.observe(truth)
        assert seen.time_s == truth.time_s
        err["base_m"].append(np.linalg.norm(seen.base_pos_world - truth.base_pos_world))
        dR = seen.rotation_base_to_world.T @ truth.rotation_base_to_world
        err["tilt_rad"].append(np.arccos(np.clip(0.5 * (np.trace(dR) - 1.0), -1.0, 1.0)))
        err["joints_rad"].append(np.linalg.norm(seen.joint_pos_rad - truth.joint_pos_rad))
        err["feet_m"].append(np.linalg.norm(seen.foot_pos_world - truth.foot_pos_world))
        err["vel_m_s"].append(np.linalg.norm(seen.base_linvel_world - truth.base_linvel_world))
        plant.apply(ctrl.compute(seen, truth.foot_pos_world[1]))
        plant.step(n)
    return {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}


def test_compensation_reduces_the_error_against_the_delayed_exact_state():
    delayed = _errors(_profile(False))
    compensated = _errors(_profile(True))
    # Swayed by the pushes, 5 ms late, the state is off by (RMS) 0.64 mm at the base, 0.19 mrad in attitude,
    # 3.4 mrad over the joints, 0.83 mm over the feet, 9.5 mm/s in velocity; carried forward with its own
    # rates, by 0.012 mm, 0.019 mrad, 0.63 mrad, 0.17 mm and 1.9 mm/s (what is left is the rates' change).
    for key in ("base_m", "tilt_rad", "joints_rad", "feet_m"):
        assert delayed[key] > 0, key  # the latency really shows
        assert compensated[key] < 0.35 * delayed[key], (key, compensated[key], delayed[key])
    assert compensated["vel_m_s"] < 0.7 * delayed["vel_m_s"]


def test_no_latency_means_nothing_to_compensate():
    a = _errors(_profile(True, latency_s=0.0025), duration_s=0.5)
    b = _errors(_profile(True, latency_s=0.0025), duration_s=0.5)
    assert a == b  # deterministic
    exact = Profile(name="x", sensing=SensingConfig(), estimator=EstimatorConfig(latency_compensation=True))
    assert exact.is_ideal  # no latency, exact state: the ideal code path, no plant at all


def _moving_state() -> RobotState:
    rng = np.random.default_rng(3)
    return RobotState(
        time_s=1.0,
        base_pos_world=np.array([0.1, -0.2, 0.5]),
        base_quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        base_linvel_world=np.array([0.4, -0.1, 0.05]),
        base_angvel_base=np.array([0.0, 0.0, 0.8]),
        joint_pos_rad=rng.normal(0, 0.5, 12),
        joint_vel_rad_s=rng.normal(0, 2.0, 12),
        joint_torque_nm=rng.normal(0, 10.0, 12),
        foot_pos_world=rng.normal(0, 0.3, (4, 3)),
        foot_contact=np.array([True, False, True, True]),
    )


def test_predict_state_integrates_constant_rates_exactly():
    s = _moving_state()
    acc = np.array([0.2, 0.0, -0.3])
    foot_vel = np.tile([0.5, 0.0, 0.1], (4, 1))
    h = 0.005
    p = predict_state(s, h, acc, foot_vel, 1.005)
    assert is_estimate(p) and isinstance(p, EstimatedState) and not is_estimate(s)
    assert p.time_s == 1.005
    np.testing.assert_allclose(p.base_pos_world, s.base_pos_world + h * s.base_linvel_world + 0.5 * h * h * acc)
    np.testing.assert_allclose(p.base_linvel_world, s.base_linvel_world + h * acc)
    np.testing.assert_allclose(p.joint_pos_rad, s.joint_pos_rad + h * s.joint_vel_rad_s)
    np.testing.assert_allclose(p.foot_pos_world, s.foot_pos_world + h * foot_vel)
    yaw = np.arctan2(p.rotation_base_to_world[1, 0], p.rotation_base_to_world[0, 0])
    assert yaw == pytest.approx(0.8 * h, rel=1e-9)  # constant yaw rate from level
    assert np.array_equal(p.joint_vel_rad_s, s.joint_vel_rad_s) and np.array_equal(p.foot_contact, s.foot_contact)
    same = predict_state(s, 0.0, acc, foot_vel, 1.0)
    assert np.array_equal(same.base_pos_world, s.base_pos_world) and np.array_equal(same.joint_pos_rad, s.joint_pos_rad)


def test_the_kinematic_filter_compensates_too():
    """Under the filter (realistic sensors), compensation takes out the latency's share of the error: joints
    3.3 -> 0.81 mrad RMS (measured); attitude 4.08 -> 4.04 mrad and base 3.4 -> 3.2 mm, whose error is the
    filter's own (noise, bias), not the 5 ms."""
    from pedibench.fidelity.profile import load_profile

    real = load_profile("realistic")
    assert real.estimator.latency_compensation
    off = replace(real, estimator=replace(real.estimator, latency_compensation=False))
    on_err, off_err = _errors(real), _errors(off)
    assert on_err["joints_rad"] < 0.8 * off_err["joints_rad"]
    assert on_err["tilt_rad"] < off_err["tilt_rad"]
