"""Tests of the gait schedule, footholds and swing trajectories (``pedibench.baselines.gait``)."""

from __future__ import annotations

import numpy as np
import pytest
from pedibench.baselines.gait import Gait, GaitConfig, phase_offsets, schedule_table, swing_trajectory

NOMINAL_XY = np.array([[0.36, 0.25], [0.36, -0.25], [-0.36, 0.25], [-0.36, -0.25]])  # LF, RF, LH, RH
FEET = np.c_[NOMINAL_XY, np.zeros(4)]


def test_trot_pairs_diagonals_and_crawl_lifts_one_leg_at_a_time():
    off = phase_offsets("trot", NOMINAL_XY)
    assert off[0] == off[3] and off[1] == off[2] and abs(off[0] - off[1]) == 0.5
    crawl = phase_offsets("crawl", NOMINAL_XY)
    assert len(set(crawl.tolist())) == 4
    gait = Gait(GaitConfig(kind="crawl", period_s=2.0, duty=0.75), NOMINAL_XY)
    gait.start(0.0)
    t = np.arange(0.0, 4.0, 0.01)
    n_swing = np.array([(~gait.scheduled_stance(tk)).sum() for tk in t])
    assert n_swing.max() == 1  # a static walk: never two legs in the air


def test_swing_trajectory_ends_and_derivatives():
    p0, pf = np.array([0.0, 0.0, 0.0]), np.array([0.2, -0.05, 0.02])
    T, h = 0.2, 0.08
    a, b = swing_trajectory(p0, pf, h, 0.0, T), swing_trajectory(p0, pf, h, T - 1e-12, T)
    np.testing.assert_allclose(a.pos, p0, atol=1e-9)
    np.testing.assert_allclose(b.pos, pf, atol=1e-6)
    assert np.abs(a.vel).max() < 1e-9 and np.abs(b.vel).max() < 1e-6
    mid = swing_trajectory(p0, pf, h, T / 2, T)
    assert mid.pos[2] == pytest.approx(0.01 + h, abs=1e-9)
    # velocity and acceleration are the time derivatives of position (central differences)
    e = 1e-6
    for t in (0.03, 0.1, 0.17):
        lo, hi = swing_trajectory(p0, pf, h, t - e, T), swing_trajectory(p0, pf, h, t + e, T)
        ref = swing_trajectory(p0, pf, h, t, T)
        np.testing.assert_allclose((hi.pos - lo.pos) / (2 * e), ref.vel, atol=1e-5)
        np.testing.assert_allclose((hi.vel - lo.vel) / (2 * e), ref.acc, atol=1e-3)
    late = swing_trajectory(p0, pf, h, T + 0.1, T, late_descent_m_s=0.4)
    assert late.pos[2] == pytest.approx(pf[2] - 0.04) and late.vel[2] == -0.4


def test_modes_follow_the_clock_and_contacts_and_stop_keeps_feet_down():
    cfg = GaitConfig()
    gait = Gait(cfg, NOMINAL_XY)
    gait.start(0.0, first_leg=1)
    no_contact = np.zeros(4, bool)
    stance = gait.update(0.0, FEET, np.ones(4, bool))
    assert not stance[1] and not stance[2] and stance[0] and stance[3]  # RF's diagonal pair lifts first
    # predicted contacts: the swinging pair lands when its swing time is over
    table = gait.contact_table(0.0, 0.02, 20)
    land = int(np.ceil(cfg.swing_s / 0.02))
    assert not table[1:land, 1].any() and table[land, 1]
    # early touchdown (after half the swing) ends the swing at once
    t = 0.6 * cfg.swing_s
    stance = gait.update(t, FEET, np.array([True, True, False, True]))
    assert stance[1] and not stance[2] and gait.n_early == 1
    # late touchdown: a foot that never touches is released after late_max_s
    stance = gait.update(cfg.swing_s + 0.5 * cfg.late_max_s, FEET, no_contact)
    assert not stance[2]
    stance = gait.update(cfg.swing_s + cfg.late_max_s + 1e-3, FEET, no_contact)
    assert stance[2]
    t_stop = cfg.swing_s + cfg.late_max_s + 1e-3
    gait.stop()  # a swing under way finishes (on contact), no new one starts
    for tk in np.arange(t_stop, 3.0, 0.0025):
        stance = gait.update(tk, FEET, np.ones(4, bool))
        if tk > t_stop + cfg.swing_s:
            assert stance.all()
    assert gait.all_down


def test_lift_off_waits_until_the_other_pair_has_landed():
    cfg = GaitConfig()
    gait = Gait(cfg, NOMINAL_XY)
    gait.start(0.0, first_leg=1)
    gait.update(0.0, FEET, np.ones(4, bool))  # RF + LH lift
    air = np.array([True, False, False, True])  # RF, LH never touch down (late)
    t = 0.0
    while t < cfg.swing_s + 0.5 * cfg.late_max_s:
        t += 0.0025
        stance = gait.update(t, FEET, air)
        assert stance[0] and stance[3]  # LF + RH stay down although their clock says swing
    assert gait.pending[0] and gait.pending[3]


def test_raibert_footholds_step_ahead_with_the_commanded_velocity():
    cfg = GaitConfig()
    gait = Gait(cfg, NOMINAL_XY)
    gait.start(0.0)
    gait.update(0.0, FEET, np.ones(4, bool))
    v = np.array([0.4, 0.0])
    gait.plan_footholds(0.0, np.zeros(2), 0.0, v, v, 0.0)
    for i in np.flatnonzero(gait.swinging):
        expect = NOMINAL_XY[i] + v * cfg.swing_s + 0.5 * cfg.stance_s * v
        np.testing.assert_allclose(gait.foothold[i, :2], expect, atol=1e-9)
        assert gait.foothold[i, 2] == FEET[i, 2]
    # a velocity error moves the foothold by the feedback gain, limited to max_step_m
    gait.plan_footholds(0.0, np.zeros(2), 0.0, np.array([5.0, 0.0]), v, 0.0)
    for i in np.flatnonzero(gait.swinging):
        nominal = NOMINAL_XY[i] + v * cfg.swing_s
        assert np.linalg.norm(gait.foothold[i, :2] - nominal) == pytest.approx(cfg.max_step_m)


def test_schedule_tables_and_the_lifted_leg():
    # four-legged kinds: every leg stands for the duty; three-legged kinds: the lifted leg never stands
    trot = schedule_table(GaitConfig(), NOMINAL_XY)
    np.testing.assert_array_equal(trot[:, 1], 0.6)
    np.testing.assert_array_equal(trot[:, 0], phase_offsets("trot", NOMINAL_XY))
    hop = schedule_table(GaitConfig(kind="hop3", period_s=0.35, duty=0.7), NOMINAL_XY, lifted_leg=1)
    assert hop[1, 1] == 0.0 and np.all(hop[[0, 2, 3], 1] == 0.7) and np.all(hop[[0, 2, 3], 0] == 0.0)
    gait = Gait(GaitConfig(kind="hop3", period_s=0.35, duty=0.7), NOMINAL_XY, lifted_leg=1)
    gait.start(0.0)
    stance = gait.update(0.0, FEET, np.ones(4, bool))
    assert not stance[1] and not gait.swinging[1]  # lifted: no contact for the QP, no gait swing
    assert not stance[[0, 2, 3]].any()  # the three lift off together (the hop's flight)
    with pytest.raises(ValueError, match="walk3"):
        GaitConfig(kind="gallop")
