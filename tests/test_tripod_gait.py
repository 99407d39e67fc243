"""Tests of walking on three legs: the schedules, the lifted foot's reference, the mode rule, and a walk."""

from __future__ import annotations

import numpy as np
import pytest
from pedibench.baselines.gait import Gait, GaitConfig, schedule_table
from pedibench.baselines.mpc_wbc import THREE_LEG_MODES, make_mpc_wbc
from pedibench.baselines.tripod import (
    FootFilterConfig,
    FootReference,
    three_leg_footprint,
    walk_on_three_legs,
    walk_on_three_legs_after_weighing,
    weigh_first,
)

from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.core.frames import yaw_rotation
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

ROBOT = load_robot("anymal_c")


def _nominal_xy(robot):
    q0 = robot.nominal_pin_q()
    return robot.foot_positions(q0)[:, :2] - q0[:2]


@pytest.mark.parametrize("robot_name", ["anymal_c", "go2"])
@pytest.mark.parametrize("kind", ["walk3", "hop3"])
def test_three_leg_schedules_never_put_the_lifted_foot_in_stance(robot_name, kind):
    robot = ROBOT if robot_name == "anymal_c" else load_robot(robot_name)
    spec = robot.spec
    lifted = spec.swing_index  # the spec's pedipulating leg, not a hard-coded index
    cfg = make_mpc_wbc(robot, f"gait={kind}").cfg.gait3
    xy = _nominal_xy(robot)
    table = schedule_table(cfg, xy, lifted)
    assert table[lifted, 1] == 0.0 and np.all(table[list(spec.stance_indices), 1] == cfg.duty)
    gait = Gait(cfg, xy, lifted_leg=lifted)
    gait.start(0.0, first_leg=lifted)  # asking the lifted leg to go first starts the schedule's first leg
    feet = np.c_[xy, np.zeros(spec.n_legs)]
    touching = np.ones(spec.n_legs, bool)  # even a lifted foot reported in contact stays out of the stance
    n_up_max, lifts = 0, set()
    for t in np.arange(0.0, 3 * cfg.period_s, 0.0025):
        assert not gait.scheduled_stance(t)[lifted]
        stance = gait.update(t, feet, touching & ~gait.swinging)
        assert not stance[lifted] and not gait.swinging[lifted]
        table_k = gait.contact_table(t, 0.04, 11)
        assert not table_k[:, lifted].any()
        n_up_max = max(n_up_max, int(gait.swinging.sum()))
        lifts |= set(np.flatnonzero(gait.swinging).tolist())
    assert lifts == set(spec.stance_indices)  # every stance leg steps
    if kind == "walk3":
        assert n_up_max == 1  # one leg at a time: a line of support during each swing
    else:
        assert n_up_max == 3  # the three in phase: a flight


def test_walk3_orders_the_legs_around_the_body_a_third_of_a_period_apart():
    xy = _nominal_xy(ROBOT)
    cfg = GaitConfig(kind="walk3", period_s=0.9, duty=1 - 0.2 / 0.9)
    off = schedule_table(cfg, xy, ROBOT.spec.swing_index)[:, 0]
    stance = list(ROBOT.spec.stance_indices)
    assert sorted(np.round(off[stance] * 3).astype(int).tolist()) == [0, 1, 2]
    with pytest.raises(ValueError, match="lifted leg"):
        schedule_table(cfg, xy, None)


def test_three_leg_footprint_puts_the_triangle_incentre_under_the_com():
    import pinocchio as pin
    from pedibench.baselines.support_geometry import incenter

    ctrl = make_mpc_wbc(ROBOT)
    feet = three_leg_footprint(ctrl.nominal_feet_xy, ctrl.reach_shift_xy)
    q0 = ROBOT.nominal_pin_q()
    com_xy = pin.centerOfMass(ROBOT.pin_model, ROBOT.pin_model.createData(), q0)[:2] - q0[:2]
    stance = list(ROBOT.spec.stance_indices)
    np.testing.assert_allclose(incenter(feet[stance]), com_xy, atol=1e-9)
    # on four legs the nominal triangle's incentre is 0.1 m or more from the CoM (wbc_qp shifts that far)
    assert np.linalg.norm(incenter(ctrl.nominal_feet_xy[stance]) - com_xy) > 0.1


def test_foot_reference_is_limited_and_settles_on_its_goal():
    cfg = FootFilterConfig(omega_rad_s=6.0, v_max_m_s=0.5, a_max_m_s2=4.0)
    ref = FootReference(cfg)
    ref.reset(np.zeros(3))
    goal = np.array([2.0, 0.0, 0.0])  # a jump of 2 m
    dt, v_prev = 0.0025, np.zeros(3)
    for _ in range(int(8.0 / dt)):
        r = ref.update(goal, dt)
        assert np.linalg.norm(r.vel) <= cfg.v_max_m_s + 1e-9
        assert np.linalg.norm(r.vel - v_prev) / dt <= cfg.a_max_m_s2 + 1e-6
        v_prev = r.vel
    np.testing.assert_allclose(r.pos, goal, atol=1e-3)
    with pytest.raises(ValueError):
        FootFilterConfig(v_max_m_s=0.0)


def test_the_mode_rule():
    # a walk is needed: three legs when the foot is up or loaded ("auto"); a standing start only with "always"
    assert walk_on_three_legs("auto", foot_up=True, carrying=False, standing_start=False)
    assert walk_on_three_legs("auto", foot_up=False, carrying=True, standing_start=False)
    assert not walk_on_three_legs("auto", foot_up=False, carrying=False, standing_start=True)
    assert walk_on_three_legs("always", foot_up=False, carrying=False, standing_start=True)
    assert not walk_on_three_legs("off", foot_up=True, carrying=True, standing_start=False)
    with pytest.raises(ValueError):
        walk_on_three_legs("sometimes", True, False, False)


def test_a_far_target_during_a_reach_start_waits_for_the_weight():
    # "auto": a reach under way whose foot is not up yet is weighed first (not from a standing start, not
    # once the foot is up, not on rough ground, not with "always"/"off")
    assert weigh_first("auto", reach_begun=True, foot_up=False)
    assert not weigh_first("auto", reach_begun=False, foot_up=False)
    assert not weigh_first("auto", reach_begun=True, foot_up=True)
    assert not weigh_first("auto", reach_begun=True, foot_up=False, rough=True)
    assert not weigh_first("always", reach_begun=True, foot_up=False)
    assert not weigh_first("off", reach_begun=True, foot_up=False)
    with pytest.raises(UnknownNameError, match="three_legs policy 'sometimes'"):
        weigh_first("sometimes", True, False)
    # weighed: three legs with a load or for a moving target, four for a still target without a load
    assert walk_on_three_legs_after_weighing(carrying=True, target_moving=False)
    assert walk_on_three_legs_after_weighing(carrying=False, target_moving=True)
    assert not walk_on_three_legs_after_weighing(carrying=False, target_moving=False)


@pytest.mark.parametrize("load_kg", [0.0, 2.0])
def test_a_far_target_while_the_reach_starts_is_walked_after_weighing_the_foot(load_kg):
    # the target jumps far (step_response's far target) while wbc_qp's reach is starting, before its swing:
    # the foot rises, is weighed, then a 2 kg load at the foot walks on three legs (hop3) without touching
    # down, and an empty foot is put down to trot (as from a standing start)
    from pedibench.sim.world import ForceDisturbance

    load = (ForceDisturbance(ROBOT.spec.swing_leg, (0.0, 0.0, -9.81 * load_kg)),) if load_kg else ()
    sim = Simulator(WorldConfig(), load)
    ctrl = make_mpc_wbc(ROBOT)
    state = sim.reset()
    ctrl.reset(ROBOT, state)
    swing = ROBOT.spec.swing_index
    modes, rf_contact = [], []
    for _ in range(int(round(3.0 / sim.cfg.physics_dt_s))):
        state = sim.state()
        target = np.array([0.6, -0.25, -0.25]) if state.time_s < 0.8 else np.array([1.6, -0.4, -0.1])
        cmd = ctrl.compute(state, target)
        modes.append(cmd.info["mode"])
        rf_contact.append(bool(state.foot_contact[swing]))
        sim.apply(cmd)
        sim.step(1)
        assert not sim.fallen(), f"fell at t = {state.time_s:.2f} s"
    assert ctrl.n_weighed == 1
    i_walk = next(i for i, m in enumerate(modes) if m != "reach")
    assert i_walk * sim.cfg.physics_dt_s > 0.8 + ctrl.cfg.weigh_s  # the decision waited for the weight
    assert not any(rf_contact[i_walk - 10 : i_walk])  # the foot was up while it was weighed
    if load_kg:
        assert modes[i_walk] == "walk3" and ctrl.gait.cfg.kind == "hop3"
        assert ctrl.carried_kg > 1.0  # the fitted load (2 kg at the foot)
        assert not any(rf_contact[i_walk:])
    else:
        assert modes[i_walk] == "walk" and ctrl.carried_kg < 0.5
        assert any(rf_contact[i_walk:])  # put down: RF is a swing foot of the trot


def _run(ctrl, target, duration_s, robot=ROBOT):
    sim = Simulator(WorldConfig(robot=robot.spec.name))
    state = sim.reset()
    ctrl.reset(robot, state)
    states, modes = [], []
    for _ in range(int(round(duration_s / sim.cfg.physics_dt_s))):
        state = sim.state()
        cmd = ctrl.compute(state, target(state.time_s) if callable(target) else target)
        states.append(state)
        modes.append(cmd.info["mode"])
        sim.apply(cmd)
        sim.step(1)
        assert not sim.fallen(), f"fell at t = {state.time_s:.2f} s"
    return states, modes


def test_a_moving_target_with_the_foot_up_walks_on_three_legs():
    # the target starts within reach (wbc_qp lifts RF to it), then runs ahead at 0.3 m/s: the default
    # rule walks on three legs, RF never touching down, instead of putting the foot down to trot
    close = np.array([0.6, -0.25, -0.25])

    def target(t):
        return close + np.array([0.3 * max(0.0, t - 2.0), 0.0, 0.0])

    ctrl = make_mpc_wbc(ROBOT)
    states, modes = _run(ctrl, target, 3.6)
    assert "walk" not in modes and modes[-1] == "walk3" and ctrl.n_walks3 == 1
    swing = ROBOT.spec.swing_index
    i_walk = modes.index("walk3")
    assert not any(s.foot_contact[swing] for s in states[i_walk:])
    # the same target with gait=trot puts the foot down and trots (today's behaviour)
    trot = make_mpc_wbc(ROBOT, "gait=trot")
    _, modes_trot = _run(trot, target, 3.6)
    assert "walk" in modes_trot and not set(modes_trot) & set(THREE_LEG_MODES)


@pytest.mark.parametrize("robot_name", ["anymal_c", "go2"])
def test_a_three_legged_walk_keeps_the_foot_up_and_the_base_upright(robot_name):
    # gait=walk3 from a standing start with a far target: wbc_qp lifts RF, then the robot walks on
    # LF, LH, RH with RF held toward the target, never touching the ground, the base upright
    robot = ROBOT if robot_name == "anymal_c" else load_robot(robot_name)
    L = robot.spec.length_scale
    ctrl = make_mpc_wbc(robot, "gait=walk3")
    states, modes = _run(ctrl, np.array([1.6, -0.35, -0.2]) * L, 4.5, robot=robot)
    i_walk = modes.index("walk3")
    walk = states[i_walk:]
    assert len(walk) * 0.0025 > 2.0 and ctrl.n_walks == ctrl.n_walks3 == 1
    swing = robot.spec.swing_index
    ground = walk[0].foot_pos_world[list(robot.spec.stance_indices), 2].mean()
    assert not any(s.foot_contact[swing] for s in walk)
    assert min(s.foot_pos_world[swing, 2] for s in walk) - ground > 0.03 * L
    tilt = [np.degrees(np.arccos(np.clip(s.rotation_base_to_world[2, 2], -1, 1))) for s in walk]
    assert max(tilt) < 12.0  # 8-9 deg measured (ANYmal C, walk3 and hop3)
    heading = yaw_rotation(ctrl.walk.goal_yaw)[:2, 0]
    assert (walk[-1].base_pos_world[:2] - walk[0].base_pos_world[:2]) @ heading > 0.4 * L
    # the stance legs stepped: each left the ground at least once
    for i in robot.spec.stance_indices:
        assert not all(s.foot_contact[i] for s in walk)
    assert ctrl.n_mpc_failures == 0


def test_rough_ground_walks_on_four_by_default():
    # "auto" keeps the foot up only where the stance feet stand level (within rough_spread_m)
    assert not walk_on_three_legs("auto", foot_up=True, carrying=True, standing_start=False, rough=True)
    assert walk_on_three_legs("always", foot_up=True, carrying=False, standing_start=False, rough=True)


def test_rough_ground_is_told_from_the_feet_that_touch():
    # the paper's terrain (rough_s1): after the landing the feet stand at heights more than rough_spread_m
    # apart, and the flag stays; on flat ground it never rises
    from pedibench.sim.world import scaled_terrain

    for terrain, expect in ((None, False), (scaled_terrain("rough", 1, 1.0), True)):
        world = WorldConfig() if terrain is None else WorldConfig(terrain=terrain, friction=0.8)
        sim = Simulator(world)
        ctrl = make_mpc_wbc(ROBOT)
        state = sim.reset()
        ctrl.reset(ROBOT, state)
        for _ in range(200):
            state = sim.state()
            sim.apply(ctrl.compute(state, np.array([0.6, -0.25, -0.25])))
            sim.step(1)
        assert ctrl.rough_seen == expect


def test_a_walk_with_a_load_at_the_foot_hops():
    # with a load (>= lift_first_min_load_kg, as wbc_qp's observer fitted it) the three-legged schedule
    # is gait3_load (hop3: no two-foot phases to hold the load through), without one gait3 (walk3)
    for kg, kind in ((0.0, "walk3"), (2.0, "hop3")):
        ctrl = make_mpc_wbc(ROBOT)
        state = Simulator(WorldConfig()).reset()
        ctrl.reset(ROBOT, state)
        ctrl.carried_kg = kg
        ctrl._enter_walk3(state)
        assert ctrl.mode == "walk3" and ctrl.gait.cfg.kind == kind and ctrl.gait.lifted[ROBOT.spec.swing_index]
    # a named three-legged gait is walked with or without a load
    assert make_mpc_wbc(ROBOT, "gait=walk3").cfg.gait3_load.kind == "walk3"


def test_target_velocity_follows_a_ramp_and_ignores_a_jump():
    # a scripted target that jumps (fridge_pull's move to the handle) is no motion: a lead from it started a
    # walk that lost the handle; a target ramping at 0.3 m/s is estimated at 0.3 m/s
    ctrl = make_mpc_wbc(ROBOT)
    ctrl.reset(ROBOT, Simulator(WorldConfig()).reset())
    dt, p = 0.0025, np.zeros(3)
    for _ in range(400):
        ctrl._track_target_velocity(p, dt)
    ctrl._track_target_velocity(p + np.array([0.47, 0.05, 0.2]), dt)  # the jump
    assert np.linalg.norm(ctrl.target_vel) < 1e-9
    p = p + np.array([0.47, 0.05, 0.2])
    for _ in range(800):  # 2 s of a 0.3 m/s ramp: ten filter time constants
        p = p + np.array([0.3 * dt, 0.0, 0.0])
        ctrl._track_target_velocity(p, dt)
    np.testing.assert_allclose(ctrl.target_vel, [0.3, 0.0, 0.0], atol=1e-3)


def test_holding_on_three_feet_puts_the_com_reference_at_the_triangle_incentre():
    # hold3: the MPC's CoM reference heads for the stance triangle's incentre (at most com_lead_max_m ahead
    # of the CoM), not where the walk left the CoM
    import pinocchio as pin
    from pedibench.baselines.support_geometry import incenter

    ctrl = make_mpc_wbc(ROBOT)
    state = Simulator(WorldConfig()).reset()
    ctrl.reset(ROBOT, state)
    ctrl.compute(state, np.array([0.6, -0.25, -0.25]))  # sets the target and the step
    ctrl._enter_walk3(state)
    ctrl.gait.stop()
    ctrl._enter("hold3", state.time_s)
    ctrl._locomotion_step(state)
    q = ROBOT.pin_q(state.base_pos_world, state.base_quat_wxyz, state.joint_pos_rad)
    com = pin.centerOfMass(ROBOT.pin_model, ROBOT.pin_model.createData(), q)[:2]
    centre = incenter(state.foot_pos_world[list(ROBOT.spec.stance_indices), :2])
    step = ctrl.loco.com_des_xy - com
    assert np.linalg.norm(step) == pytest.approx(ctrl.cfg.com_lead_max_m, abs=1e-9)  # the centre is farther
    np.testing.assert_allclose(step / np.linalg.norm(step), (centre - com) / np.linalg.norm(centre - com), atol=1e-9)


def test_level_leg_reach_keeps_reachable_goals_and_turns_others_to_the_abduction_limit():
    from pedibench.baselines.tripod import LevelLegReach

    robot = load_robot("anymal_c")
    reach = LevelLegReach(robot, haa_margin_rad=0.0, roll_max_rad=0.12)
    chain = reach._chain
    rng = np.random.default_rng(3)
    base, R = np.array([1.0, -2.0, 0.5]), np.eye(3)

    def joints():
        return np.array([rng.uniform(reach.haa_lo, reach.haa_hi), rng.uniform(-2.5, 2.5), rng.uniform(-2.5, -0.2)])

    for _ in range(300):  # a foot the joints reach stays where it is, whatever the leg's joints are now
        goal, now = joints(), joints()
        foot = base + np.array(chain.fk_jac(*goal)[0])
        np.testing.assert_allclose(reach.clamp(foot, base, R, now), foot, atol=1e-12)
    # the foot above the axis, a goal 0.3 rad past the range: moved to the point the limit reaches
    q = np.array([reach.haa_hi + 0.3, -1.9, -1.7])
    goal = base + np.array(chain.fk_jac(*q)[0])
    at_limit = base + np.array(chain.fk_jac(reach.haa_hi, -1.9, -1.7)[0])
    np.testing.assert_allclose(reach.clamp(goal, base, R, q), at_limit, atol=1e-9)
    # a goal in range on a trunk rolled 0.3 rad toward the foot is judged from one rolled 0.12 rad: moved (a roll
    # does not widen the reach); without the cap it stays
    c, s = np.cos(0.3), np.sin(0.3)
    rolled = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    q_in = np.array([reach.haa_hi - 0.1, -1.9, -1.7])
    on_rolled = base + rolled @ np.array(chain.fk_jac(*q_in)[0])
    assert np.linalg.norm(reach.clamp(on_rolled, base, rolled, q_in) - on_rolled) > 0.03
    uncapped = LevelLegReach(robot, haa_margin_rad=0.0, roll_max_rad=1.0)
    np.testing.assert_allclose(uncapped.clamp(on_rolled, base, rolled, q_in), on_rolled, atol=1e-12)
    # below the axis the goal is left to the body
    q_low = np.array([reach.haa_hi + 0.3, 0.8, -1.6])
    low = base + np.array(chain.fk_jac(*q_low)[0])
    np.testing.assert_allclose(reach.clamp(low, base, R, q_low), low, atol=1e-12)
    with pytest.raises(ValueError, match="haa_margin_rad"):
        LevelLegReach(robot, haa_margin_rad=-0.1)
    with pytest.raises(PedibenchError, match="foot3_haa_margin_rad=2.0"):  # wider than the range: refused by name
        make_mpc_wbc(robot, "foot3_haa_margin_rad=2")
