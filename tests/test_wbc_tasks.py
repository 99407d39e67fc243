"""Tests of the whole-body QP's terms (``pedibench.baselines.wbc_tasks``) and their assembly (``wbc_problem``)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from pedibench.baselines import wbc_qp
from pedibench.baselines.wbc_problem import TaskRefs, WholeBodyQP, installed_solvers, joint_vector_pin
from pedibench.baselines.wbc_tasks import (
    BASE_NV,
    CostTerm,
    RowLayout,
    VariableLayout,
    add_cost_terms,
    base_height_task,
    com_xy_task,
    foot_position_task,
    force_tracking_task,
    orientation_task,
    posture_task,
    regularisation_task,
)

from pedibench.core.errors import QPFailure
from pedibench.robots.model import load_robot

ROBOT = load_robot("anymal_c")
SPEC = ROBOT.spec
NV, NJ = SPEC.nv, SPEC.n_joints
SOLVERS = installed_solvers()
RTOL = 1e-12  # the assembly against the reference: same arithmetic up to summation order


def _cost(term: CostTerm, x: np.ndarray) -> float:
    xc = x[term.cols]
    H = np.diag(term.H) if term.H is not None and term.H.ndim == 1 else term.H
    out = 0.0 if H is None else 0.5 * xc @ H @ xc
    return out + (0.0 if term.g is None else term.g @ xc)


def _least_squares_check(term: CostTerm, J: np.ndarray, drift: np.ndarray, a_des: np.ndarray, w: float, rng) -> None:
    """term's cost equals w/2 |J x + drift - a_des|^2 up to a constant, at random x."""
    r0 = drift - a_des
    for _ in range(5):
        x = rng.normal(0, 3, J.shape[1])
        r = J @ x + drift - a_des
        want = 0.5 * w * (r @ r - r0 @ r0)
        assert _cost(term, x) == pytest.approx(want, rel=1e-10, abs=1e-9)


def test_foot_position_task_is_least_squares_on_the_foot_acceleration():
    rng = np.random.default_rng(0)
    J, v = rng.normal(size=(3, NV)), rng.normal(size=NV)
    p, drift = rng.normal(size=3), rng.normal(size=3)
    pos, vel, acc = p + [0.01, -0.02, 0.015], rng.normal(size=3), rng.normal(size=3)
    t = foot_position_task("foot", J, p, drift, v, pos, vel, acc, kp=400.0, kd=40.0, w=100.0)
    assert t.cols == slice(0, NV) and t.H.shape == (NV, NV) and t.g.shape == (NV,)
    a_des = acc + 400.0 * (pos - p) + 40.0 * (vel - J @ v)
    _least_squares_check(t, J, drift, a_des, 100.0, rng)
    # a close error (2.7 cm < fade, < saturation) changes nothing with saturation and fade on
    t2 = foot_position_task("foot", J, p, drift, v, pos, vel, acc, 400.0, 40.0, 100.0, err_max_m=0.1, fade_m=0.05)
    np.testing.assert_array_equal(t2.H, t.H)
    np.testing.assert_array_equal(t2.g, t.g)


def test_far_foot_error_is_saturated_and_the_weight_fades():
    rng = np.random.default_rng(1)
    J, v = rng.normal(size=(3, NV)), np.zeros(NV)
    p, drift, zero = np.zeros(3), np.zeros(3), np.zeros(3)
    pos = np.array([0.3, 0.0, 0.0])  # 0.3 m away: saturated at 0.1 m, weight (0.05 / 0.3)^2
    t = foot_position_task("foot", J, p, drift, v, pos, zero, zero, 400.0, 40.0, 100.0, err_max_m=0.1, fade_m=0.05)
    w = 100.0 * (0.05 / 0.3) ** 2
    np.testing.assert_allclose(t.H, w * J.T @ J, rtol=1e-12)
    _least_squares_check(t, J, drift, 400.0 * np.array([0.1, 0.0, 0.0]), w, rng)


def test_com_and_base_height_tasks_are_least_squares():
    rng = np.random.default_rng(2)
    J, drift = rng.normal(size=(2, NV)), rng.normal(size=2)
    c, cd = rng.normal(size=2), rng.normal(size=2)
    ref, vref = rng.normal(size=2), rng.normal(size=2)
    t = com_xy_task(J, c, cd, drift, ref, vref, kp=100.0, kd=20.0, w=50.0)
    _least_squares_check(t, J, drift, 100.0 * (ref - c) + 20.0 * (vref - cd), 50.0, rng)
    jz, v = rng.normal(size=NV), rng.normal(size=NV)
    t = base_height_task(jz, 0.5, 0.3, v, 0.55, kp=100.0, kd=20.0, w=10.0)
    a = 100.0 * (0.55 - 0.5) - 20.0 * (jz @ v)
    _least_squares_check(t, jz[None, :], np.array([0.3]), np.array([a]), 10.0, rng)


def test_selector_tasks_have_constant_diagonal_hessians():
    rng = np.random.default_rng(3)
    R_ref = pin.rpy.rpyToMatrix(0.1, -0.05, 0.3)
    omega = rng.normal(size=3)
    t = orientation_task(R_ref, R_ref, omega, kp=100.0, kd=20.0, w=10.0)
    assert t.cols == slice(3, BASE_NV)
    np.testing.assert_array_equal(t.H, np.full(3, 10.0))
    np.testing.assert_allclose(t.g, 10.0 * 20.0 * omega, rtol=1e-14)  # aligned: damping only
    R = R_ref @ pin.exp3(np.array([0.0, 0.0, 0.1]))  # 0.1 rad too far in yaw: the task turns back
    assert orientation_task(R, R_ref, np.zeros(3), 100.0, 20.0, 10.0).g[2] == pytest.approx(10.0 * 100.0 * 0.1)
    qj, vj, ref = rng.normal(size=NJ), rng.normal(size=NJ), rng.normal(size=NJ)
    t = posture_task(qj, vj, ref, kp=30.0, kd=10.0, w=0.5)
    assert t.cols == slice(BASE_NV, NV)
    np.testing.assert_allclose(t.g, -0.5 * (30.0 * (ref - qj) - 10.0 * vj), rtol=1e-14)
    lay = VariableLayout(NV, 3)
    t = regularisation_task(lay, 1e-4, 1e-5)
    assert t.cols == slice(0, lay.nx) and t.g is None
    np.testing.assert_array_equal(t.H, np.r_[np.full(NV, 1e-4), np.full(9, 1e-5)])
    with pytest.raises(ValueError):
        t.H[0] = 1.0  # the cached diagonal is shared: read-only


def test_force_tracking_minimum_is_the_reference():
    lay = VariableLayout(NV, 3)
    f_ref = np.array([[1.0, 2.0, 100.0], [0.0, -1.0, 120.0], [3.0, 0.0, 90.0]])
    t = force_tracking_task(lay, f_ref, w=1.0)
    assert t.cols == lay.forces == slice(NV, NV + 9)
    np.testing.assert_array_equal(t.H @ f_ref.ravel() + t.g, np.zeros(9))


def test_cost_terms_add_diagonals_first_then_in_order():
    lay = VariableLayout(NV, 0)
    dense = CostTerm("dense", slice(0, 2), np.ones((2, 2)), np.array([1.0, 2.0]))
    diag = CostTerm("diag", slice(1, 3), np.array([5.0, 6.0]), None)
    P, q = np.zeros((lay.nx, lay.nx)), np.zeros(lay.nx)
    add_cost_terms(P, q, [dense, diag])
    want = np.zeros((lay.nx, lay.nx))
    want[:2, :2] = 1.0
    want[1, 1] += 5.0
    want[2, 2] = 6.0
    np.testing.assert_array_equal(P, want)
    np.testing.assert_array_equal(q[:3], [1.0, 2.0, 0.0])


def test_row_layout_offsets_come_from_block_sizes():
    lay = RowLayout([("friction", 18), ("torque_limits", 24), ("com_support", 3)])
    assert lay.rows("friction") == slice(0, 18)
    assert lay.rows("torque_limits") == slice(18, 42)
    assert lay.rows("com_support") == slice(42, 45)
    assert lay.n_rows == 45 and "torque_limits" in lay and "joint_limits" not in lay
    with pytest.raises(ValueError, match="duplicate"):
        RowLayout([("a", 1), ("a", 2)])


# ------------------------------------------------------------------------------ states and problems
def _state(rng: np.random.Generator, contacts: tuple[int, ...], extras: bool = False):
    """A state near the three-leg stance, random joint offsets, tilt and velocities, with its references."""
    stance = wbc_qp._stance_posture(ROBOT)
    joints = stance + rng.normal(0, 0.05, NJ)
    quat = pin.Quaternion(pin.rpy.rpyToMatrix(*rng.normal(0, 0.05, 3)))
    q = ROBOT.pin_q([0.01, -0.02, 0.53], [quat.w, quat.x, quat.y, quat.z], joints)
    v = rng.normal(0, 0.2, NV)
    swing_leg = SPEC.swing_index
    swing = None if swing_leg in contacts else ROBOT.foot_positions(q)[swing_leg] + rng.normal(0, 0.08, 3)
    refs = TaskRefs(
        com_xy=np.array([-0.15, 0.07]),
        com_vel_xy=rng.normal(0, 0.1, 2),
        base_z_m=0.53,
        rotation_ref=pin.rpy.rpyToMatrix(0.0, 0.0, 0.05),
        posture_pin=joint_vector_pin(ROBOT, stance),
        swing_pos=swing,
        swing_vel=None if swing is None else rng.normal(0, 0.1, 3),
        swing_acc=None if swing is None else rng.normal(0, 1.0, 3),
        support_xy=None if swing is None else ROBOT.foot_positions(ROBOT.nominal_pin_q())[list(contacts), :2],
        fz_max_n={swing_leg: 120.0} if extras and swing is None else None,
        ext_wrench_base=rng.normal(0, 10.0, BASE_NV) if extras else None,
    )
    return q, v, refs


def _reference_problem(cfg, q, v, refs, contacts) -> dict:
    """The whole-body QP assembled in the most direct way: one dense matrix at a time, rows at typed offsets."""
    m = ROBOT.pin_model
    d = m.createData()
    LWA = pin.LOCAL_WORLD_ALIGNED
    pin.computeAllTerms(m, d, q, v)
    pin.forwardKinematics(m, d, q, v, np.zeros(NV))
    pin.updateFramePlacements(m, d)
    pin.centerOfMass(m, d, q, v, np.zeros(NV))
    M = np.triu(d.M) + np.triu(d.M, 1).T
    h = d.nle.copy()
    nc = len(contacts)
    nx = NV + 3 * nc
    feet = ROBOT.foot_frame_ids
    Jc = np.vstack([pin.getFrameJacobian(m, d, feet[i], LWA)[:3] for i in contacts])
    dc = np.concatenate([pin.getFrameClassicalAcceleration(m, d, feet[i], LWA).linear for i in contacts])
    A = np.zeros((6 + 3 * nc, nx))
    A[:6, :NV], A[:6, NV:] = M[:6], -Jc[:, :6].T
    A[6:, :NV] = Jc
    b = np.r_[(0.0 if refs.ext_wrench_base is None else refs.ext_wrench_base) - h[:6], -dc - cfg.contact_kd * Jc @ v]
    # inequalities: friction, torque, joint limits, CoM support
    mu = cfg.mu / math.sqrt(2.0)
    Gf, hf = np.zeros((6 * nc, nx)), np.zeros(6 * nc)
    for k, leg in enumerate(contacts):
        c = NV + 3 * k
        for r, (col, sign) in enumerate([(c, 1), (c, -1), (c + 1, 1), (c + 1, -1)]):
            Gf[6 * k + r, col], Gf[6 * k + r, c + 2] = sign, -mu
        Gf[6 * k + 4, c + 2], Gf[6 * k + 5, c + 2] = -1.0, 1.0
        fmax = (refs.fz_max_n or {}).get(leg, cfg.f_max_n)
        hf[6 * k + 4], hf[6 * k + 5] = -min(cfg.f_min_n, fmax), fmax
    tau_max = np.minimum(m.effortLimit[6:], cfg.torque_limit_nm)
    T_rows = np.hstack([M[6:], -Jc[:, 6:].T])
    Gt, ht = np.vstack([T_rows, -T_rows]), np.r_[tau_max - h[6:], tau_max + h[6:]]
    qp = WholeBodyQP(ROBOT, cfg)  # joint limits with the knee bend limits (checked in test_wbc_qp)
    T = cfg.joint_limit_horizon_s
    ub = np.clip(2 * (qp.q_hi - q[7:] - v[6:] * T) / T**2, -cfg.qdd_max_rad_s2, cfg.qdd_max_rad_s2)
    lb = np.clip(2 * (qp.q_lo - q[7:] - v[6:] * T) / T**2, -cfg.qdd_max_rad_s2, cfg.qdd_max_rad_s2)
    Gj = np.zeros((2 * NJ, nx))
    Gj[:NJ, 6:NV], Gj[NJ:, 6:NV] = np.eye(NJ), -np.eye(NJ)
    G, hh = np.vstack([Gf, Gt, Gj]), np.r_[hf, ht, ub, -np.minimum(lb, ub)]
    c, cd, drift, Jcom = d.com[0][:2], d.vcom[0][:2], d.acom[0][:2], d.Jcom[:2]
    if refs.support_xy is not None:
        tri, Th = refs.support_xy, cfg.com_hard_horizon_s
        for i in range(len(tri)):
            a, e = tri[i], tri[(i + 1) % len(tri)] - tri[i]
            n = np.array([-e[1], e[0]]) / np.linalg.norm(e)
            n = n if n @ (tri.mean(0) - a) >= 0 else -n
            need = min(2.0 / Th**2 * (cfg.com_hard_margin_m - n @ (c - a) - (n @ cd) * Th), cfg.com_hard_acc_max_m_s2)
            G = np.vstack([G, np.r_[-(n @ Jcom), np.zeros(3 * nc)]])
            hh = np.r_[hh, n @ drift - need]
    # cost: sum of w |J qdd + drift - a_des|^2 and the selector tasks
    P, g = np.zeros((nx, nx)), np.zeros(nx)

    def lsq(w, J, dr, a):
        P[:NV, :NV] += w * J.T @ J
        g[:NV] += w * J.T @ (dr - a)

    if refs.swing_pos is not None:
        Js = pin.getFrameJacobian(m, d, feet[SPEC.swing_index], LWA)[:3]
        e = refs.swing_pos - d.oMf[feet[SPEC.swing_index]].translation
        n = np.linalg.norm(e)
        e_sat = e * min(1.0, cfg.foot_err_max_m / n)
        a = refs.swing_acc + cfg.foot_kp * e_sat + cfg.foot_kd * (refs.swing_vel - Js @ v)
        ds = pin.getFrameClassicalAcceleration(m, d, feet[SPEC.swing_index], LWA).linear
        lsq(cfg.w_foot * min(1.0, (cfg.foot_fade_m / n) ** 2), Js, ds, a)
    lsq(cfg.w_com, Jcom, drift, cfg.com_kp * (refs.com_xy - c) + cfg.com_kd * (refs.com_vel_xy - cd))
    base = m.getFrameId("base")
    jz = pin.getFrameJacobian(m, d, base, LWA)[2:3]
    az = pin.getFrameClassicalAcceleration(m, d, base, LWA).linear[2:3]
    z = d.oMf[base].translation[2]
    lsq(cfg.w_base_z, jz, az, cfg.base_z_kp * (refs.base_z_m - z) - cfg.base_z_kd * (jz @ v))
    P[np.diag_indices(nx)] += np.r_[np.full(NV, cfg.w_qdd), np.full(3 * nc, cfg.w_force)]
    P[range(3, 6), range(3, 6)] += cfg.w_ori
    P[range(6, NV), range(6, NV)] += cfg.w_posture
    e_rot = pin.log3(d.oMi[1].rotation.T @ refs.rotation_ref)
    g[3:6] -= cfg.w_ori * (cfg.ori_kp * e_rot - cfg.ori_kd * v[3:6])
    g[6:NV] -= cfg.w_posture * (cfg.posture_kp * (refs.posture_pin - q[7:]) - cfg.posture_kd * v[6:])
    return {"P": P, "q": g, "G": G, "h": hh, "A": A, "b": b}


def _assert_close(name, got, want):
    assert got.shape == want.shape, (name, got.shape, want.shape)
    scale = max(1.0, float(np.abs(want).max()))
    err = float(np.abs(got - want).max()) if got.size else 0.0
    assert err <= RTOL * scale, (name, err, scale)


@pytest.mark.parametrize("contacts", [(0, 1, 2, 3), SPEC.stance_indices])
@pytest.mark.parametrize("extras", [False, True])
def test_build_matches_a_direct_reference_assembly(contacts, extras):
    """Pins the QP: the composed task terms and constraint blocks give the matrices of a direct,
    independent assembly (same formulas, written once, rows at offsets typed in) to 1e-12."""
    rng = np.random.default_rng(11 + len(contacts) + 2 * extras)
    cfg = replace(wbc_qp.WbcConfig(solver="daqp" if "daqp" in SOLVERS else "osqp"), contact_kd=5.0 if extras else 0.0)
    qp = WholeBodyQP(ROBOT, cfg)
    for _ in range(4):
        q, v, refs = _state(rng, contacts, extras)
        got, want = qp.build(q, v, refs, contacts), _reference_problem(cfg, q, v, refs, contacts)
        for key in ("P", "q", "G", "h", "A", "b"):
            _assert_close(key, got[key], want[key])
        np.testing.assert_array_equal(got["P"], got["P"].T)


def test_constraint_blocks_are_named_with_offsets_from_their_sizes():
    rng = np.random.default_rng(5)
    contacts = SPEC.stance_indices
    nc = len(contacts)
    q, v, refs = _state(rng, contacts)
    prob = WholeBodyQP(ROBOT, wbc_qp.WbcConfig(solver=SOLVERS[0])).build(q, v, refs, contacts)
    ineq, eq = prob["ineq_layout"], prob["eq_layout"]
    assert ineq.names == ("friction", "torque_limits", "joint_limits", "com_support")
    assert ineq.sizes == (6 * nc, 2 * NJ, 2 * NJ, len(refs.support_xy))
    assert eq.names == ("dynamics", "contact") and eq.sizes == (BASE_NV, 3 * nc)
    assert prob["G"].shape == (ineq.n_rows, NV + 3 * nc) and prob["A"].shape == (eq.n_rows, NV + 3 * nc)
    G, h = prob["G"], prob["h"]
    rows = G[ineq.rows("joint_limits")]
    np.testing.assert_array_equal(rows[:NJ, BASE_NV:NV], np.eye(NJ))  # qdd_j <= ub, then -qdd_j <= -lb
    np.testing.assert_array_equal(rows[NJ:, BASE_NV:NV], -np.eye(NJ))
    assert np.all(h[ineq.rows("joint_limits")][:NJ] >= -h[ineq.rows("joint_limits")][NJ:])  # non-empty box
    tau = G[ineq.rows("torque_limits")]
    np.testing.assert_array_equal(tau[:NJ, :NV], prob["M"][BASE_NV:])
    np.testing.assert_array_equal(tau[NJ:], -tau[:NJ])
    fz = G[ineq.rows("friction")][:, NV + 2 :: 3]  # normal-force columns
    assert (fz != 0).sum() == 6 * nc  # each friction row involves its own contact's f_z only
    # the stacked rows the DAQP call takes are [G; A] with bounds [h; b]
    np.testing.assert_array_equal(prob["rows"], np.vstack([G, prob["A"]]))
    np.testing.assert_array_equal(prob["upper"], np.r_[h, prob["b"]])


@pytest.mark.parametrize("solver", [s for s in ("daqp", "osqp", "quadprog") if s in SOLVERS])
def test_infeasible_qp_raises_qp_failure_with_the_problem(solver):
    rng = np.random.default_rng(6)
    contacts = SPEC.stance_indices
    q, v, refs = _state(rng, contacts)
    cfg = replace(wbc_qp.WbcConfig(solver=solver), f_min_n=2000.0, f_max_n=600.0)  # no force fits
    with pytest.raises(QPFailure) as info:
        WholeBodyQP(ROBOT, cfg).solve(q, v, refs, contacts)
    assert info.value.solver == solver
    assert info.value.problem["ineq_layout"].names[0] == "friction"
    assert info.value.problem["P"].shape == (NV + 3 * len(contacts),) * 2


def test_solutions_of_repeated_builds_are_bit_identical():
    """Same state, fresh QP: the same problem and the same torques to the bit (no state hidden in caches)."""
    rng = np.random.default_rng(8)
    contacts = SPEC.stance_indices
    q, v, refs = _state(rng, contacts)
    cfg = wbc_qp.WbcConfig(solver=SOLVERS[0])
    a = WholeBodyQP(ROBOT, cfg)
    first = a.solve(q, v, refs, contacts)
    a.solve(*_state(rng, (0, 1, 2, 3)), (0, 1, 2, 3))  # another structure in between
    b = WholeBodyQP(ROBOT, cfg).solve(q, v, refs, contacts)
    for key in ("P", "q", "G", "h", "A", "b"):
        np.testing.assert_array_equal(first.problem[key], b.problem[key])
    np.testing.assert_array_equal(first.tau_nm, b.tau_nm)


def test_kinematics_are_computeAllTerms_bit_for_bit():
    """WholeBodyQP computes only what it uses (crba, rnea, centroidal map, ...); the values, and the
    memory layout of the CoM Jacobian that BLAS products round by, are computeAllTerms' exactly."""
    rng = np.random.default_rng(9)
    m = ROBOT.pin_model
    d = m.createData()
    qp = WholeBodyQP(ROBOT, wbc_qp.WbcConfig(solver=SOLVERS[0]))
    for _ in range(20):
        q, v, _ = _state(rng, SPEC.stance_indices)
        v = rng.normal(0, 1.0, NV)
        pin.computeAllTerms(m, d, q, v)
        pin.forwardKinematics(m, d, q, v, np.zeros(NV))
        pin.updateFramePlacements(m, d)
        pin.centerOfMass(m, d, q, v, np.zeros(NV))
        qp._terms(q, v)
        np.testing.assert_array_equal(qp.data.M, d.M)
        np.testing.assert_array_equal(qp.nle, d.nle)
        np.testing.assert_array_equal(qp.Jcom_xy, d.Jcom[:2])
        assert qp.Jcom_xy.strides == d.Jcom[:2].strides
        np.testing.assert_array_equal(qp.Jcom_xy.T @ qp.Jcom_xy, d.Jcom[:2].T @ d.Jcom[:2])
        for got, want in ((qp.com_xy, d.com[0][:2]), (qp.vcom_xy, d.vcom[0][:2]), (qp.acom_xy, d.acom[0][:2])):
            np.testing.assert_array_equal(got, want)
        for leg in range(SPEC.n_legs):
            np.testing.assert_array_equal(
                qp.foot_drift(leg),
                pin.getFrameClassicalAcceleration(m, d, ROBOT.foot_frame_ids[leg], pin.LOCAL_WORLD_ALIGNED).linear,
            )


def test_built_flag_says_when_data_holds_a_state():
    """mpc_wbc reads the CoM from the QP's Pinocchio data only once a QP was built (``built``)."""
    qp = WholeBodyQP(ROBOT, wbc_qp.WbcConfig(solver=SOLVERS[0]))
    assert not qp.built
    q, v, refs = _state(np.random.default_rng(10), SPEC.stance_indices)
    qp.build(q, v, refs, SPEC.stance_indices)
    assert qp.built
    np.testing.assert_array_equal(qp.data.com[0][:2], qp.com_xy)
