"""The brace (baselines/brace.py): where the CoM must be for the stance feet to carry a push at the foot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pedibench.baselines.brace import BraceConfig, CoMBrace, brace_com, support_halfplanes

from pedibench.core.errors import PedibenchError

W = 500.0  # N
# an equilateral stance (circumradius 0.4 m) on the ground, centred on the origin
TRI = np.array([[0.4, 0.0, 0.0], [-0.2, 0.4 * math.sin(math.pi / 3), 0.0], [-0.2, -0.4 * math.sin(math.pi / 3), 0.0]])
# ANYmal C's stance feet and pushed foot in the slippery experiment (world, m) after the CoM shift
ANYMAL_FEET = np.array([[0.351, 0.247, 0.011], [-0.323, 0.237, 0.007], [-0.317, -0.260, 0.006]])
ANYMAL_FOOT = np.array([0.574, -0.249, 0.263])
ANYMAL_W = 52.135 * 9.81
INCENTER = np.array([-0.154, 0.073])


def _check_statics(feet, c_xy, p_f, f_push, weight, mu, forces, sides=8, tol=1e-6):
    """The forces balance the push and the weight at c, and lie in the polygon inscribed in mu."""
    c = np.array([c_xy[0], c_xy[1], 0.0])
    g = np.array([0.0, 0.0, -weight])
    np.testing.assert_allclose(forces.sum(0) + f_push + g, 0.0, atol=tol)
    moment = sum(np.cross(p, f) for p, f in zip(feet, forces, strict=True)) + np.cross(p_f, f_push) + np.cross(c, g)
    np.testing.assert_allclose(moment, 0.0, atol=tol)
    ang = np.arange(sides) * 2 * math.pi / sides
    reach = (np.cos(ang)[:, None] * forces[:, 0] + np.sin(ang)[:, None] * forces[:, 1]).max(0)
    assert np.all(reach <= mu * math.cos(math.pi / sides) * forces[:, 2] + tol)
    assert np.all(np.hypot(forces[:, 0], forces[:, 1]) <= mu * forces[:, 2] + tol)


def test_a_push_through_the_centre_at_the_ground_needs_all_the_friction_and_no_shift():
    # no moment about the vertical: the stance carries mu cos(pi/8) W along +x (every foot at the octagon's edge)
    cfg = BraceConfig(safety=1.0, margin_m=0.02, f_min_n=0.0)
    cap = mu_in = 0.1 * math.cos(math.pi / 8) * W
    b = brace_com(TRI, np.zeros(2), np.zeros(3), np.array([1.0, 0.0, 0.0]), W, 0.1, cfg)
    assert b.holds and b.capacity == 1.0
    np.testing.assert_allclose(b.com_xy, 0.0, atol=1e-9)  # a small push: the CoM stays where it is
    b = brace_com(TRI, np.zeros(2), np.zeros(3), np.array([2 * cap, 0.0, 0.0]), W, 0.1, cfg)
    assert not b.holds and b.capacity == pytest.approx(0.5, rel=1e-6)  # twice what friction allows: half
    np.testing.assert_allclose(b.forces_world_n[:, 0].sum(), -mu_in, rtol=1e-6)
    _check_statics(TRI, b.com_xy, np.zeros(3), b.capacity * np.array([2 * cap, 0, 0]), W, 0.1, b.forces_world_n)


def test_the_slippery_sideways_push_needs_the_front_foot_loaded():
    # The slippery experiment's geometry: 20 N sideways (+y) at the foot 0.7 m ahead of the CoM on mu 0.078
    # (the estimate on a 0.1 floor): not carried with the CoM at the incenter, carried with it forward.
    push = np.array([0.0, 20.0, 0.0])
    strict = BraceConfig(safety=1.0, margin_m=0.05)
    at_incenter = brace_com(ANYMAL_FEET, INCENTER, ANYMAL_FOOT, push, ANYMAL_W, 0.078, BraceConfig(margin_m=0.16))
    assert at_incenter.capacity < 0.8  # the only CoM 0.16 m inside is ~the incenter: 15 N of the 20 N
    b = brace_com(ANYMAL_FEET, INCENTER, ANYMAL_FOOT, push, ANYMAL_W, 0.078, strict)
    assert b.holds
    assert b.com_xy[0] > INCENTER[0] + 0.1  # forward, toward the front stance foot (LF)
    lf = int(np.argmax(ANYMAL_FEET[:, 0]))
    assert b.forces_world_n[lf, 2] == pytest.approx(b.forces_world_n[:, 2].max())
    _check_statics(ANYMAL_FEET, b.com_xy, ANYMAL_FOOT, push, ANYMAL_W, 0.078, b.forces_world_n)
    normals, offsets = support_halfplanes(ANYMAL_FEET[:, :2])
    assert np.all(normals @ b.com_xy <= offsets - 0.05 + 1e-9)
    # the nearest such CoM: a little less shift does not carry it
    back = INCENTER + 0.9 * (b.com_xy - INCENTER)
    fixed = brace_com(ANYMAL_FEET, back, ANYMAL_FOOT, push, ANYMAL_W, 0.078, BraceConfig(safety=1.0, margin_m=0.05))
    assert np.linalg.norm(fixed.com_xy - back) > 1e-4


def test_thirty_newton_sideways_is_beyond_a_three_leg_stance_on_the_estimated_friction():
    # 30 N +y on mu 0.078: no CoM 3 cm inside the triangle carries it (the most: 0.81 of it, 24 N)
    b = brace_com(ANYMAL_FEET, INCENTER, ANYMAL_FOOT, np.array([0.0, 30.0, 0.0]), ANYMAL_W, 0.078,
                  BraceConfig(safety=1.0, margin_m=0.03))  # fmt: skip
    assert not b.holds and 0.75 < b.capacity < 0.85
    _check_statics(ANYMAL_FEET, b.com_xy, ANYMAL_FOOT, b.capacity * np.array([0, 30.0, 0]), ANYMAL_W, 0.078,
                   b.forces_world_n)  # fmt: skip
    # on the floor's own 0.1 it is just carried, with the CoM next to the front foot
    b = brace_com(ANYMAL_FEET, INCENTER, ANYMAL_FOOT, np.array([0.0, 30.0, 0.0]), ANYMAL_W, 0.1,
                  BraceConfig(safety=1.0, margin_m=0.03))  # fmt: skip
    assert b.holds and b.com_xy[0] > 0.1


def test_support_halfplanes_and_checks():
    n, d = support_halfplanes(TRI[:, :2])
    assert n.shape == (3, 2)
    assert np.all(n @ np.zeros(2) < d)  # the centre is inside
    np.testing.assert_allclose(d, 0.2, atol=1e-12)  # inradius of an equilateral triangle = circumradius / 2
    with pytest.raises(PedibenchError):
        support_halfplanes(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))
    for bad in (dict(safety=0.9), dict(margin_m=-0.1), dict(sides=2), dict(speed_max_m_s=0.0)):
        with pytest.raises(PedibenchError):
            BraceConfig(**bad)
    with pytest.raises(PedibenchError):
        brace_com(TRI, np.zeros(2), np.zeros(3), np.zeros(3), W, 0.0)


def test_com_brace_moves_the_reference_at_limited_speed_and_returns_exactly_to_zero():
    cfg = BraceConfig(safety=1.0, margin_m=0.05, speed_max_m_s=0.2)
    br = CoMBrace(cfg)
    push = np.array([0.0, 20.0, 0.0])
    dt, t = 0.0025, 0.0
    want = brace_com(ANYMAL_FEET, INCENTER, ANYMAL_FOOT, push, ANYMAL_W, 0.078, cfg).com_xy - INCENTER
    prev = np.zeros(2)
    for _ in range(int(3.0 / dt)):
        t += dt
        off, vel = br.update(t, dt, ANYMAL_FEET, INCENTER, ANYMAL_FOOT, push, ANYMAL_W, 0.078)
        assert np.linalg.norm(vel) <= 0.2 + 1e-12
        assert np.linalg.norm(off - prev) <= 0.2 * dt + 1e-12
        prev = off.copy()
    np.testing.assert_allclose(off, want, atol=2e-3)
    assert br.plans == pytest.approx(3.0 / cfg.replan_s, abs=1)
    for _ in range(int(4.0 / dt)):  # the push ends: back to exactly zero
        t += dt
        off, vel = br.update(t, dt, ANYMAL_FEET, INCENTER, ANYMAL_FOOT, None, ANYMAL_W, 0.078)
    assert not off.any() and not vel.any()
    # ample friction: the plan is the nominal CoM, and the shift is exactly zero throughout
    br = CoMBrace(cfg)
    for _ in range(100):
        t += dt
        off, vel = br.update(t, dt, ANYMAL_FEET, INCENTER, ANYMAL_FOOT, push, ANYMAL_W, 0.6)
        assert not off.any() and not vel.any()
    assert br.last is not None and br.last.holds


def test_the_rest_shortcut_changes_nothing():
    """``at_rest`` (all zero: ``update`` returns at once) gives what the full update gives, step for step, through
    pushes that come and go; it is set only while the shift is exactly zero."""
    cfg = BraceConfig(safety=1.0, margin_m=0.05, speed_max_m_s=0.2)
    fast, full = CoMBrace(cfg), CoMBrace(cfg)
    push = np.array([0.0, 20.0, 0.0])
    dt, n_rest = 0.0025, 0
    for i in range(int(6.0 / dt)):
        t = (i + 1) * dt
        f = push if 0.5 <= t < 1.5 or 3.0 <= t < 3.3 else None  # two pushes, the second too short to settle
        full.at_rest = False  # the full update every step
        a = fast.update(t, dt, ANYMAL_FEET, INCENTER, ANYMAL_FOOT, f, ANYMAL_W, 0.078)
        b = full.update(t, dt, ANYMAL_FEET, INCENTER, ANYMAL_FOOT, f, ANYMAL_W, 0.078)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        if fast.at_rest:
            n_rest += 1
            assert not a[0].any() and not a[1].any()
    assert fast.plans == full.plans > 0
    assert 0 < n_rest < int(6.0 / dt)


def test_stance_feet_on_one_line_plan_no_shift_instead_of_raising():
    line = np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.0], [-0.3, 0.0, 0.0]])
    for feet in (line, np.zeros((3, 3))):  # collinear, coincident
        br = CoMBrace(BraceConfig())
        for k in range(10):
            off, vel = br.update(0.01 * k, 0.01, feet, np.zeros(2), ANYMAL_FOOT, np.array([0.0, 30.0, 0.0]), W, 0.1)
            assert not off.any() and not vel.any()
        assert br.last is None
    # a shift under way returns to zero when the support degenerates
    br = CoMBrace(BraceConfig(safety=1.0))
    push = np.array([0.0, 20.0, 0.0])
    for k in range(200):
        br.update(0.0025 * k, 0.0025, ANYMAL_FEET, INCENTER, ANYMAL_FOOT, push, ANYMAL_W, 0.078)
    assert np.linalg.norm(br.offset_xy) > 1e-3
    for k in range(200, 2000):
        off, vel = br.update(0.0025 * k, 0.0025, line, INCENTER, ANYMAL_FOOT, push, ANYMAL_W, 0.078)
    assert not off.any() and not vel.any()


def test_a_zero_push_is_the_weight_alone():
    carried = brace_com(ANYMAL_FEET, INCENTER, ANYMAL_FOOT, np.zeros(3), ANYMAL_W, 0.6)
    assert carried.holds and carried.capacity == BraceConfig().safety
    np.testing.assert_allclose(carried.com_xy, INCENTER, atol=1e-9)
    # a support too small for the margin carries not even the weight: capacity 0, the nominal CoM
    tiny = ANYMAL_FEET * 0.01
    none = brace_com(tiny, np.zeros(2), ANYMAL_FOOT, np.zeros(3), ANYMAL_W, 0.6)
    assert none.capacity == 0.0 and not none.com_xy.any()
