"""Tests of the wrench observer of the whole-body controllers (``pedibench.baselines.wbc_observer``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from pedibench.baselines import wbc_qp
from pedibench.baselines.wbc_observer import BaseWrenchObserver
from pedibench.baselines.wbc_qp import WbcConfig, make_wbc_qp
from pedibench.baselines.wbc_tasks import BASE_NV

from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

ROBOT = load_robot("anymal_c")
SWING = ROBOT.spec.swing_index
STANCE = ROBOT.spec.stance_indices
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
G = 9.81
# one filter step takes the whole new value: the estimates are those of a single step, exactly
ONE_STEP = replace(WbcConfig(), observer_tau_s=1e-6)


def _kinematics(rng: np.random.Generator):
    """M (nv, nv), nle (nv,), stance Jacobian (9, nv), swing Jacobian (3, nv) and drift (3,) at a random state."""
    r, m = ROBOT, ROBOT.pin_model
    d = m.createData()
    joints = wbc_qp._stance_posture(r) + rng.normal(0, 0.05, r.spec.n_joints)
    q = r.pin_q([0.01, -0.02, 0.53], [1.0, 0.0, 0.0, 0.0], joints)
    v = rng.normal(0, 0.2, m.nv)
    M = pin.crba(m, d, q).copy()
    M = np.triu(M) + np.triu(M, 1).T
    nle = pin.rnea(m, d, q, v, np.zeros(m.nv)).copy()
    pin.computeJointJacobians(m, d, q)
    pin.forwardKinematics(m, d, q, v, np.zeros(m.nv))
    pin.updateFramePlacements(m, d)
    jac = [pin.getFrameJacobian(m, d, r.foot_frame_ids[i], LWA)[:3].copy() for i in range(r.spec.n_legs)]
    drift = pin.getFrameClassicalAcceleration(m, d, r.foot_frame_ids[SWING], LWA).linear.copy()
    return v, M, nle, np.concatenate([jac[i] for i in STANCE]), jac[SWING], drift


def _observe(rng, f_swing_of_acc, cfg=ONE_STEP, touching=False, prior_kg=0.0, qdd_std=2.0):
    """One observer step on motion generated with stance forces, a base wrench and the swing foot force
    ``f_swing_of_acc(a_foot)`` (N, world); returns the observer, the true base wrench and the swing force."""
    v, M, nle, Jc, Js, drift = _kinematics(rng)
    dt = 0.0025
    qdd = rng.normal(0, qdd_std, len(v))
    f_stance = np.tile([5.0, -3.0, 150.0], len(STANCE)) + rng.normal(0, 5.0, 3 * len(STANCE))
    f_swing = f_swing_of_acc(Js @ qdd + drift)
    # M qdd + h = S'tau + J_c'f + J_s'f_s + [w; 0]: the joint rows give tau, the base rows the wrench w
    # that the feet do not explain (random here, as qdd is)
    gen = M @ qdd + nle - Jc.T @ f_stance - Js.T @ f_swing
    w_true = gen[:BASE_NV]
    obs = BaseWrenchObserver(ROBOT, cfg)
    if prior_kg:
        obs.probe_load(prior_kg * G / cfg.foot_load_probe_n_s)
    obs.remember(v, 0.0, M, nle, Jc, STANCE, Js, drift, touching)
    obs.update(v + dt * qdd, dt, ROBOT.joints_from_pin_v(gen))
    return obs, w_true, f_swing, Js


@pytest.mark.parametrize("mass_kg", [0.5, 2.0, 3.0])
def test_hanging_mass_is_fitted_with_its_inertia_and_leaves_the_base_rows(mass_kg):
    rng = np.random.default_rng(1)
    obs, w_true, f_swing, Js = _observe(rng, lambda a: -mass_kg * (np.array([0, 0, G]) + a))
    assert obs.foot_mass_kg == pytest.approx(mass_kg, rel=1e-9)
    np.testing.assert_allclose(obs.foot_load_world_n, [0.0, 0.0, -mass_kg * G], atol=1e-8)
    # the load's weight is the foot's, not the base's; its inertia stays in the base wrench
    inertia = f_swing - obs.foot_load_world_n
    np.testing.assert_allclose(obs.estimate, w_true + Js[:, :BASE_NV].T @ inertia, atol=1e-7)


def test_load_is_clipped_to_the_stated_maximum():
    rng = np.random.default_rng(2)
    # 98 N > foot_load_max_n, moving slowly (a 10 kg mass shaken sideways is more than a 3.5 kg load
    # explains, so the fit would hold: an object)
    obs, *_ = _observe(rng, lambda a: -10.0 * (np.array([0, 0, G]) + a), qdd_std=0.1)
    assert -obs.foot_load_world_n[2] == pytest.approx(ONE_STEP.foot_load_max_n, abs=1e-12)


@pytest.mark.parametrize("push_n", [[0.0, 0.0, 30.0], [-25.0, 5.0, 0.0], [-25.0, 0.0, -10.0]])
def test_a_push_on_the_foot_is_no_load_and_stays_in_the_base_wrench(push_n):
    """The reaction of a box top (upward), a button (horizontal) or a door that drags the foot down by
    friction (horizontal and down: an object, as the load does not explain the horizontal part, so no
    1 kg is fitted): not compensated at the foot (integral action against a rigid object), so the base
    wrench carries all of it, as without the load model."""
    rng = np.random.default_rng(3)
    push = np.array(push_n)
    obs, w_true, _, Js = _observe(rng, lambda a: push)
    assert obs.foot_mass_kg == 0.0 and not obs.foot_load_world_n.any()
    np.testing.assert_allclose(obs.estimate, w_true + Js[:, :BASE_NV].T @ push, atol=1e-7)


def test_while_the_foot_touches_something_the_load_is_held_and_the_rest_goes_to_the_base():
    """Pressing on a button with 2 kg hanging at the foot: the contact carries an unknown share, so the
    mass is not refitted; the held load still leaves the base rows."""
    rng = np.random.default_rng(5)
    push = np.array([-25.0, 0.0, 0.0])
    obs, w_true, f_swing, Js = _observe(
        rng, lambda a: push - 2.0 * (np.array([0, 0, G]) + a), touching=True, prior_kg=2.0
    )
    assert obs.foot_mass_kg == pytest.approx(2.0, abs=1e-12)
    np.testing.assert_allclose(obs.estimate, w_true + Js[:, :BASE_NV].T @ (f_swing - obs.foot_load_world_n), atol=1e-7)


def test_probe_raises_the_load_at_its_rate_up_to_the_maximum_and_seeds_the_fit():
    obs = BaseWrenchObserver(ROBOT, WbcConfig())
    cfg = obs.cfg
    obs.probe_load(0.1)
    assert -obs.foot_load_world_n[2] == pytest.approx(0.1 * cfg.foot_load_probe_n_s, rel=1e-12)
    obs.probe_load(10.0)
    assert -obs.foot_load_world_n[2] == pytest.approx(cfg.foot_load_max_n, rel=1e-12)
    # the filtered fit continues from the probed mass: a step that measures that same mass keeps it
    rng = np.random.default_rng(6)
    m = cfg.foot_load_max_n / G
    obs2, *_ = _observe(rng, lambda a: -m * (np.array([0, 0, G]) + a), cfg=cfg, prior_kg=m)
    assert obs2.foot_mass_kg == pytest.approx(m, rel=1e-9)
    # ... and a step that measures no load only blends toward 0 kg: an unseeded fit would drop to 0 at once
    half = replace(cfg, observer_tau_s=0.005)  # a = dt / tau = 0.5 on the 2.5 ms step
    obs3, *_ = _observe(np.random.default_rng(6), lambda a: np.zeros(3), cfg=half, prior_kg=m)
    assert 0.2 * m < obs3.foot_mass_kg < 0.8 * m


def test_batched_solve_matches_per_leg_least_squares():
    rng = np.random.default_rng(4)
    _, _, _, Jc, Js, _ = _kinematics(rng)
    J = np.vstack([Jc, Js])
    legs = [*STANCE, SWING]
    cols = BaseWrenchObserver(ROBOT, ONE_STEP).leg_cols[legs]
    r = rng.normal(0, 20.0, ROBOT.pin_model.nv)
    f = BaseWrenchObserver._foot_forces(J, r, cols)
    for k, c in enumerate(cols):
        expect = np.linalg.lstsq(J[3 * k : 3 * k + 3, c].T, r[c], rcond=None)[0]
        np.testing.assert_allclose(f[k], expect, rtol=1e-10, atol=1e-10)


def _hold_under_payload(arg: str, payload_kg: float = 2.0, duration_s: float = 4.0):
    """(final foot error (m), controller) of ``wbc_qp`` holding a low target (0.34 m below the control frame,
    close_range_tracking's first) with a mass rigidly fixed at the swing foot."""
    sim = Simulator(WorldConfig(payload_kg=payload_kg))
    s = sim.reset()
    ctrl = make_wbc_qp(ROBOT, arg)
    ctrl.reset(ROBOT, s)
    target = np.array([0.6411, -0.3421, -0.3418])
    for _ in range(int(duration_s / sim.cfg.physics_dt_s)):
        s = sim.state()
        sim.apply(ctrl.compute(s, target))
        sim.step(1)
    s = sim.state()
    return float(np.linalg.norm(s.foot_pos_world[SWING] - ctrl.frame.to_world(target))), ctrl


def test_foot_holds_its_target_under_a_2_kg_load():
    err, ctrl = _hold_under_payload("")
    assert ctrl.observer.foot_mass_kg == pytest.approx(2.0, abs=0.05)
    assert err < 1e-3  # measured 3e-6 m after 4 s


@pytest.mark.parametrize("arg", ["foot_load_max_n=0", "foot_load_probe_n_s=0"])
def test_without_the_load_model_or_the_lift_off_probe_the_loaded_foot_stays_down(arg):
    """No load model, or no probe before lift-off (the ground carries the load, so it is never seen):
    the foot does not leave the ground, 0.36 m from the target (measured)."""
    err, ctrl = _hold_under_payload(arg)
    assert ctrl.observer.foot_mass_kg == 0.0
    assert err > 0.1


def test_fit_waits_the_holdoff_after_a_contact_before_refitting():
    """A foot sliding on a door face touches, lets go and touches again: the fit waits
    ``foot_load_holdoff_s`` after the last contact, then fits the hanging mass."""
    rng = np.random.default_rng(7)
    v, M, nle, Jc, Js, drift = _kinematics(rng)
    dt, mass_kg = 0.0025, 2.0
    qdd = rng.normal(0, 0.1, len(v))
    f_swing = -mass_kg * (np.array([0, 0, G]) + Js @ qdd + drift)
    tau = ROBOT.joints_from_pin_v(M @ qdd + nle - Js.T @ f_swing)  # stance feet carry nothing here
    obs = BaseWrenchObserver(ROBOT, ONE_STEP)

    def step(t0_s: float, touching: bool) -> float:
        obs.remember(v, t0_s, M, nle, Jc, STANCE, Js, drift, touching)
        obs.update(v + dt * qdd, t0_s + dt, tau)
        return obs.foot_mass_kg

    assert step(0.0, touching=True) == 0.0
    assert step(ONE_STEP.foot_load_holdoff_s / 2, touching=False) == 0.0  # within the hold-off: held
    assert step(ONE_STEP.foot_load_holdoff_s + 0.01, touching=False) == pytest.approx(mass_kg, rel=1e-9)


def _noisy_hold(mass_kg: float, noisy: bool, duration_s: float = 12.0, seed: int = 0):
    """(fitted mass (n,) kg, base-wrench estimate (n, 6)) of a robot holding still with ``mass_kg`` hanging at the
    lifted swing foot and a constant unexplained base wrench, from velocities and torques with the noise of
    the `realistic` profile as the controller sees it: joint velocity 0.02 rad/s and torque 0.2 N m white
    (the sensors), base angular velocity 0.0035 rad/s (the gyro), base velocity 0.0005 rad/s (the filter's
    estimate moves by 0.0006-0.0008 m/s from one sample to the next while trotting, measured)."""
    rng = np.random.default_rng(seed)
    v, M, nle, Jc, Js, drift = _kinematics(np.random.default_rng(11))
    f_stance = np.tile([5.0, -3.0, 150.0], len(STANCE))
    gen = nle - Jc.T @ f_stance - Js.T @ np.array([0.0, 0.0, -mass_kg * G])  # qdd = 0
    gen[:BASE_NV] -= np.array([20.0, -10.0, 5.0, 1.0, -2.0, 0.5])  # what the feet do not explain
    tau = ROBOT.joints_from_pin_v(gen)
    sd = np.r_[np.full(3, 0.0005), np.full(3, 0.0035), np.full(ROBOT.pin_model.nv - BASE_NV, 0.02)]
    obs = BaseWrenchObserver(ROBOT, WbcConfig())
    dt = 0.0025
    mass, wrench = [], []
    for k in range(round(duration_s / dt)):
        obs.remember(v + rng.normal(0, 1, len(v)) * sd, k * dt, M, nle, Jc, STANCE, Js, drift, False)
        obs.update(v + rng.normal(0, 1, len(v)) * sd, (k + 1) * dt, tau + rng.normal(0, 0.2, len(tau)), noisy=noisy)
        mass.append(obs.foot_mass_kg)
        wrench.append(obs.estimate.copy())
    exact = BaseWrenchObserver(ROBOT, WbcConfig())
    exact.remember(v, 0.0, M, nle, Jc, STANCE, Js, drift, False)
    for k in range(400):  # the noiseless estimate, converged
        exact.update(v, (k + 1) * dt, tau)
        exact.remember(v, (k + 1) * dt, M, nle, Jc, STANCE, Js, drift, False)
    return np.array(mass), np.array(wrench) - exact.estimate, exact.foot_mass_kg


@pytest.mark.parametrize("mass_kg", [0.0, 2.0])
def test_the_observer_does_not_wind_up_on_noise(mass_kg):
    mass, wrench_err, exact_kg = _noisy_hold(mass_kg, noisy=True)
    assert exact_kg == pytest.approx(mass_kg, abs=0.01)
    late = slice(len(mass) // 3, None)  # after the first 4 s: nothing may creep
    # measured (12 s, seed 0): 2 kg fitted within 1.72-2.24 kg, no load within 0-0.16 kg; the wrench within
    # 5.1 N and 2.7 N m of the noiseless estimate
    assert np.all(np.abs(mass[late] - mass_kg) < 0.4)
    assert np.abs(wrench_err[late, :3]).max() < 8.0 and np.abs(wrench_err[late, 3:]).max() < 4.0
    last, mid = np.abs(wrench_err[-len(mass) // 3 :]).max(0), np.abs(wrench_err[late][: len(mass) // 3]).max(0)
    assert np.all(last < 2.0 * mid + 1.0)  # bounded, not growing


def test_unfiltered_the_noise_loses_the_load_or_invents_one():
    """What the filter is for: on the same noise the finite-difference path (exact inputs) fits a
    spurious 0.42 kg with no load and loses a 2 kg load altogether (measured)."""
    invented, *_ = _noisy_hold(0.0, noisy=False)
    lost, *_ = _noisy_hold(2.0, noisy=False)
    assert invented[-1] > 0.2 and lost[-1] < 1.0
