"""Pins what ``WholeBodyQP``'s shortcuts (``pedibench.baselines.wbc_problem``) rely on: Pinocchio
side effects that replace calls, and views into its data that each build refreshes in place."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from pedibench.baselines import wbc_qp
from pedibench.baselines.wbc_problem import TaskRefs, WholeBodyQP, installed_solvers, joint_vector_pin

from pedibench.robots.model import load_robot

ROBOT = load_robot("anymal_c")
SPEC = ROBOT.spec
NV = SPEC.nv
LWA = pin.LOCAL_WORLD_ALIGNED
SOLVER = installed_solvers()[0]


def _state(rng: np.random.Generator, swing: bool):
    """A state near the three-leg stance with random joint offsets, tilt and velocities (|v| ~ 1)."""
    stance = wbc_qp._stance_posture(ROBOT)
    quat = pin.Quaternion(pin.rpy.rpyToMatrix(*rng.normal(0, 0.1, 3)))
    joints = stance + rng.normal(0, 0.1, SPEC.n_joints)
    q = ROBOT.pin_q(rng.normal(0, 0.2, 3) + [0, 0, 0.5], [quat.w, quat.x, quat.y, quat.z], joints)
    v = rng.normal(0, 1.0, NV)
    sw = SPEC.swing_index
    refs = TaskRefs(
        com_xy=rng.normal(0, 0.05, 2),
        com_vel_xy=rng.normal(0, 0.1, 2),
        base_z_m=0.5,
        rotation_ref=pin.rpy.rpyToMatrix(*rng.normal(0, 0.05, 3)),
        posture_pin=joint_vector_pin(ROBOT, stance),
        swing_pos=ROBOT.foot_positions(q)[sw] + rng.normal(0, 0.05, 3) if swing else None,
        swing_vel=rng.normal(0, 0.1, 3) if swing else None,
        swing_acc=rng.normal(0, 1.0, 3) if swing else None,
        support_xy=ROBOT.foot_positions(q)[list(SPEC.stance_indices), :2] if swing else None,
    )
    contacts = SPEC.stance_indices if swing else tuple(range(SPEC.n_legs))
    return q, v, refs, contacts


def test_frame_jacobians_without_joint_jacobian_or_centroidal_calls_are_computeAllTerms_bit_for_bit():
    """``_terms`` calls neither computeJointJacobians nor computeCentroidalMap: crba (world convention)
    leaves the joint Jacobians and the centroidal map's linear rows. Every frame Jacobian the QP reads
    (feet, base) and the CoM Jacobian must still be computeAllTerms' to the bit."""
    rng = np.random.default_rng(21)
    m = ROBOT.pin_model
    d = m.createData()
    qp = WholeBodyQP(ROBOT, wbc_qp.WbcConfig(solver=SOLVER))
    for _ in range(20):
        q, v, _, _ = _state(rng, swing=False)
        pin.computeAllTerms(m, d, q, v)
        pin.updateFramePlacements(m, d)
        qp._terms(q, v)
        for fid in (*ROBOT.foot_frame_ids, qp.base_frame):
            got, want = pin.getFrameJacobian(m, qp.data, fid, LWA), pin.getFrameJacobian(m, d, fid, LWA)
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(qp.data.J, d.J)
        np.testing.assert_array_equal(qp.data.Ag[:3], d.Ag[:3])  # linear rows: frame-independent
        np.testing.assert_array_equal(qp.Jcom_xy, d.Jcom[:2])


def test_cached_views_follow_each_build():
    """The CoM, base position and rotation, M, the torques and the centroidal map are read through
    views into the Pinocchio data, set up once: after other states, a QP gives the same problem to the
    bit as a fresh one, and the views hold this state."""
    rng = np.random.default_rng(22)
    m = ROBOT.pin_model
    d = m.createData()
    cfg = wbc_qp.WbcConfig(solver=SOLVER)
    used = WholeBodyQP(ROBOT, cfg)
    for swing in (False, True, True, False):
        used.build(*_state(rng, not swing))  # another state (and structure) before
        q, v, refs, contacts = _state(rng, swing)
        got, want = used.build(q, v, refs, contacts), WholeBodyQP(ROBOT, cfg).build(q, v, refs, contacts)
        for key in ("P", "q", "G", "h", "A", "b", "M", "nle", "Jc"):
            np.testing.assert_array_equal(got[key], want[key])
        pin.crba(m, d, q, pin.Convention.WORLD)
        np.testing.assert_array_equal(got["M"], d.M)
        np.testing.assert_array_equal(got["nle"], pin.rnea(m, d, q, v, np.zeros(NV)))
        pin.forwardKinematics(m, d, q, v, np.zeros(NV))
        pin.updateFramePlacements(m, d)
        pin.centerOfMass(m, d, pin.KinematicLevel.ACCELERATION, True)
        np.testing.assert_array_equal(used.com_xy, d.com[0][:2])
        np.testing.assert_array_equal(used.vcom_xy, d.vcom[0][:2])
        np.testing.assert_array_equal(used.acom_xy, d.acom[0][:2])
        np.testing.assert_array_equal(used._base_pos, d.oMf[used.base_frame].translation)
        np.testing.assert_array_equal(used._base_rotation, d.oMi[1].rotation)


def test_daqp_solves_from_scratch_and_leaves_the_sense_flags_as_they_were():
    """DAQP gets the structure's shared sense flags (inequality 0, equality 5) and no warm start: a
    solver that wrote its working set back into them would warm-start every later solve unseen."""
    if "daqp" not in installed_solvers():
        pytest.skip("DAQP is not installed")
    rng = np.random.default_rng(23)
    qp = WholeBodyQP(ROBOT, wbc_qp.WbcConfig(solver="daqp"))
    for swing in (False, True, False, True):
        sol = qp.solve(*_state(rng, swing))
        st = sol.problem["structure"]
        n_eq = sol.problem["A"].shape[0]
        np.testing.assert_array_equal(st.sense, np.r_[np.zeros(st.n_in, int), np.full(n_eq, 5)])
        G, h = sol.problem["G"], sol.problem["h"]
        x = np.r_[sol.qdd, sol.forces_world_n.ravel()]
        assert np.all(G @ x <= h + 1e-9)  # a solution, not just a call that returned
