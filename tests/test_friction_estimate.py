"""The friction estimate of the whole-body controllers (baselines/friction_estimate.py) and its use in wbc_qp."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pedibench.baselines import wbc_problem
from pedibench.baselines.friction_estimate import FrictionEstimateConfig, FrictionEstimator, foot_force_ratios
from pedibench.baselines.wbc_qp import WbcConfig, make_wbc_qp, parse_arg

from pedibench.core.errors import PedibenchError
from pedibench.harness.episode import run_episode
from pedibench.harness.experiment import load_experiment
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator

DT = 0.0025  # s, one control step at 400 Hz


def _steps(est, n, t0, speed, ratio, legs=(0, 2, 3), loaded=True):
    t = t0
    for _ in range(n):
        t += DT
        est.update(t, legs, np.full(len(legs), speed), np.full(len(legs), ratio), np.full(len(legs), loaded))
    return t


def test_estimate_drops_to_the_ratio_asked_at_slip_after_the_debounce():
    cfg = FrictionEstimateConfig(nominal_mu=0.6, slip_steps=3, margin=0.8)
    est = FrictionEstimator(4, cfg)
    t = _steps(est, 10, 0.0, speed=0.001, ratio=0.3)
    assert est.mu == 0.6
    # the foot speeds up while the QP asks a ratio of 0.25 at the onset, then more
    t = _steps(est, 2, t, speed=0.1, ratio=0.25)
    assert est.mu == 0.6  # two fast steps: not yet a slip
    t = _steps(est, 1, t, speed=0.1, ratio=0.5)
    assert est.mu == pytest.approx(0.8 * 0.25, abs=1e-12)  # the ratio at the onset, not the one since
    assert est.slip_events == 1 and est.slipping.sum() == 3


def _on_ground(est, seconds, t, mu_ground):
    """The QP asks what the cone allows (the estimate, the worst case); the ground slides beyond ``mu_ground``."""
    for _ in range(int(round(seconds / DT))):
        t += DT
        ratio = est.mu
        speed = 0.2 if ratio > mu_ground else 0.001
        est.update(t, (0, 2, 3), np.full(3, speed), np.full(3, ratio), np.ones(3, bool))
    return t


def test_estimate_keeps_dropping_while_a_foot_slips_then_probes_up_to_the_ratio_that_slid():
    cfg = FrictionEstimateConfig(nominal_mu=0.6, margin=0.8, drop_interval_s=0.02, recover_delay_s=1.0)
    est = FrictionEstimator(4, cfg)
    mu_seen = []
    t = 0.0
    for _ in range(200):
        t = _on_ground(est, DT, t, 0.1)
        mu_seen.append(est.mu)
    # down by 0.8 per drop until the feet stick: 0.6 x 0.8^9 = 0.0805; it slid at 0.8^8 x 0.6 = 0.1007
    assert est.mu == pytest.approx(0.6 * 0.8**9, rel=1e-12)
    assert est.upper == pytest.approx(0.6 * 0.8**8, rel=1e-12) and est.lower is None
    assert all(b <= a for a, b in zip(mu_seen, mu_seen[1:], strict=False))  # never up while it slips
    low = est.mu
    t = _on_ground(est, 0.5, t, 0.1)  # the last slide ended at 0.18 s: 0.82 s ago
    assert est.mu == low and est.probes == 0  # within the delay: it holds, not yet known to
    # each second without a slip: the estimate held, one step to the bracket's geometric middle
    t = _on_ground(est, 0.3, t, 0.1)
    assert est.lower == low and est.mu == pytest.approx(math.sqrt(low * est.upper), rel=1e-12)
    t = _on_ground(est, 2.0, t, 0.1)
    assert est.probes == 2 and est.mu <= 0.1  # 0.0900 then 0.0952; then within bracket_tol (10 %): it stops
    assert est.upper <= (1 + cfg.bracket_tol) * est.mu
    assert est.mu == pytest.approx(0.1, rel=0.06) and est.slip_events == 9
    converged = est.mu
    t = _on_ground(est, 1.5, t, 0.1)
    assert est.mu == converged  # no more probes; the bracket is remembered for forget_s (5 s) without a slip
    t = _on_ground(est, 0.45, t, 0.1)
    # forgotten 5 s after the last slide (4.62 s before this wait): the slow rise toward nominal starts
    assert est.upper is None and est.lower is None and converged < est.mu < 0.1
    t = _on_ground(est, 0.5, t, 0.1)
    # and the floor, as slippery as before, shows it by the next slide at 0.1: a new bracket
    assert est.upper == pytest.approx(0.1, rel=0.01) and est.mu == pytest.approx(0.08, rel=0.01)


def test_a_probe_that_slips_falls_back_to_what_held():
    cfg = FrictionEstimateConfig(nominal_mu=0.6, margin=0.8, drop_interval_s=0.02, recover_delay_s=1.0)
    est = FrictionEstimator(4, cfg)
    t = _on_ground(est, 0.5, 0.0, 0.1)  # converges down to 0.0805, slid at 0.1007
    t = _on_ground(est, 1.1, t, 0.1)  # the probe to 0.0900 holds on a 0.1 ground
    held = est.mu
    assert held == pytest.approx(math.sqrt(0.6 * 0.8**9 * 0.6 * 0.8**8), rel=1e-12)
    # the ground becomes a little more slippery (0.092): the next probe (0.0952) slides and returns to 0.0900
    t = _on_ground(est, 1.2, t, 0.092)
    assert est.mu == held and est.lower == held
    assert est.upper == pytest.approx(math.sqrt(held * 0.6 * 0.8**8), rel=1e-12)
    t = _on_ground(est, 2.0, t, 0.092)
    assert est.mu == held  # bracket within 10 %: no more probes


def test_unloaded_feet_and_short_spikes_do_not_count():
    est = FrictionEstimator(4, FrictionEstimateConfig(slip_steps=3))
    t = 0.0
    for _ in range(20):  # fast but unloaded (a lifted foot), then a 2-step spike, repeated
        t = _steps(est, 5, t, speed=0.5, ratio=0.2, loaded=False)
        t = _steps(est, 2, t, speed=0.5, ratio=0.2, loaded=True)
        t = _steps(est, 1, t, speed=0.0, ratio=0.2, loaded=True)
    assert est.mu == 0.6 and est.slip_events == 0


def test_min_mu_bounds_the_estimate_and_configs_are_checked():
    est = FrictionEstimator(4, FrictionEstimateConfig(min_mu=0.05))
    _steps(est, 50, 0.0, speed=0.3, ratio=0.001)
    assert est.mu == 0.05
    for bad in (
        dict(margin=0.0),
        dict(margin=1.5),
        dict(min_mu=0.9),
        dict(slip_steps=0),
        dict(slip_speed_m_s=-1.0),
        dict(bracket_tol=0.0),
        dict(forget_s=0.5, recover_delay_s=1.0),
    ):
        with pytest.raises(PedibenchError):
            FrictionEstimateConfig(**bad)


def test_force_ratios():
    f = np.array([[3.0, 4.0, 50.0], [0.0, 1.0, 0.0], [-6.0, 0.0, 20.0]])
    np.testing.assert_allclose(foot_force_ratios(f), [0.1, 0.0, 0.3], atol=1e-15)


def test_a_given_mu_is_fixed_and_the_default_estimates():
    assert WbcConfig().friction_estimate
    assert not parse_arg("mu=0.1").friction_estimate
    assert parse_arg("mu=0.1,friction_estimate=true").friction_estimate
    assert make_wbc_qp(load_robot("anymal_c"), "mu=0.1").friction is None
    with pytest.raises(PedibenchError):
        parse_arg("mu=0.1,friction_estimate=true,friction_min_mu=0.2")


# ------------------------------------------------------------------------------------- closed loop
def _episode(friction: float, scenario: str = "mu0.1/+x/20N"):
    """wbc_qp (default: the estimate) in the slippery experiment's episode on ``friction``; returns the
    controller, the record and (t, mu, contacts, forces (n_c, 3)) of every QP solved."""
    exp = load_experiment("slippery")
    robot = load_robot(exp.robot)
    spec = next(s for sc, _, s, _ in exp.episodes(robot, 0) if sc.name == scenario)
    spec = replace(spec, world=replace(spec.world, friction=friction), duration_s=4.0)
    ctrl = make_wbc_qp(robot)
    solved = []
    orig = wbc_problem.WholeBodyQP.solve

    def solve(self, q, v, refs, contacts):
        sol = orig(self, q, v, refs, contacts)
        solved.append((self.mu, sol.contacts, sol.forces_world_n.copy()))
        return sol

    wbc_problem.WholeBodyQP.solve = solve
    try:
        rec = run_episode(Simulator(spec.world, spec.disturbances), ctrl, spec)
    finally:
        wbc_problem.WholeBodyQP.solve = orig
    return ctrl, rec, solved


@pytest.fixture(scope="module")
def slippery_run():
    return _episode(0.1)


def test_estimate_falls_to_within_30_percent_of_the_floor_after_slip(slippery_run):
    ctrl, rec, solved = slippery_run
    assert not rec.fallen
    assert ctrl.friction.slip_events >= 1
    mus = np.array([m for m, _, _ in solved])
    first_low = int(np.argmax(mus < 0.6))
    assert first_low > 0
    # the first drop already lands within 30 % of the floor's 0.1, and the lowest value too
    assert abs(mus[first_low] - 0.1) <= 0.03 and abs(mus.min() - 0.1) <= 0.03, (mus[first_low], mus.min())
    # and it stays there while the feet stick (no rise before the recovery delay, 1 s = 400 steps)
    last_drop = int(np.flatnonzero(np.diff(mus) < 0)[-1]) + 1
    assert np.all(np.abs(mus[last_drop : last_drop + 380] - 0.1) <= 0.03)


def test_qp_stance_forces_stay_inside_the_estimated_cone(slippery_run):
    _, _, solved = slippery_run
    n_low = 0
    for mu, _contacts, f in solved:
        # inside the estimated cone |f_t| <= mu f_z, and inside its inscribed polygon: the pyramid
        # |f_x|, |f_y| <= mu / sqrt(2) f_z at the nominal value, the octagon (0.924 mu along any axis) below it
        assert np.all(np.hypot(f[:, 0], f[:, 1]) <= mu * f[:, 2] + 1e-6)
        axis = 1.0 / math.sqrt(2.0) if mu == 0.6 else math.cos(math.pi / 8)
        assert np.all(np.abs(f[:, :2]) <= axis * mu * f[:, 2:3] + 1e-6)
        n_low += mu < 0.6
    assert n_low > 0.5 * len(solved)


def test_estimate_stays_nominal_on_a_high_friction_floor_under_the_same_force():
    ctrl, rec, _ = _episode(1.0)
    assert not rec.fallen
    assert ctrl.friction.mu == 0.6 and ctrl.friction.slip_events == 0


def test_octagon_rows_are_the_polygon_inscribed_in_the_cone():
    from pedibench.baselines.wbc_tasks import VariableLayout, friction_block

    lay = VariableLayout(18, 2)
    b = friction_block(lay, (0, 2), 0.1, 10.0, 600.0, {2: 5.0}, sides=8)
    assert b.C.shape == (20, lay.nx) and b.d.shape == (20,)
    x = np.zeros(lay.nx)
    fz = 100.0
    for k in range(16):  # on the cone's circle: vertices (22.5 deg + k 45 deg) lie on it, mid-edges inside
        a = math.pi / 8 + k * math.pi / 8
        r = 0.1 * fz * (1.0 if k % 2 == 0 else math.cos(math.pi / 8))
        x[lay.force(0)] = [r * math.cos(a), r * math.sin(a), fz]
        x[lay.force(1)] = [0.0, 0.0, 5.0]
        assert np.max(b.C @ x - b.d) <= 1e-9
        x[lay.force(0)] = [1.01 * r * math.cos(a), 1.01 * r * math.sin(a), fz]
        assert np.max((b.C @ x - b.d)[:10]) > 0
    # the unloaded foot's bounds: f_min follows f_max down
    np.testing.assert_allclose(b.d[18:20], [-5.0, 5.0])


def test_episode_metric_of_the_estimate():
    from pedibench.harness.metrics import friction_estimate

    t_mu = np.array([[0.3, 0.6], [0.46, 0.091], [0.47, 0.073], [1.7, 0.0731], [1.72, 0.0732], [1.85, 0.09]])
    m = friction_estimate(t_mu, dt_s=0.1)
    assert m["friction_mu_min"] == 0.073 and m["friction_mu_final"] == 0.09
    assert m["friction_mu_first_drop_s"] == 0.46
    # the lowest per 0.1 s bin, repeated values (to 3 decimals) dropped
    assert m["friction_mu_series"] == [[0.3, 0.6], [0.47, 0.073], [1.85, 0.09]]
    assert friction_estimate(np.array([[0.3, 0.6]]))["friction_mu_first_drop_s"] is None


def test_only_feet_sliding_against_the_asked_force_count():
    from pedibench.baselines.friction_estimate import slides_against

    f = np.array([[10.0, 0.0], [10.0, 0.0], [10.0, 0.0], [0.0, 0.0]])
    v = np.array([[-0.1, 0.0], [-0.1, 0.15], [0.1, 0.0], [-0.1, 0.0]])  # against, 56 deg off, along, no force
    np.testing.assert_array_equal(slides_against(v, f), [True, True, False, False])
    np.testing.assert_array_equal(slides_against(np.array([[-0.1, 0.2]]), f[:1]), [False])  # 63 deg off
    est = FrictionEstimator(4, FrictionEstimateConfig(slip_steps=3))
    t = 0.0
    for _ in range(20):  # fast, loaded, but moving with the force (a foot that rolls or tips): no slip
        t += DT
        est.update(t, (0, 2, 3), np.full(3, 0.2), np.full(3, 0.2), np.ones(3, bool), np.zeros(3, bool))
    assert est.mu == 0.6 and est.slip_events == 0


def test_mpc_wbc_keeps_the_estimate_across_reaches_and_walks_on_it():
    from pedibench.baselines.mpc_wbc import make_mpc_wbc

    exp = load_experiment("slippery")
    robot = load_robot(exp.robot)
    spec = next(s for _, _, s, _ in exp.episodes(robot, 0))
    state = Simulator(spec.world, spec.disturbances).reset()
    ctrl = make_mpc_wbc(robot)
    ctrl.reset(robot, state)
    est = ctrl.reach.friction
    est.mu = 0.12  # as a reach on slippery ground leaves it
    ctrl._enter_reach(state)
    assert ctrl.reach.friction is est and ctrl.reach.friction.mu == 0.12
    mpc0 = ctrl.loco.mpc
    ctrl.loco.set_friction(0.6)  # nominal: nothing changes
    assert ctrl.loco.mpc is mpc0 and ctrl.loco.wbc4.mu == 0.6 and ctrl.loco.wbc4.friction_sides == 4
    ctrl.loco.set_friction(0.12)
    for qp in (ctrl.loco.wbc4, ctrl.loco.wbc3):
        assert qp.mu == 0.12 and qp.friction_sides == 8
    assert ctrl.loco.mpc.cfg.mu == 0.12 and ctrl.loco.mpc is not mpc0
    G = ctrl.loco.mpc._constraints(3)[0]  # the MPC's friction rows use the estimate
    np.testing.assert_allclose(np.unique(np.abs(G)), [0.0, 0.12, 1.0], atol=1e-15)


def _far_walk(friction: float, arg: str = "", duration_s: float = 2.5):
    """mpc_wbc trotting toward the first far_range_low_friction target on flat ground of ``friction``."""
    from pedibench.baselines.mpc_wbc import make_mpc_wbc

    exp = load_experiment("far_range_low_friction")
    robot = load_robot(exp.robot)
    spec = next(s for _, _, s, _ in exp.episodes(robot, 0))
    spec = replace(spec, world=replace(spec.world, friction=friction), duration_s=duration_s)
    ctrl = make_mpc_wbc(robot, arg or None)
    rec = run_episode(Simulator(spec.world, spec.disturbances), ctrl, spec)
    return ctrl, rec


def test_a_trot_on_ice_lowers_the_estimate_and_stays_up():
    # from a standing start no reach has felt the ice: the trot's own stance feet must (before this, on
    # mu = 0.1 it fell within 1 s, the cones at 0.6)
    ctrl, rec = _far_walk(0.1)
    assert ctrl.n_walks >= 1 and ctrl.mode == "walk"
    est = ctrl.reach.friction
    assert est.slip_events >= 1 and 0.05 <= est.mu <= 0.13
    assert ctrl.loco.wbc4.mu == est.mu and ctrl.loco.mpc.cfg.mu == est.mu
    assert not rec.fallen


def test_the_trot_feeds_nothing_when_told_not_to_or_on_grippy_ground():
    on, _ = _far_walk(0.1, duration_s=1.5)
    off, _ = _far_walk(0.1, "walk_friction_estimate=false", duration_s=1.5)
    # off: only the standing start's slides count (wbc_qp before the walk), none of the trot's
    assert off.n_walks >= 1 and off.reach.friction.slip_events < on.reach.friction.slip_events
    assert off.reach.friction.mu > on.reach.friction.mu
    grippy, _ = _far_walk(0.8, duration_s=1.5)
    assert grippy.mode == "walk" and grippy.reach.friction.slip_events == 0 and grippy.reach.friction.mu == 0.6


def test_a_just_landed_foot_under_realistic_sensing_is_not_read_as_a_slide():
    # far_range_tracking flat #24 under `realistic`: 23 ms after LF touched down at 2.26 s its estimated speed
    # read 0.14 m/s on mu = 0.8 and, counted, dropped the estimate to 0.095 (the episode fell in the reach after)
    from pedibench.baselines.mpc_wbc import make_mpc_wbc

    from pedibench.fidelity.profile import load_profile

    exp = load_experiment("far_range_tracking")
    robot = load_robot(exp.robot)
    spec = next(s for sc, i, s, _ in exp.episodes(robot, 0) if sc.name == "flat" and i == 24)
    spec = replace(spec, duration_s=2.4, profile=load_profile("realistic"))
    events = {}
    for arg in ("", "walk_friction_settle_s=0"):
        ctrl = make_mpc_wbc(robot, arg or None)
        run_episode(Simulator(spec.world, spec.disturbances), ctrl, spec)
        assert ctrl.n_walks >= 1
        events[arg] = (ctrl.reach.friction.slip_events, ctrl.reach.friction.mu)
    assert events[""] == (0, 0.6)
    assert events["walk_friction_settle_s=0"][0] >= 1 and events["walk_friction_settle_s=0"][1] < 0.2
