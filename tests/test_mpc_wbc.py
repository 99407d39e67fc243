"""Tests of the walking-then-reaching controller ``mpc_wbc`` (``pedibench.baselines.mpc_wbc``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pedibench.baselines.convex_mpc import MpcFailure
from pedibench.baselines.mpc_wbc import MpcWbcConfig, MpcWbcController, make_mpc_wbc
from pedibench.baselines.support_geometry import incenter
from pedibench.baselines.wbc_qp import WbcQPController, make_wbc_qp

from pedibench.control.stance import StanceSolveError, stance_on_feet, support_margin
from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

ROBOT = load_robot("anymal_c")
FAR = np.array([1.6, -0.4, -0.1])  # the step-response far target, control frame


def _run(ctrl, target, duration_s: float, sim: Simulator | None = None, on_step=None):
    sim = sim or Simulator(WorldConfig())
    state = sim.reset()
    ctrl.reset(ROBOT, state)
    states, cmds = [], []
    for _ in range(int(round(duration_s / sim.cfg.physics_dt_s))):
        state = sim.state()
        tgt = target(state.time_s) if callable(target) else target
        cmd = ctrl.compute(state, tgt)
        states.append(state)
        cmds.append(cmd)
        if on_step is not None:
            on_step(state, cmd)
        sim.apply(cmd)
        sim.step(1)
        assert not sim.fallen(), f"fell at t = {state.time_s:.2f} s"
    return sim, states, cmds


def test_close_target_needs_no_walk_and_is_exactly_wbc_qp():
    target = np.array([0.6, -0.25, -0.25])
    ref = make_wbc_qp(ROBOT)
    sim, states, cmds = _run(make_mpc_wbc(ROBOT), target, 0.6)
    ref.reset(ROBOT, states[0])
    phases = set()
    for s, c in zip(states, cmds, strict=True):
        r = ref.compute(s, target)
        np.testing.assert_array_equal(c.torque_ff_nm, r.torque_ff_nm)
        if r.joint_pos_target_rad is None:
            assert c.joint_pos_target_rad is None
        else:
            np.testing.assert_array_equal(c.joint_pos_target_rad, r.joint_pos_target_rad)
        assert c.info["mode"] == "reach"
        phases.add(r.info["phase"])
    assert "shift" in phases  # past wbc_qp's landing: its QP ran too


def _planner_at_start(ctrl=None, robot=ROBOT):
    ctrl = ctrl or make_mpc_wbc(robot)
    state = Simulator(WorldConfig(robot=robot.spec.name)).reset()
    ctrl.reset(robot, state)
    return ctrl, state


# wbc_qp reaches it from the stance (close_range_workspace flat episode 226: wbc_qp 0.000 m) though it
# lies 0.60 m from RF's hip, outside the former no-walk ball of 0.57 m: mpc_wbc walked there and missed.
STANCE_REACHED = np.array([0.88, 0.06, -0.17])


def test_a_target_wbc_qp_reaches_from_the_stance_is_reached_without_walking():
    ctrl, state = _planner_at_start()
    world = ctrl.frame.to_world(STANCE_REACHED)
    assert not ctrl.comfortably_reachable(state, world)  # the old test, still used to stop a walk early
    assert not ctrl.needs_walk(state, world)
    modes: list[str] = []
    _, states, _ = _run(ctrl, STANCE_REACHED, 3.0, on_step=lambda s, c: modes.append(c.info["mode"]))
    assert set(modes) == {"reach"} and ctrl.n_walks == 0
    # no stance foot steps after the landing (0.5 s): contact at every physics step
    stance = list(ROBOT.spec.stance_indices)
    contact = np.array([s.foot_contact for s in states if s.time_s >= 0.5])
    assert contact[:, stance].all()
    err = np.linalg.norm(states[-1].foot_pos_world[ROBOT.spec.swing_index] - world)
    assert err < 0.02


def test_walk_or_not_follows_wbc_qps_own_goal_clamp():
    # The planner's probe (from the state at the start, before the landing) and wbc_qp's own clamp
    # (set up when it begins, after the landing) give the same goal within 5 mm; targets whose goal
    # misses them by more than stance_reach_tol_m walk, the others do not.
    ctrl, state = _planner_at_start()
    ref = make_wbc_qp(ROBOT)
    sim = Simulator(WorldConfig())
    s = sim.reset()
    ref.reset(ROBOT, s)
    while not ref.begun:
        sim.apply(ref.compute(s, STANCE_REACHED))
        sim.step(1)
        s = sim.state()
    rng = np.random.default_rng(0)
    n_walk = n_stay = 0
    for p in rng.uniform([0.25, -1.05, -0.45], [1.35, 0.35, 0.7], (60, 3)):
        world = ctrl.frame.to_world(p)
        goal = ctrl.stance_goal(state, world)
        assert np.linalg.norm(goal - ref.clamp_target(ref.frame.to_world(p))) < 5e-3
        miss = np.linalg.norm(goal - world)  # targets above the swing floor: all of the miss
        assert ctrl.reachable(state, world) == (miss <= ctrl.cfg.stance_reach_tol_m)
        walk = ctrl.needs_walk(state, world)
        assert not (walk and miss <= ctrl.cfg.stance_reach_tol_m)
        n_walk += walk
        n_stay += miss <= ctrl.cfg.stance_reach_tol_m
    assert n_walk > 10 and n_stay > 10


def test_far_target_walks_and_a_target_below_the_swing_floor_does_not():
    ctrl, state = _planner_at_start()
    assert ctrl.needs_walk(state, ctrl.frame.to_world(FAR))
    # 5 cm below the ground in front of RF: wbc_qp raises the goal to its swing floor from any stance
    ground = state.foot_pos_world[list(ROBOT.spec.stance_indices), 2].mean()
    below = ctrl.frame.to_world(np.array([0.6, -0.25, 0.0]))
    below[2] = ground - 0.05
    assert np.linalg.norm(ctrl.stance_goal(state, below) - below) > ctrl.cfg.stance_reach_tol_m
    assert ctrl.reachable(state, below) and not ctrl.needs_walk(state, below)


def test_go2_reach_settings_are_wbc_qps_own_scaled_once():
    # WbcQPController scales its config itself: mpc_wbc's reach controller must have wbc_qp's Go2
    # settings (reach radius 0.65 x 0.62 m), not twice-scaled ones (0.25 m)
    go2 = load_robot("go2")
    ctrl = make_mpc_wbc(go2)
    ctrl.reset(go2, Simulator(WorldConfig(robot="go2")).reset())
    own = make_wbc_qp(go2).cfg
    assert ctrl.reach.cfg == own == ctrl.cfg.wbc_reach
    assert own.reach_radius_m == pytest.approx(0.65 * go2.spec.length_scale)


def test_short_walk_moves_the_base_toward_the_goal_at_walking_speed():
    ctrl = make_mpc_wbc(ROBOT)
    sim, states, cmds = _run(ctrl, np.array([2.6, -0.3, -0.2]), 2.5)  # a goal about 1.8 m away
    assert ctrl.n_walks == 1 and ctrl.mode == "walk"
    start, end = states[0].base_pos_world[:2], states[-1].base_pos_world[:2]
    goal_dir = ctrl.walk.goal_xy - start
    progress = (end - start) @ goal_dir / np.linalg.norm(goal_dir)
    assert progress > 0.6  # about 0.5 m/s after the first second
    v = np.array([s.base_linvel_world[:2] for s in states[-200:]]).mean(axis=0)
    assert v @ goal_dir / np.linalg.norm(goal_dir) > 0.3
    # the trot really steps: every foot was in the air at some point
    swung = np.zeros(ROBOT.spec.n_legs, bool)
    for s in states:
        swung |= ~s.foot_contact
    assert swung.all()
    assert ctrl.n_mpc_failures == 0 and ctrl.n_qp_failures == 0
    # the walking MPC's last plan is a solution that carries the robot: over its horizon the feet's vertical
    # forces average its weight (a level walk at steady speed)
    sol = ctrl.loco.mpc_sol
    assert sol is not None and sol.status == "solved" and np.all(np.isfinite(sol.forces_world_n))
    weight_n = ROBOT.total_mass_kg * 9.81
    assert sol.forces_world_n[:, :, 2].sum(axis=1).mean() == pytest.approx(weight_n, rel=0.1)


def test_mpc_forces_are_zero_on_swing_legs_while_walking():
    ctrl = make_mpc_wbc(ROBOT)
    seen = []

    def check(state, cmd):
        if ctrl.mode == "walk" and ctrl.loco.mpc_sol is not None and ctrl.loco.mpc_t == state.time_s:
            table = ctrl.gait.contact_table(state.time_s, ctrl.cfg.mpc.dt_s, ctrl.cfg.mpc.horizon_steps + 1)[1:]
            f = ctrl.loco.mpc_sol.forces_world_n
            assert np.all(f[~table] == 0.0)
            assert np.all(f[table][:, 2] >= ctrl.cfg.mpc.f_min_n - 1e-6)
            seen.append((~table).sum())

    _run(ctrl, FAR, 0.6, on_step=check)
    assert len(seen) > 10 and sum(seen) > 0


def test_walk_stop_and_reach_the_far_step_target():
    ctrl = make_mpc_wbc(ROBOT)
    _, states, _ = _run(ctrl, FAR, 8.0)
    world = ctrl.frame.to_world(FAR)
    assert ctrl.mode == "reach"
    assert np.linalg.norm(states[-1].foot_pos_world[ROBOT.spec.swing_index] - world) < 0.05


def _stop_and_reach(carried_kg: float = 0.0):
    # a target 1 m ahead (wbc_qp's goal from the start misses it by 0.11 m): a short walk, then the
    # reach; 0.24 m above the foot where the walk leaves it. ``carried_kg``: the load the observer of
    # an interrupted reach had fitted (set at the start here, as if the walk had begun from a reach)
    target = np.array([1.05, -0.3, -0.3])
    ctrl = make_mpc_wbc(ROBOT)
    ctrl.reset = lambda robot, state: (
        MpcWbcController.reset(ctrl, robot, state),
        setattr(ctrl, "carried_kg", carried_kg),
    )
    modes: list[str] = []
    lifting: list[bool] = []

    def on_step(s, c):
        modes.append(c.info["mode"])
        lifting.append(ctrl.lift_xy is not None)

    _, states, _ = _run(ctrl, target, 5.5, on_step=on_step)
    assert ctrl.n_walks == 1 and "walk" in modes and modes[-1] == "reach"
    world = ctrl.frame.to_world(target)
    swing = ROBOT.spec.swing_index
    assert np.linalg.norm(states[-1].foot_pos_world[swing] - world) < 0.03
    return ctrl, states, modes, lifting, world


def test_stop_and_reach_keeps_three_feet_in_contact():
    # from the reach's swing phase on, the three stance feet never leave the ground; without a load the
    # foot swings straight at the target (no lift first)
    ctrl, states, modes, lifting, _ = _stop_and_reach()
    i_reach = modes.index("reach")
    stance = list(ROBOT.spec.stance_indices)
    contact = np.array([s.foot_contact for s in states[i_reach:]])
    assert contact[:, stance].all()
    assert not any(lifting)


def test_after_a_walk_with_a_load_the_foot_lifts_first():
    # carrying 2 kg the foot first rises in place (_lift_first) to within lift_first_tol_m of the
    # target's height, its horizontal path meanwhile shorter than a fifth of the rise (a straight swing:
    # 1.5 x the rise), then reaches the target
    ctrl, states, _, lifting, world = _stop_and_reach(carried_kg=2.0)
    swing = ROBOT.spec.swing_index
    i_lift = np.flatnonzero(lifting)
    assert len(i_lift) > 100 and not lifting[-1]
    start, done = states[i_lift[0]].foot_pos_world[swing], states[i_lift[-1] + 1].foot_pos_world[swing]
    rise = world[2] - start[2]
    assert rise > ctrl.cfg.lift_first_min_m
    assert world[2] - done[2] < ctrl.cfg.lift_first_tol_m
    assert np.linalg.norm(done[:2] - start[:2]) < 0.2 * rise


def test_a_target_moved_during_a_reach_is_judged_from_where_the_base_stands_now():
    # wbc_qp's CoM shift moves the base back (0.18 m on ANYmal C) while its begun reach's ball stays
    # centred on the hip before the shift. A target moved to that ball's edge is beyond the leg from
    # the shifted base: mpc_wbc walks (backpack_transport: the loaded leg gave way reaching there).
    close = np.array([0.6, -0.25, -0.25])
    ctrl = make_mpc_wbc(ROBOT)
    _, states, _ = _run(ctrl, close, 2.0)
    state = states[-1]
    assert ctrl.mode == "reach" and ctrl.reach.begun
    assert states[0].base_pos_world[0] - state.base_pos_world[0] > 0.1  # the shift moved the base back
    forward = ctrl.frame.to_world(np.array([1.0, 0.0, 0.0])) - ctrl.frame.to_world(np.zeros(3))
    edge = ctrl.reach.hip_world + 0.63 * forward
    edge[2] = ctrl.frame.to_world(close)[2]
    assert np.linalg.norm(ctrl.reach.clamp_target(edge) - edge) < 0.03  # the begun reach would try it
    assert ctrl.needs_walk(state, edge)
    assert not ctrl.needs_walk(state, ctrl.frame.to_world(close + np.array([0.05, 0.0, 0.05])))


def test_mpc_failure_falls_back_safely_and_is_counted():
    ctrl = make_mpc_wbc(ROBOT)
    sim = Simulator(WorldConfig())
    ctrl.reset(ROBOT, sim.reset())
    calls = []

    def broken(*args, **kwargs):
        calls.append(1)
        raise MpcFailure("daqp", "injected failure")

    def reset(robot, state):
        MpcWbcController.reset(ctrl, robot, state)
        ctrl.loco.mpc.solve = broken

    ctrl.reset = reset
    flags = []
    _, states, _ = _run(ctrl, FAR, 1.0, sim=sim, on_step=lambda s, c: flags.append(c.info.get("mpc_failed")))
    assert ctrl.n_mpc_failures == len(calls) > 20
    assert sum(flags) == ctrl.n_mpc_failures
    assert states[-1].base_pos_world[2] > 0.45  # still standing (the even weight split carries it)
    assert np.all(np.isfinite(ctrl.loco.com_des_xy))


def test_a_moving_target_is_replanned():
    close, far = np.array([0.6, -0.25, -0.25]), FAR
    ctrl = make_mpc_wbc(ROBOT)
    modes = []
    _run(ctrl, lambda t: close if t < 0.5 else far, 2.5, on_step=lambda s, c: modes.append(c.info["mode"]))
    # the target moved while the reach was starting: the foot is lifted and weighed first (tripod.weigh_first),
    # then, unloaded and still, it is put down to trot
    assert modes[0] == "reach" and modes[-1] == "walk" and ctrl.n_walks == 1 and ctrl.n_weighed == 1


def _thin_footprint(state, gap_m: float):
    """``state`` with the front stance foot moved to ``gap_m`` ahead of the hind feet's midpoint."""
    spec = ROBOT.spec
    stance = list(spec.stance_indices)
    feet = state.foot_pos_world.copy()
    front = max(stance, key=lambda i: feet[i, 0])
    hind = [i for i in stance if i != front]
    feet[front, :2] = feet[hind, :2].mean(axis=0) + np.array([gap_m, 0.0])
    return replace(state, foot_pos_world=feet)


def test_a_stop_footprint_without_a_three_leg_stance_is_replanted_not_raised():
    # after a walk's settle, a stance triangle whose inradius is below the stance margin makes
    # stance_on_feet (wbc_qp's _begin) raise; mpc_wbc steps in place instead of entering the reach
    state = Simulator(WorldConfig()).reset()
    thin = _thin_footprint(state, 0.1)
    tri = thin.foot_pos_world[list(ROBOT.spec.stance_indices), :2]
    assert support_margin(incenter(tri), tri) < ROBOT.spec.stance_margin_m  # the footprint is too thin
    with pytest.raises(PedibenchError):
        stance_on_feet(ROBOT, thin.foot_pos_world)
    target = np.array([0.6, -0.25, -0.25])  # reachable: no walk of its own
    for s, replanted in ((state, False), (thin, True)):
        ctrl = make_mpc_wbc(ROBOT)
        ctrl.reset(ROBOT, state)
        ctrl._enter("settle", state.time_s - 1.0)  # settled for longer than settle_s
        assert (ctrl.stance_problem(s) is not None) == replanted
        cmd = ctrl.compute(s, target)
        assert bool(cmd.info.get("replanted")) == replanted
        assert ctrl.mode == ("replant" if replanted else "reach")
        assert ctrl.n_replants == int(replanted) and ctrl.gait.walking == replanted
        assert np.all(np.isfinite(cmd.torque_ff_nm))


def test_after_a_replant_a_footprint_that_barely_admits_the_stance_is_stepped_again():
    # the stance triangle shrunk to 0.45 of the nominal about its incentre: inradius 0.077 m, above the
    # 0.065 m that stance_on_feet needs, below replant_inradius_frac (0.5) x the nominal 0.171 m
    state = Simulator(WorldConfig()).reset()
    ctrl = make_mpc_wbc(ROBOT)
    ctrl.reset(ROBOT, state)
    stance = list(ROBOT.spec.stance_indices)
    feet = state.foot_pos_world.copy()
    centre = incenter(feet[stance, :2])
    feet[stance, :2] = centre + 0.45 * (feet[stance, :2] - centre)
    shrunk = replace(state, foot_pos_world=feet)
    assert ctrl.stance_problem(shrunk) is None  # a first stop here reaches, as before
    assert "after a re-plant" in (ctrl.stance_problem(shrunk, after_replant=True) or "")
    assert ctrl.stance_problem(state, after_replant=True) is None  # the nominal footprint passes


def test_a_failed_stance_solve_in_the_reach_steps_in_place_then_reaches():
    # the reach's own stance solve (wbc_qp._begin, after its landing) fails once: the robot steps in
    # place (every leg once), settles on a footprint that admits the stance, and then reaches
    target = np.array([0.6, -0.25, -0.25])
    ctrl = make_mpc_wbc(ROBOT)
    fails = []

    def failing_begin(state, reach):
        if not fails:
            fails.append(state.time_s)
            raise StanceSolveError(ROBOT.spec.name, 0.015, np.zeros(ROBOT.pin_model.nq), "did not converge")
        WbcQPController._begin(reach, state)

    def reset(robot, state):
        MpcWbcController.reset(ctrl, robot, state)
        ctrl.reach._begin = lambda s, reach=ctrl.reach: failing_begin(s, reach)

    ctrl.reset = reset
    modes, flags = [], []
    on_step = lambda s, c: (modes.append(c.info["mode"]), flags.append(bool(c.info.get("replanted"))))  # noqa: E731
    _, states, _ = _run(ctrl, target, 4.0, on_step=on_step)
    assert len(fails) == 1 and ctrl.n_replants == sum(flags) == 1
    i = flags.index(True)
    assert modes[i] == "replant" and modes[-1] == "reach" and "settle" in modes[i:]
    assert "did not converge" in (ctrl.replant_reason or "")
    # every leg stepped during the re-plant, and the reach ran to the target
    assert np.all(ctrl.gait.swing_t0 >= states[i].time_s)
    world = ctrl.frame.to_world(target)
    assert np.linalg.norm(states[-1].foot_pos_world[ROBOT.spec.swing_index] - world) < 0.03


def test_a_stance_solve_that_keeps_failing_after_the_replants_leaves_the_robot_on_four_feet():
    # with the re-plants spent, a reach whose stance solve fails used to re-raise out of compute(): the
    # episode ended in an exception. Now the robot stays on its four feet and tries again every settle_s.
    target = np.array([0.6, -0.25, -0.25])
    ctrl = make_mpc_wbc(ROBOT, "replant_max=0")

    def failing_begin(state):
        raise StanceSolveError(ROBOT.spec.name, 0.015, np.zeros(ROBOT.pin_model.nq), "did not converge")

    def reset(robot, state):
        MpcWbcController.reset(ctrl, robot, state)
        ctrl.reach._begin = failing_begin

    ctrl.reset = reset
    refused = []
    on_step = lambda s, c: refused.append(bool(c.info.get("reach_refused")))  # noqa: E731
    sim, states, _ = _run(ctrl, target, 2.0, on_step=on_step)
    settle_steps = int(round(ctrl.cfg.settle_s / sim.cfg.physics_dt_s))
    assert ctrl.n_reach_refused == sum(refused) >= 2  # refused, then refused again after a settle
    assert ctrl.n_replants == 0 and ctrl.mode in ("settle", "reach")  # waiting, or in wbc_qp's landing before _begin
    first = refused.index(True)
    assert refused[first + 1 : first + settle_steps - 1] == [False] * (settle_steps - 2)  # no retry within settle_s
    assert states[-1].foot_contact.all()  # on four feet
    assert abs(states[-1].base_pos_world[2] - states[0].base_pos_world[2]) < 0.05


def test_settings_are_parsed_and_unknown_ones_refused():
    ctrl = make_mpc_wbc(ROBOT, "v_max_m_s=0.3,gait=crawl")
    assert (
        ctrl.cfg.v_max_m_s == 0.3 and ctrl.cfg.gait.kind == "crawl" and ctrl.name == "mpc_wbc:v_max_m_s=0.3,gait=crawl"
    )
    with pytest.raises(UnknownNameError):
        make_mpc_wbc(ROBOT, "nope=1")
    with pytest.raises(PedibenchError):
        make_mpc_wbc(ROBOT, "v_max_m_s=fast")
    with pytest.raises(PedibenchError):
        make_mpc_wbc(ROBOT, "gait=gallop")
    # gait= names the one gait: a four-legged one puts the foot down (three legs off), a three-legged one
    # walks on three legs from a standing start too
    trot = make_mpc_wbc(ROBOT, "gait=trot").cfg
    assert trot.three_legs == "off" and trot.gait.kind == "trot"
    for kind in ("walk3", "hop3"):
        cfg = make_mpc_wbc(ROBOT, f"gait={kind}").cfg
        assert cfg.three_legs == "always" and cfg.gait3.kind == kind and cfg.gait.kind == "trot"
    assert make_mpc_wbc(ROBOT).cfg.three_legs == "auto"
    assert make_mpc_wbc(ROBOT, "gait=hop3").cfg.gait3.period_s == pytest.approx(0.35)
    for bad in (
        "replant_max=-1",
        "lift_first_tol_m=nan",
        "replant_inradius_frac=1.5",
        "mpc_period_s=0",
        "three_legs=sometimes",
    ):
        with pytest.raises(PedibenchError, match=bad.split("=")[0]):
            make_mpc_wbc(ROBOT, bad)


def test_whole_body_qp_failure_while_walking_falls_back_safely_and_is_counted():
    # f_min above f_max in the walking QP: every locomotion QP (and its retry) is infeasible
    cfg = MpcWbcConfig(wbc_walk=replace(MpcWbcConfig().wbc_walk, f_min_n=2000.0, f_max_n=600.0))
    ctrl = MpcWbcController(ROBOT, cfg)
    infos = []
    sim, states, cmds = _run(ctrl, FAR, 0.3, on_step=lambda s, c: infos.append(c.info))
    failed = [k for k, i in enumerate(infos) if i.get("qp_failed")]
    assert len(failed) > 50 and ctrl.n_qp_failures == len(failed)
    assert all(infos[k]["mode"] != "reach" for k in failed)
    # no torques to repeat before the first success: PD hold at the held posture, finite feed-forward
    assert all(cmds[k].joint_pos_target_rad is not None for k in failed)
    assert all(np.all(np.isfinite(cmds[k].torque_ff_nm)) for k in failed)
    assert states[-1].base_pos_world[2] > 0.45  # still standing


def test_mpc_wbc_length_settings_scale_with_the_robot():
    from types import SimpleNamespace

    from pedibench.baselines import mpc_wbc

    cfg = MpcWbcConfig()
    assert mpc_wbc.for_robot(cfg, ROBOT) is cfg  # ANYmal C: as written
    scaled = mpc_wbc.for_robot(cfg, SimpleNamespace(spec=SimpleNamespace(length_scale=0.5, mass_scale=1.0)))
    assert scaled.reach_radius_m == 0.5 * cfg.reach_radius_m and scaled.v_max_m_s == cfg.v_max_m_s
    assert scaled.wbc_reach.reach_radius_m == 0.5 * cfg.wbc_reach.reach_radius_m
    assert scaled.wbc_walk.foot_err_max_m == 0.5 * cfg.wbc_walk.foot_err_max_m
    assert scaled.wbc_walk3.foot_err_max_m == 0.5 * cfg.wbc_walk3.foot_err_max_m
    # the three-legged gait: heights with the size, the period with its square root
    assert scaled.gait3.swing_height_m == 0.5 * cfg.gait3.swing_height_m
    assert scaled.gait3.period_s == pytest.approx(cfg.gait3.period_s * 0.5**0.5)
    assert all(f.endswith("_m") for f in mpc_wbc.LENGTH_SETTINGS)


def test_a_target_rising_out_of_the_level_reach_during_a_reach_is_reached_high_not_walked_to():
    # button_press: the target rises from the foot to 1.25 m while wbc_qp reaches; once it leaves the
    # level reach ball its high-reach mode takes it on. mpc_wbc used to walk from that raised pose
    # (6 of 10 episodes fell); now it keeps reaching, as wbc_qp alone does.
    ctrl = make_mpc_wbc(ROBOT)
    sim = Simulator(WorldConfig())
    foot0 = None

    def target(t):
        nonlocal foot0
        if foot0 is None:
            foot0 = ctrl.frame.from_world(sim.state().foot_pos_world[ROBOT.spec.swing_index])
        high = np.array([0.6, -0.18, 0.73])  # control frame: 1.27 m above the ground
        a = np.clip((t - 1.2) / 1.8, 0.0, 1.0)
        return (1 - a) * foot0 + a * high

    _, states, _ = _run(ctrl, target, 4.5, sim=sim)
    assert ctrl.n_walks == 0 and ctrl.mode == "reach"
    assert ctrl.reach.high_reach is not None and ctrl.reach.high_reach.engaged
    err = np.linalg.norm(ctrl.frame.from_world(states[-1].foot_pos_world[ROBOT.spec.swing_index]) - target(4.5))
    assert err < 0.05


def test_one_scalar_of_a_whole_body_qp_config_is_a_registry_argument():
    """``mpc_wbc:wbc_reach.foot_fade_m=0.3`` (the distillation teacher's setting) changes that field only."""
    from pedibench.baselines.mpc_wbc import parse_arg

    from pedibench.control.protocol import make_controller

    base = MpcWbcConfig()
    cfg = parse_arg("wbc_reach.foot_fade_m=0.3,wbc_walk.w_com=2")
    assert cfg.wbc_reach == replace(base.wbc_reach, foot_fade_m=0.3)
    assert cfg.wbc_walk == replace(base.wbc_walk, w_com=2.0)
    assert replace(cfg, wbc_reach=base.wbc_reach, wbc_walk=base.wbc_walk) == base
    assert make_controller("mpc_wbc:wbc_reach.foot_fade_m=0.3", ROBOT).cfg.wbc_reach.foot_fade_m == 0.3
    with pytest.raises(UnknownNameError, match="foot_fade_m"):
        parse_arg("wbc_reach.no_such_field=1")
    with pytest.raises(PedibenchError, match="expected float"):
        parse_arg("wbc_reach.foot_fade_m=abc")
    with pytest.raises(UnknownNameError, match="wbc_reach.FIELD"):
        parse_arg("gait3.kind=hop3")  # only the whole-body QP configs take GROUP.FIELD
