"""Tests of the whole-body inverse-dynamics QP (``pedibench.baselines.wbc_qp``)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from pedibench.baselines import wbc_qp
from pedibench.baselines.wbc_problem import joint_vector_pin
from pedibench.baselines.wbc_qp import TaskRefs, WbcConfig, WbcQPController, WholeBodyQP, make_wbc_qp

from pedibench.control.protocol import make_controller
from pedibench.core.errors import PedibenchError, QPFailure, UnknownNameError
from pedibench.robots.model import load_robot
from pedibench.sim.world import Simulator, WorldConfig

ROBOT = load_robot("anymal_c")
SOLVERS = wbc_qp.installed_solvers()
STANCE = ROBOT.spec.stance_indices
ALL_LEGS = tuple(range(ROBOT.spec.n_legs))
SWING = ROBOT.spec.swing_index


def _random_problem(rng: np.random.Generator, contacts: tuple[int, ...]):
    """A state near the three-leg stance, with random joint offsets, tilt and velocities."""
    r = ROBOT
    joints = wbc_qp._stance_posture(r) + rng.normal(0, 0.05, r.spec.n_joints)
    rpy = rng.normal(0, 0.05, 3)
    quat = pin.Quaternion(pin.rpy.rpyToMatrix(*rpy))
    q = r.pin_q([0.01, -0.02, 0.53], [quat.w, quat.x, quat.y, quat.z], joints)
    v = rng.normal(0, 0.2, r.pin_model.nv)
    posture = joint_vector_pin(r, wbc_qp._stance_posture(r))
    sw = r.spec.swing_index
    swing = None if sw in contacts else r.foot_positions(q)[sw] + rng.normal(0, 0.05, 3)
    refs = TaskRefs(
        com_xy=np.array([-0.15, 0.07]),
        com_vel_xy=np.zeros(2),
        base_z_m=0.53,
        rotation_ref=np.eye(3),
        posture_pin=posture,
        swing_pos=swing,
        swing_vel=None if swing is None else np.zeros(3),
        swing_acc=None if swing is None else np.zeros(3),
        support_xy=None if swing is None else r.foot_positions(r.nominal_pin_q())[list(STANCE), :2],
    )
    return q, v, refs


@pytest.mark.parametrize("solver", [s for s in ("daqp", "osqp", "quadprog", "proxqp") if s in SOLVERS])
def test_solution_satisfies_constraints_on_random_states(solver):
    cfg = WbcConfig(solver=solver)
    qp = WholeBodyQP(ROBOT, cfg)
    rng = np.random.default_rng(3)
    m, d = ROBOT.pin_model, ROBOT.pin_model.createData()
    # OSQP is first-order: its residuals are looser than the active-set solvers'
    tol_dyn = 1e-3 if solver == "osqp" else 1e-6
    for trial in range(12):
        contacts = STANCE if trial % 3 else ALL_LEGS
        q, v, refs = _random_problem(rng, contacts)
        sol = qp.solve(q, v, refs, contacts)
        f = sol.forces_world_n
        # dynamics: rnea(q, v, qdd) = S' tau + J_c' f, recomputed independently of the QP's matrices
        lhs = pin.rnea(m, d, q, v, sol.qdd)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        Jc = np.vstack(
            [pin.getFrameJacobian(m, d, ROBOT.foot_frame_ids[i], pin.LOCAL_WORLD_ALIGNED)[:3] for i in contacts]
        )
        rhs = Jc.T @ f.ravel()
        rhs[6:] += sol.tau_pin
        scale = max(1.0, np.abs(lhs).max())
        assert np.abs(lhs - rhs).max() / scale < tol_dyn, (trial, np.abs(lhs - rhs).max())
        assert np.allclose(ROBOT.joints_from_pin_v(np.r_[np.zeros(6), sol.tau_pin]), sol.tau_nm)
        # friction pyramid (inner, mu / sqrt 2), unilateral normal force, torque limits
        mu = cfg.mu / math.sqrt(2)
        tol_f = 1e-2 if solver == "osqp" else 1e-6
        assert np.all(np.abs(f[:, 0]) <= mu * f[:, 2] + tol_f)
        assert np.all(np.abs(f[:, 1]) <= mu * f[:, 2] + tol_f)
        assert np.all(f[:, 2] >= cfg.f_min_n - tol_f)
        assert np.all(np.abs(sol.tau_nm) <= cfg.torque_limit_nm + tol_f)
        # stance feet do not accelerate: J_c qdd + Jdot_c v = 0
        pin.forwardKinematics(m, d, q, v, sol.qdd)
        pin.updateFramePlacements(m, d)
        for i in contacts:
            acc = pin.getFrameClassicalAcceleration(m, d, ROBOT.foot_frame_ids[i], pin.LOCAL_WORLD_ALIGNED).linear
            assert np.abs(acc).max() < (1e-2 if solver == "osqp" else 1e-6), (trial, i, acc)


def test_daqp_and_osqp_agree():
    if not {"daqp", "osqp"} <= set(SOLVERS):
        pytest.skip("needs daqp and osqp")
    rng = np.random.default_rng(7)
    q, v, refs = _random_problem(rng, STANCE)
    a = WholeBodyQP(ROBOT, WbcConfig(solver="daqp")).solve(q, v, refs, STANCE)
    b = WholeBodyQP(ROBOT, WbcConfig(solver="osqp")).solve(q, v, refs, STANCE)
    assert np.abs(a.tau_nm - b.tau_nm).max() < 0.5  # Nm


def _run(ctrl, target_control, seconds):
    sim = Simulator(WorldConfig())
    s = sim.reset()
    ctrl.reset(sim.robot, s)
    target_world = ctrl.frame.to_world(np.asarray(target_control, float))
    errs, infos, cmds = {}, [], []
    for _ in range(int(round(seconds / sim.cfg.physics_dt_s))):
        s = sim.state()
        cmd = ctrl.compute(s, ctrl.frame.from_world(target_world))
        infos.append(cmd.info)
        cmds.append(cmd)
        sim.apply(cmd)
        sim.step(1)
        errs[round(sim.data.time, 4)] = float(np.linalg.norm(sim.state().foot_pos_world[SWING] - target_world))
    return sim, errs, infos, cmds


def test_short_simulation_reaches_target():
    solver = "daqp" if "daqp" in SOLVERS else "osqp"
    ctrl = make_controller(f"wbc_qp:{solver}", ROBOT)
    sim, errs, infos, _ = _run(ctrl, [0.6, -0.25, -0.25], 3.0)
    e = lambda t: errs[round(t, 4)]  # noqa: E731
    assert e(1.0) > 0.3  # still on the ground after the CoM shift
    assert e(1.0) > e(1.5) > e(2.0)  # falls once RF swings
    assert e(3.0) < 0.01  # m, final
    assert not sim.fallen()
    assert not any(i["qp_failed"] for i in infos)
    assert not any(i["unreachable"] for i in infos)
    assert sim.state().foot_contact[list(STANCE)].all()
    # the CoM stays inside the LF-LH-RH triangle with margin during the swing
    margins = [i["com_margin_m"] for i in infos[int(1.0 / 0.0025) :]]
    assert min(margins) > 0.1


@pytest.mark.parametrize("solver", [s for s in ("daqp", "osqp") if s in SOLVERS])
def test_infeasible_qp_falls_back_to_safe_hold(solver):
    # f_min above f_max: no contact force satisfies both, every QP is infeasible
    cfg = replace(WbcConfig(solver=solver), f_min_n=2000.0, f_max_n=600.0)
    ctrl = WbcQPController(ROBOT, cfg)
    sim, errs, infos, cmds = _run(ctrl, [0.6, -0.25, -0.25], 0.5)
    qp = [k for k, i in enumerate(infos) if i["phase"] != "landing"]  # the landing phase solves no QP
    assert len(qp) >= 40 and qp[0] > 0 and qp == list(range(qp[0], len(infos)))
    assert all(infos[k]["qp_failed"] for k in qp)
    assert ctrl.n_qp_failures == len(qp)
    assert isinstance(ctrl.last_failure, QPFailure)
    nx = ROBOT.spec.nv + 3 * ROBOT.spec.n_legs  # shift phase: all feet are contacts
    assert ctrl.last_failure.problem["P"].shape == (nx, nx)  # the problem is kept for debugging
    held = [cmds[k] for k in qp if cmds[k].joint_pos_target_rad is not None]
    assert len(held) == len(qp)  # no torques to repeat before the first success: PD hold from the start
    assert all(np.all(np.isfinite(c.torque_ff_nm)) for c in cmds)
    assert abs(sim.state().base_pos_world[2] - ROBOT.nominal_base_height_m) < 0.03  # stands


def test_safe_hold_with_no_foot_on_the_ground_holds_the_joints_against_their_own_weight():
    # A QP failing while no foot touches (a flight phase, a robot tipping over) once crashed the fallback:
    # the static stance had no feet to stand on.
    from pedibench.control.stand import static_stance_torques

    q = ROBOT.nominal_pin_q()
    data = ROBOT.pin_model.createData()
    g_joints = ROBOT.joints_from_pin_v(pin.computeGeneralizedGravity(ROBOT.pin_model, data, q))
    np.testing.assert_allclose(static_stance_torques(ROBOT, q, ()), g_joints, atol=1e-12)
    ctrl = WbcQPController(ROBOT, WbcConfig())
    state = dataclasses.replace(Simulator(WorldConfig()).reset(), foot_contact=np.zeros(ROBOT.spec.n_legs, bool))
    ctrl.last_tau, ctrl.fail_streak, ctrl.hold_joint_pos = None, 4, None
    cmd = wbc_qp.safe_hold(ctrl, state, q, (), {})
    assert np.all(np.isfinite(cmd.torque_ff_nm)) and cmd.joint_pos_target_rad is not None


@pytest.mark.parametrize("high_reach", [False, True])
def test_far_target_is_clamped_reported_and_survived(high_reach):
    solver = "daqp" if "daqp" in SOLVERS else "osqp"
    ctrl = make_controller(f"wbc_qp:{solver},high_reach={high_reach}", ROBOT)
    # 1.3 m ahead and up: far outside the leg's reach, even with the base raised and tilted
    sim, errs, infos, _ = _run(ctrl, [1.2, -0.3, 0.4], 2.5)
    assert not sim.fallen()
    assert infos[-1]["unreachable"]
    goal = ctrl.goal_world
    if high_reach:  # no pose reaches it: the mode tried once and left the level base and its clamp
        hr = ctrl.high_reach
        assert hr.active and hr.n_plans == 1 and not hr.engaged
        assert hr.last_pose.reach_error_m > ctrl.cfg.high_reach_max_error_m
    assert np.linalg.norm(goal - ctrl.hip_world) == pytest.approx(ctrl.cfg.reach_radius_m, abs=1e-9)
    assert sim.state().foot_contact[list(STANCE)].all()


def test_factory_and_errors():
    ctrl = make_wbc_qp(ROBOT)
    assert ctrl.cfg.solver == "daqp" and ctrl.name == "wbc_qp"  # results are keyed by the bare name
    for arg in ("osqp", "solver=osqp"):
        ctrl = make_wbc_qp(ROBOT, arg)
        assert ctrl.cfg.solver == "osqp" and ctrl.name == f"wbc_qp:{arg}"
    with pytest.raises(UnknownNameError, match="daqp"):
        make_wbc_qp(ROBOT, "solver=no_such_solver")
    with pytest.raises(UnknownNameError):
        make_wbc_qp(ROBOT, "no_such_solver")
    cfg = wbc_qp.parse_arg("mu=0.1,observer=false" + (",daqp" if "daqp" in SOLVERS else ""))
    assert cfg.mu == 0.1 and cfg.observer is False
    assert cfg.solver == ("daqp" if "daqp" in SOLVERS else "osqp")
    with pytest.raises(UnknownNameError, match="mu"):
        wbc_qp.parse_arg("no_such_field=1")
    with pytest.raises(PedibenchError):
        wbc_qp.parse_arg("mu=abc")
    ctrl = make_wbc_qp(ROBOT)
    with pytest.raises(Exception, match="reset"):
        ctrl.compute(Simulator(WorldConfig()).state(), np.zeros(3))


def test_bench_keys():
    from pedibench.harness.bench import BenchRig

    out = wbc_qp.bench(quick=True, n_states=200, rig=BenchRig())  # past the ~0.2 s landing: QPs to time
    for s in SOLVERS:
        assert out[f"wbc_qp_solve_ms_median[{s}]"] > 0
        assert out[f"wbc_qp_solve_ms_p99[{s}]"] >= out[f"wbc_qp_solve_ms_median[{s}]"]
    assert out["wbc_qp_solve_ms_median"] == min(out[f"wbc_qp_solve_ms_median[{s}]"] for s in SOLVERS)


@pytest.mark.parametrize("dz", [[0.06, -0.05, -0.07, 0.08], [-0.08, 0.08, 0.08, -0.08]])
def test_qp_feasible_on_uneven_contacts(dz):
    """Feet up to 16 cm apart in height (the paper's terrain): the QP on the stance posture solved for
    that footprint is feasible, keeps the friction pyramid and balances gravity on three feet."""
    from pedibench.control.stance import stance_on_feet

    solver = "daqp" if "daqp" in SOLVERS else "osqp"
    cfg = WbcConfig(solver=solver)
    feet = ROBOT.foot_positions(ROBOT.nominal_pin_q()).copy()
    feet[:, 2] += dz
    st = stance_on_feet(ROBOT, feet)
    posture = joint_vector_pin(ROBOT, st.joint_pos_rad)
    stance = ROBOT.spec.stance_indices
    tri = st.stance_feet_world[:, :2]
    refs = TaskRefs(
        com_xy=st.com_world[:2],
        com_vel_xy=np.zeros(2),
        base_z_m=float(st.base_pos_world[2]),
        rotation_ref=np.eye(3),
        posture_pin=posture,
        swing_pos=st.swing_foot_world + [0.1, 0.0, 0.05],
        swing_vel=np.zeros(3),
        swing_acc=np.zeros(3),
        support_xy=tri,
    )
    sol = WholeBodyQP(ROBOT, cfg).solve(st.q_pin, np.zeros(ROBOT.pin_model.nv), refs, stance)
    f = sol.forces_world_n
    mu = cfg.mu / math.sqrt(2)
    assert np.all(np.abs(f[:, :2]) <= mu * f[:, 2:3] + 1e-6) and np.all(f[:, 2] >= cfg.f_min_n - 1e-6)
    assert np.sum(f[:, 2]) == pytest.approx(ROBOT.total_mass_kg * 9.81, rel=0.2)  # carries it (+ task accelerations)
    assert np.all(np.abs(sol.tau_nm) <= cfg.torque_limit_nm + 1e-6)


def test_length_settings_scale_with_the_robot_and_stay_exact_for_anymal_c():
    from types import SimpleNamespace

    cfg = WbcConfig()
    assert wbc_qp.for_robot(cfg, ROBOT) is cfg  # ANYmal C: length_scale 1, settings as written
    small = SimpleNamespace(spec=SimpleNamespace(length_scale=0.5, mass_scale=1.0))
    scaled = wbc_qp.for_robot(cfg, small)
    for f in dataclasses.fields(WbcConfig):
        want = getattr(cfg, f.name) * 0.5 if f.name in wbc_qp.LENGTH_SETTINGS else getattr(cfg, f.name)
        assert getattr(scaled, f.name) == want, f.name
    assert all(f.endswith("_m") for f in wbc_qp.LENGTH_SETTINGS)
    assert WbcQPController(ROBOT, cfg).cfg is cfg


def test_for_robot_scales_lengths_and_load_forces_and_leaves_anymal_as_written():
    from pedibench.robots.model import load_robot

    cfg = WbcConfig()
    anymal = load_robot("anymal_c")
    assert wbc_qp.for_robot(cfg, anymal) is cfg  # ANYmal C: the settings as written, bit for bit
    go2 = load_robot("go2")
    scaled = wbc_qp.for_robot(cfg, go2)
    for k in wbc_qp.LENGTH_SETTINGS:
        assert getattr(scaled, k) == pytest.approx(getattr(cfg, k) * go2.spec.length_scale, rel=1e-12), k
    for k in wbc_qp.FORCE_SETTINGS:
        assert getattr(scaled, k) == pytest.approx(getattr(cfg, k) * go2.spec.mass_scale, rel=1e-12), k
    assert scaled.foot_load_max_n < 0.5 * cfg.foot_load_max_n  # Go2's 0.31 mass scale
