"""The fast paths of the whole-body controllers equal the array formulas they replace, to the bit.

The observer's update, the swing-foot, CoM and orientation tasks and the friction feed compute their 2-, 3- and
6-vector arithmetic on Python floats (numpy's per-call cost on such vectors was most of their time). Each must
give exactly what the array form gives, so that no result moves: the array forms are kept here as oracles and
run beside the fast ones, on closed-loop episodes (the observer) and on random inputs (the tasks).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from pedibench.baselines import wbc_qp, wbc_tasks
from pedibench.baselines.friction_estimate import foot_force_ratios
from pedibench.baselines.wbc_observer import BaseWrenchObserver, G
from pedibench.baselines.wbc_qp import make_wbc_qp
from pedibench.baselines.wbc_tasks import BASE_NV, CostTerm

from pedibench.core.errors import InvalidTargetError
from pedibench.core.state import is_estimate
from pedibench.fidelity.plant import make_plant
from pedibench.fidelity.profile import load_profile
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

ROBOT = load_robot("anymal_c")


class _ArrayObserver(BaseWrenchObserver):
    """The observer's update as numpy arrays, the formula the float path replaces."""

    def __init__(self, robot, cfg):
        super().__init__(robot, cfg)
        self._free_xy = np.zeros(2)

    def update(self, v, t_s, tau_applied_nm, noisy=False):
        if self._prev is not None:
            v0, t0, M, nle, Jc, contacts, J_swing, drift_swing, swing_touching = self._prev
            dt = t_s - t0
            if dt > 0:
                cfg = self.cfg
                qdd = (v - v0) / dt
                tau = np.zeros(len(v))
                tau[self.robot.pin_v_index] = tau_applied_nm
                if noisy:
                    qdd, tau = self._smooth(qdd, tau, dt)
                r = M @ qdd + nle - tau
                J = Jc if J_swing is None else np.vstack([Jc, J_swing])
                legs = list(contacts) if J_swing is None else [*contacts, self.robot.spec.swing_index]
                f = self._foot_forces(J, r, self.leg_cols[legs])
                a = min(1.0, dt / cfg.observer_tau_s)
                if J_swing is not None:
                    acc = J_swing @ qdd + drift_swing
                    g_a = G + acc[2]
                    fit = self._fit + a * (np.array([-f[-1, 2] * g_a, g_a * g_a]) - self._fit)
                    mass_kg = min(max(fit[0] / max(fit[1], 1.0), 0.0), cfg.foot_load_max_n / G)
                    free_xy = f[-1, :2] + mass_kg * acc[:2]
                    self._free_xy += a * (free_xy - self._free_xy)
                    touch = max(np.linalg.norm(free_xy), np.linalg.norm(self._free_xy)) > cfg.foot_load_contact_n
                    self.foot_force_world_n += a * (f[-1] - self.foot_force_world_n)
                    if swing_touching or touch:
                        self._touch_t_s = t_s
                    elif t_s - self._touch_t_s > cfg.foot_load_holdoff_s:
                        self._fit = fit
                        self._set_mass(mass_kg)
                    f[-1] = self.foot_load_world_n
                w = r[:BASE_NV] - J[:, :BASE_NV].T @ f.ravel()
                w[:3] = np.clip(w[:3], -cfg.observer_max_force_n, cfg.observer_max_force_n)
                w[3:] = np.clip(w[3:], -cfg.observer_max_moment_nm, cfg.observer_max_moment_nm)
                self.estimate = self.estimate + a * (w - self.estimate)
        return self.estimate


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b))


def _shadowed_episode(world: WorldConfig, target, n_steps: int, profile: str = "ideal"):
    """A ``wbc_qp`` episode whose observer is shadowed by ``_ArrayObserver`` fed the same inputs; returns the number
    of updates compared and of swing-phase updates among them, asserting at each that the two agree to the bit."""
    sim = Simulator(world)
    s = sim.reset()
    plant = make_plant(sim, load_profile(profile), 0)
    seen = s if plant is None else plant.reset(s)
    ctrl = make_wbc_qp(ROBOT)
    ctrl.reset(ROBOT, seen)
    fast = ctrl.observer
    shadow = _ArrayObserver(ROBOT, ctrl.cfg)
    counts = {"updates": 0, "swing": 0}

    def update(v, t_s, tau, noisy=False):
        out = BaseWrenchObserver.update(fast, v, t_s, tau, noisy)
        ref = shadow.update(v, t_s, tau, noisy)
        assert _same(out, ref), (t_s, out, ref)
        assert _same(fast.foot_force_world_n, shadow.foot_force_world_n)
        assert _same(fast.foot_load_world_n, shadow.foot_load_world_n)
        assert fast.foot_mass_kg == shadow.foot_mass_kg and fast._touch_t_s == shadow._touch_t_s
        assert _same(fast._fit, shadow._fit) and _same(fast._free_xy, shadow._free_xy)
        counts["updates"] += 1
        counts["swing"] += fast._prev is not None and fast._prev[6] is not None
        return out

    def remember(*args, **kw):
        BaseWrenchObserver.remember(fast, *args, **kw)
        shadow.remember(*args, **kw)

    def probe_load(dt_s):
        BaseWrenchObserver.probe_load(fast, dt_s)
        shadow.probe_load(dt_s)

    fast.update, fast.remember, fast.probe_load = update, remember, probe_load
    target = np.asarray(target, float)
    for _ in range(n_steps):
        s = sim.state()
        seen = s if plant is None else plant.observe(s)
        cmd = ctrl.compute(seen, target)
        if plant is None:
            sim.apply(cmd)
            sim.step(1)
        else:
            plant.apply(cmd)
            plant.step(1)
    assert is_estimate(seen) == (profile != "ideal")
    return counts


@pytest.mark.parametrize(
    ("payload_kg", "profile"), [(0.0, "ideal"), (2.0, "ideal"), (2.0, "realistic")], ids=["free", "load", "noisy"]
)
def test_observer_update_is_the_array_formula_to_the_bit(payload_kg, profile):
    """Through the CoM shift, the lift-off probe and the swing, with and without a load, exact and noisy inputs."""
    counts = _shadowed_episode(WorldConfig(payload_kg=payload_kg), (0.6411, -0.3421, -0.3418), 1000, profile)
    assert counts["updates"] > 800 and counts["swing"] > 300  # the swing branch was exercised


def _foot_task_arrays(J, p, drift, v, pos_ref, vel_ref, acc_ref, kp, kd, w, err_max_m=None, fade_m=None):
    e = pos_ref - p
    if err_max_m is not None or fade_m is not None:
        n = math.sqrt(e @ e)
        if err_max_m is not None and n > err_max_m:
            e *= err_max_m / n
        if fade_m is not None:
            w = w * min(1.0, (fade_m / n) ** 2) if n > 0 else w
    a_des = acc_ref + kp * e + kd * (vel_ref - J @ v)
    a_des -= drift
    H = J.T @ J
    H *= w
    g = J.T @ a_des
    g *= -w
    return H, g


def _com_task_arrays(J_xy, com_xy, vcom_xy, drift_xy, com_ref_xy, vel_ref_xy, kp, kd, w):
    a = com_ref_xy - com_xy
    a *= kp
    b = vel_ref_xy - vcom_xy
    b *= kd
    a += b
    a -= drift_xy
    H = J_xy.T @ J_xy
    H *= w
    g = J_xy.T @ a
    g *= -w
    return H, g


def _equal_term(term: CostTerm, H, g) -> bool:
    return _same(term.H, H) and _same(term.g, g)


def test_tasks_are_the_array_formulas_to_the_bit():
    rng = np.random.default_rng(7)
    nv = ROBOT.pin_model.nv
    for _ in range(2000):
        s = 10.0 ** rng.uniform(-3, 1)
        J = rng.standard_normal((3, nv))
        p, drift, ref, vel, acc = (rng.standard_normal(3) * s for _ in range(5))
        v = rng.standard_normal(nv)
        kp, kd, w = (float(x) for x in 10.0 ** rng.uniform(-1, 3, 3))
        err_max, fade = (None, None) if rng.random() < 0.3 else (float(rng.uniform(0.01, 0.2)), 0.5 * s)
        args = (J, p, drift, v, ref, vel, acc, kp, kd, w)
        term = wbc_tasks.foot_position_task("f", *args, err_max_m=err_max, fade_m=fade)
        assert _equal_term(term, *_foot_task_arrays(*(x.copy() if isinstance(x, np.ndarray) else x for x in args),
                                                   err_max_m=err_max, fade_m=fade))  # fmt: skip
        J2 = rng.standard_normal((2, nv))
        c, vc, dr, cr, vr = (rng.standard_normal(2) * s for _ in range(5))
        term = wbc_tasks.com_xy_task(J2, c, vc, dr, cr, vr, kp, kd, w)
        assert _equal_term(term, *_com_task_arrays(J2, c, vc, dr, cr, vr, kp, kd, w))
        R1, R2 = (_rotation(rng) for _ in range(2))
        om = rng.standard_normal(3) * s
        term = wbc_tasks.orientation_task(R1, R2, om, kp, kd, w)
        assert _same(term.g, (-w) * (kp * pin.log3(R1.T @ R2) - kd * om))


def _rotation(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_friction_feed_ratios_are_foot_force_ratios():
    """``wbc_qp``'s friction feed asks the same |f_t| / f_z of each foot as ``foot_force_ratios``, zero loads
    and the eps floor included."""
    rng = np.random.default_rng(3)
    ctrl = make_wbc_qp(ROBOT)
    state = Simulator(WorldConfig()).reset()
    ctrl.reset(ROBOT, state)
    legs = (0, 2, 3)
    for _ in range(500):
        f = rng.standard_normal((3, 3)) * 10.0 ** rng.uniform(-8, 3)
        f[rng.random(3) < 0.2, 2] = 0.0
        sol = type("Sol", (), {})()
        sol.contacts, sol.forces_world_n = legs, f
        sol.problem = {"Jc": rng.standard_normal((9, ROBOT.pin_model.nv))}
        ctrl._update_friction(state, rng.standard_normal(ROBOT.pin_model.nv), sol, None)
        expect = foot_force_ratios(f).tolist()
        assert [ctrl._asked_ratio[leg] for leg in legs] == expect


def test_side_of_the_hip_is_numpys_sign():
    for y in (0.3, -0.2, 0.0, -0.0, 1e-300, -1e-300):
        assert wbc_qp._side(y) == (np.sign(y) or -1.0)
    assert math.isnan(wbc_qp._side(math.nan))


def test_a_held_target_is_reused_and_a_new_one_checked():
    """``wbc_qp`` checks and converts a target once while it is held; another one is checked again."""
    ctrl = make_wbc_qp(ROBOT)
    ctrl.reset(ROBOT, Simulator(WorldConfig()).reset())
    t = np.array([0.6, -0.25, -0.25])
    a, b = ctrl._target_world(t), ctrl._target_world(t.copy())
    assert a is not b and _same(a, b) and _same(a, ctrl.frame.to_world(t))
    assert _same(ctrl._target_world([0.6, -0.25, -0.25]), a)  # a list: checked, the same point
    for bad in (np.array([np.nan, 0.0, 0.0]), np.array([0.6, -0.25]), [0.1, 0.2, "x"]):
        with pytest.raises(InvalidTargetError):
            ctrl._target_world(bad)
