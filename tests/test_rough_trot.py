"""Tests of the four-legged walk on rough ground: where its blind swings aim (``rough_touchdown_drop_m``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pedibench.baselines.mpc_wbc import make_mpc_wbc
from pedibench.baselines.mpc_wbc_config import MpcWbcConfig, for_robot, parse_arg

from pedibench.core.errors import PedibenchError
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig, scaled_terrain

ROBOT = load_robot("anymal_c")
FAR_TARGET = np.array([1.6, -0.4, -0.1])  # step_response's far target: a trot of about 1 m


def _trot(arg: str, terrain_seed: int | None, duration_s: float, on_step=None):
    """``mpc_wbc:<arg>`` toward FAR_TARGET (control frame = world at the start) for ``duration_s``."""
    world = WorldConfig() if terrain_seed is None else WorldConfig(terrain=scaled_terrain("rough", terrain_seed, 1.0))
    world = dataclasses.replace(world, friction=0.8)
    sim = Simulator(world)
    ctrl = make_mpc_wbc(ROBOT, arg)
    state = sim.reset()
    ctrl.reset(ROBOT, state)
    target = state.base_pos_world + FAR_TARGET
    for _ in range(int(round(duration_s / sim.cfg.physics_dt_s))):
        state = sim.state()
        cmd = ctrl.compute(state, target)
        if on_step is not None:
            on_step(ctrl, state)
        sim.apply(cmd)
        sim.step(1)
        assert not sim.fallen(), f"fell at t = {state.time_s:.2f} s"
    return ctrl


def test_the_drop_applies_only_once_the_stance_heights_spread():
    ctrl = make_mpc_wbc(ROBOT, "rough_touchdown_drop_m=0.04")
    sim = Simulator(WorldConfig())
    state = sim.reset()
    ctrl.reset(ROBOT, state)
    loco = ctrl.loco
    loco.gait = ctrl.gait4
    spread = ctrl.cfg.rough_spread_m
    loco.ground_z = np.array([0.0, 0.0, 0.0, spread - 1e-4])  # level within rough_spread_m: flat
    assert loco._touchdown_drop_m() == 0.0
    loco.ground_z = np.array([0.0, 0.0, 0.0, spread + 1e-4])
    assert loco._touchdown_drop_m() == pytest.approx(0.04, abs=1e-15)
    # a lifted leg's stale height does not count (the three-legged gait)
    loco.gait = ctrl.gait3
    swing = ROBOT.spec.swing_index
    loco.ground_z = np.zeros(4)
    loco.ground_z[swing] = 0.2
    assert loco._touchdown_drop_m() == 0.0


def test_the_drop_is_a_length_scaled_validated_setting():
    assert MpcWbcConfig().rough_touchdown_drop_m > 0.0  # on by default
    go2 = load_robot("go2")
    cfg = for_robot(MpcWbcConfig(), go2)
    assert cfg.rough_touchdown_drop_m == pytest.approx(
        MpcWbcConfig().rough_touchdown_drop_m * go2.spec.length_scale, rel=1e-12
    )
    with pytest.raises(PedibenchError, match="rough_touchdown_drop_m"):
        parse_arg("rough_touchdown_drop_m=-0.01")


def test_on_rough_ground_the_swings_aim_below_the_stance_feet():
    # while trotting on the paper's terrain, every swing's foothold lies rough_touchdown_drop_m below the
    # mean height where the feet last stood (blind: no height map), and the trot stays up
    drop = MpcWbcConfig().rough_touchdown_drop_m
    seen = []

    def check(ctrl, state):
        loco = ctrl.loco
        if ctrl.mode != "walk" or not loco.gait.swinging.any():
            return
        spread = float(np.ptp(loco.ground_z))
        expect = loco._ground_mean() - (drop if spread > ctrl.cfg.rough_spread_m else 0.0)
        for i in np.flatnonzero(loco.gait.swinging):
            seen.append((spread > ctrl.cfg.rough_spread_m, loco.gait.foothold[i, 2] - expect))

    _trot("", 1, 4.0, check)
    rough = [err for is_rough, err in seen if is_rough]
    assert len(rough) > 200  # the walk swings on rough ground for at least 0.5 s of leg-swings
    assert max(abs(e) for e in rough) < 1e-12


def test_flat_ground_swings_are_unchanged_by_the_drop():
    # flat ground never spreads the stance heights: the trot is the same with and without the setting
    a = _trot("rough_touchdown_drop_m=0.0", None, 2.5)
    b = _trot("", None, 2.5)  # the default drop
    assert a.n_walks == b.n_walks == 1
    np.testing.assert_allclose(a.gait4.foothold, b.gait4.foothold, rtol=0, atol=0)
    np.testing.assert_allclose(a.loco.last_tau, b.loco.last_tau, rtol=0, atol=0)


def test_aiming_low_shortens_the_late_touchdowns_on_rough_ground():
    # blind footholds at the stance height: over a lower cell the foot descends late (at late_descent_m_s)
    # while its diagonal holds the trunk alone. Aimed below, fewer swings end late on the same walk
    drop = MpcWbcConfig().rough_touchdown_drop_m
    late = {d: _trot(f"rough_touchdown_drop_m={d}", 1, 4.0).gait4.n_late for d in (0.0, drop)}
    assert late[0.0] >= 8  # the blind footholds do end late here (11 measured)
    assert late[drop] <= 0.6 * late[0.0]  # 5 measured
