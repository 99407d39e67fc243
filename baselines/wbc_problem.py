"""The whole-body inverse-dynamics QP of one state: Pinocchio kinematics, task terms and constraint blocks
(``pedibench.baselines.wbc_tasks``) assembled and solved.

``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b`` over ``x = [qdd (nv), f (3 n_c)]``:

- equalities: ``dynamics`` (the unactuated base rows), ``contact`` (contact feet do not accelerate);
- inequalities: ``friction`` (cones of ``WholeBodyQP.mu``), ``torque_limits``, ``joint_limits`` and, in the swing phase,
  ``com_support`` (the CoM kept inside the support triangle);
- tasks: the swing foot, CoM ground projection, base height, base orientation, posture and
  regularisation (``WholeBodyQP.cost_terms``; ``mpc_wbc``'s ``LocomotionQP`` adds its own).

The solve goes to DAQP directly with the constraint rows stacked as DAQP takes them (the same
call qpsolvers makes, without its per-call checks), to OSQP through its own API (warm-started,
matrices updated in place), and to every other solver through qpsolvers.
"""

from __future__ import annotations

import math
import warnings
from ctypes import c_int
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin
import qpsolvers

try:  # DAQP is called directly when installed (qpsolvers lists it then too)
    import daqp
except ImportError:  # pragma: no cover - a missing solver is reported by installed_solvers()
    daqp = None
from pedibench.baselines.drive_model import JointDriveModel
from pedibench.baselines.wbc_tasks import (
    BASE_NQ,
    BASE_NV,
    Block,
    CostTerm,
    RowLayout,
    VariableLayout,
    add_cost_terms,
    add_diagonal_terms,
    base_height_task,
    com_support,
    com_xy_task,
    floating_base_dynamics,
    foot_position_task,
    friction_block,
    joint_limits,
    orientation_task,
    posture_task,
    regularisation_task,
    stance_feet_fixed,
    torque_limits,
)
from qpsolvers.warnings import SparseConversionWarning

from pedibench.core.errors import QPFailure, UnknownNameError
from pedibench.robots.model import RobotModel

if TYPE_CHECKING:  # the settings live with the controller, which imports this module
    from pedibench.baselines.wbc_config import WbcConfig

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
QP_SOLVERS = ("osqp", "daqp", "quadprog", "proxqp", "clarabel")
# Tighter than qpsolvers' defaults where those leave constraint violations of ~1e-2 N.
_SOLVER_SETTINGS: dict[str, dict] = {"proxqp": {"eps_abs": 1e-7, "eps_rel": 0.0}}
_DAQP_INF = 1e30  # DAQP's "no bound" (qpsolvers passes the same)
_DAQP_EQUALITY = 5  # DAQP's sense flag of an equality row


def installed_solvers() -> list[str]:
    """The QP solvers of ``QP_SOLVERS`` that qpsolvers can load here."""
    return [s for s in QP_SOLVERS if s in qpsolvers.available_solvers]


@dataclass(frozen=True)
class TaskRefs:
    """References for one QP, all in the world frame (Pinocchio's base velocity is local)."""

    com_xy: np.ndarray  # (2,) m
    com_vel_xy: np.ndarray  # (2,) m/s
    base_z_m: float
    rotation_ref: np.ndarray  # (3, 3) desired base-to-world rotation
    posture_pin: np.ndarray  # (n_joints,) rad, joint references in Pinocchio's v order
    swing_pos: np.ndarray | None = None  # (3,) m; None while the swing leg is a stance foot
    swing_vel: np.ndarray | None = None  # (3,) m/s
    swing_acc: np.ndarray | None = None  # (3,) m/s^2
    fz_max_n: dict | None = None  # {leg index: max normal force} overrides (swing foot unloading)
    support_xy: np.ndarray | None = None  # (k, 2) m, stance polygon for the hard CoM constraint
    ext_wrench_base: np.ndarray | None = None  # (6,) estimated external generalized force on the base coordinates


class WbcSolution(NamedTuple):
    qdd: np.ndarray  # (nv,) Pinocchio order
    forces_world_n: np.ndarray  # (n_c, 3)
    tau_pin: np.ndarray  # (n_joints,) joint torques, Pinocchio v order
    tau_nm: np.ndarray  # (n_joints,) joint torques, pedibench joint order
    contacts: tuple[int, ...]
    status: str
    problem: dict  # P, q, G, h, A, b (dense), M, nle, Jc and the row layouts, for checks and debugging


class _OsqpBackend:
    """OSQP through its own API: one instance per problem size, dense sparsity pattern, updated in place."""

    def __init__(self, eps: float):
        self.eps = eps
        self.solvers: dict[tuple[int, int], tuple] = {}

    def solve(self, P, q, A, l, u):  # noqa: E741
        import osqp
        import scipy.sparse as sp

        key = A.shape
        if key not in self.solvers:
            n = P.shape[0]
            iu = np.triu_indices(n)
            order = np.lexsort((iu[0], iu[1]))  # column-major order of the upper triangle, as CSC stores it
            rows, cols = iu[0][order], iu[1][order]
            # Dense patterns (explicit zeros kept) so later updates never change the sparsity.
            Pm = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
            Pm.data[:] = P[rows, cols]
            ar, ac = np.nonzero(np.ones(A.shape))
            Am = sp.csc_matrix((np.ones(len(ar)), (ar, ac)), shape=A.shape)
            Am.data[:] = A.T.ravel()  # CSC of a full matrix = column-major values
            s = osqp.OSQP()
            s.setup(
                Pm,
                q,
                Am,
                l,
                u,
                eps_abs=self.eps,
                eps_rel=self.eps,
                verbose=False,
                polishing=False,
                max_iter=4000,
                warm_starting=True,
                adaptive_rho=True,
            )
            self.solvers[key] = (s, rows, cols)
        else:
            s, rows, cols = self.solvers[key]
            s.update(Px=P[rows, cols], Ax=A.T.ravel(), q=q, l=l, u=u)
        res = s.solve(raise_error=False)
        status = res.info.status_val
        ok = status in (1, 2)  # solved, solved inaccurate
        return (res.x.copy() if ok else None), str(res.info.status)


class _Structure:
    """What stays fixed for one problem structure (contact count, which blocks): row layouts and DAQP's flags."""

    def __init__(self, ineq: list[Block], eq: list[Block]):
        self.ineq_layout = RowLayout.of(ineq)
        self.eq_layout = RowLayout.of(eq)
        self.n_in = self.ineq_layout.n_rows
        n = self.n_in + self.eq_layout.n_rows
        self.sense = np.zeros(n, dtype=c_int)  # rows are [inequalities; equalities], as DAQP stacks them
        self.sense[self.n_in :] = _DAQP_EQUALITY
        self.lower = np.full(n, -_DAQP_INF)


class WholeBodyQP:
    """Builds and solves the whole-body inverse-dynamics QP for one state.

    ``cost_terms`` and ``constraint_blocks`` list what the QP is made of; a subclass adds terms
    (``mpc_wbc.LocomotionQP``). ``data`` holds the Pinocchio quantities of the last build.
    """

    def __init__(self, robot: RobotModel, cfg: WbcConfig):
        if cfg.solver not in qpsolvers.available_solvers:
            raise UnknownNameError("QP solver", cfg.solver, installed_solvers())
        self.robot = robot
        self.cfg = cfg
        # The friction coefficient of the cones: the settings' until the controller sets its estimate
        # (``pedibench.baselines.friction_estimate``).
        self.mu = cfg.mu
        self.friction_sides = 4  # edges of the polygon inscribed in each cone (4: the axis-aligned pyramid)
        self.model = robot.pin_model
        self.data = self.model.createData()
        self.nv = self.model.nv
        self.base_frame = self.model.getFrameId("base")
        self.swing = robot.spec.swing_index
        self.q_lo = np.asarray(self.model.lowerPositionLimit[BASE_NQ:]).copy()  # joints: q order == v order
        self.q_hi = np.asarray(self.model.upperPositionLimit[BASE_NQ:]).copy()
        # Knees keep their nominal bend direction: a straight knee is singular, a flipped one is
        # a different leg. ANYmal C's knee range is +-9.42 rad in the URDF, so this is the limit that acts.
        for name in robot.spec.knee_joint_names:
            i = robot.joint_names.index(name)
            k = robot.pin_v_index[i] - BASE_NV
            if robot.nominal_joint_pos_rad[i] < 0:
                self.q_hi[k] = min(self.q_hi[k], -cfg.knee_min_bend_rad)
            else:
                self.q_lo[k] = max(self.q_lo[k], cfg.knee_min_bend_rad)
        self.q_hi_lo = np.stack([self.q_hi, self.q_lo])
        self.tau_max = np.minimum(np.asarray(self.model.effortLimit[BASE_NV:]), cfg.torque_limit_nm)
        self._a0 = np.zeros(self.nv)
        self._osqp = _OsqpBackend(cfg.osqp_eps) if cfg.solver == "osqp" else None
        self._x_prev: dict[int, np.ndarray] = {}
        self._structures: dict[tuple, _Structure] = {}
        self._layouts: dict[int, VariableLayout] = {}
        self._hessian_starts: dict[tuple, tuple[list, np.ndarray]] = {}
        self.built = False  # True once a QP was built: ``data`` holds a state's CoM and frames
        # The joints' passive torques the model includes (``drive_model``), None: ideal joints; set by the controller
        self.drive: JointDriveModel | None = None
        # Views into ``data``, which every build refreshes in place (each Pinocchio attribute read or
        # index costs 0.3-0.8 us): the (2,) CoM position, velocity and drift acceleration ground
        # projections, the base position, the free-flyer rotation (base to world), M, rnea's
        # torques, the centroidal map's linear rows and the mass (the live vector, read per build).
        d = self.data
        self.com_xy, self.vcom_xy, self.acom_xy = d.com[0][:2], d.vcom[0][:2], d.acom[0][:2]
        self._base_pos = d.oMf[self.base_frame].translation
        self._base_rotation = d.oMi[1].rotation
        self._M, self._tau, self._Ag_linear, self._mass = d.M, d.tau, d.Ag[:3], d.mass
        self._regularisation: dict[int, CostTerm] = {}  # per layout: the term depends on nothing else
        # (3, nv) Jacobian and (3,) drift of the swing foot that the last build's foot task used (None before)
        self.swing_kinematics: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ kinematics
    def _terms(self, q: np.ndarray, v: np.ndarray) -> None:
        m, d = self.model, self.data
        # What computeAllTerms gives, bit for bit (tests/test_wbc_tasks.py), from the algorithms
        # that compute only what the QP uses (no energies, no centroidal momentum rate, ...).
        # crba in the world convention leaves, besides M (both triangles), the joint Jacobians data.J
        # that the frame Jacobians read (computeJointJacobians' arithmetic) and data.Ag, whose linear
        # rows, mass x the CoM Jacobian, are computeCentroidalMap's: neither call is needed
        # (Pinocchio 3.8; tests/test_wbc_problem_speedups.py pins both against computeAllTerms).
        pin.crba(m, d, q, pin.Convention.WORLD)
        pin.rnea(m, d, q, v, self._a0)  # nonlinear effects: the torques at qdd = 0
        self.nle = self._tau.copy()
        if self.drive is not None:  # what the drives lose to damping and friction: the joints must add it
            self.nle[BASE_NV:] += self.drive.passive_torque_nm(v[BASE_NV:])
        pin.forwardKinematics(m, d, q, v, self._a0)  # drift accelerations (qdd = 0)
        pin.updateFramePlacements(m, d)
        pin.centerOfMass(m, d, pin.KinematicLevel.ACCELERATION, True)  # com, vcom, acom (drift) from the above
        # (2, nv) the Jacobian of com_xy, in the memory layout of Pinocchio's own (3, nv) column-major
        # Jcom: a BLAS product's rounding depends on the layout of its operands, not only on their values.
        jcom = np.empty((3, self.nv), order="F")
        np.divide(self._Ag_linear, self._mass[0], out=jcom)
        self.Jcom_xy = jcom[:2]

    def foot_jacobian(self, leg: int) -> np.ndarray:
        """(3, nv) world-aligned translational Jacobian of a foot at the last build's state."""
        return pin.getFrameJacobian(self.model, self.data, self.robot.foot_frame_ids[leg], LWA)[:3]

    def foot_drift(self, leg: int) -> np.ndarray:
        """(3,) ``Jdot v`` of a foot (its classical acceleration at qdd = 0)."""
        return pin.getFrameClassicalAcceleration(self.model, self.data, self.robot.foot_frame_ids[leg], LWA).linear

    def foot_position(self, leg: int) -> np.ndarray:
        return self.data.oMf[self.robot.foot_frame_ids[leg]].translation

    # ------------------------------------------------------------------ the QP
    def cost_terms(
        self, lay: VariableLayout, q: np.ndarray, v: np.ndarray, refs: TaskRefs, contacts: tuple[int, ...]
    ) -> list[CostTerm]:
        """The task terms of this state, in summation order."""
        cfg, d, nv = self.cfg, self.data, self.nv
        reg = self._regularisation.get(lay.nx)
        if reg is None:
            reg = self._regularisation[lay.nx] = regularisation_task(lay, cfg.w_qdd, cfg.w_force)
        terms = [reg]
        self.swing_kinematics = None
        if refs.swing_pos is not None:
            J, drift = self.foot_jacobian(self.swing), self.foot_drift(self.swing)
            self.swing_kinematics = (J, drift)
            terms.append(
                foot_position_task(
                    "swing_foot",
                    J,
                    self.foot_position(self.swing),
                    drift,
                    v,
                    refs.swing_pos,
                    refs.swing_vel,
                    refs.swing_acc,
                    cfg.foot_kp,
                    cfg.foot_kd,
                    cfg.w_foot,
                    err_max_m=cfg.foot_err_max_m,
                    fade_m=cfg.foot_fade_m,
                )
            )
        terms.append(
            com_xy_task(
                self.Jcom_xy,
                self.com_xy,
                self.vcom_xy,
                self.acom_xy,
                refs.com_xy,
                refs.com_vel_xy,
                cfg.com_kp,
                cfg.com_kd,
                cfg.w_com,
            )
        )
        jz = pin.getFrameJacobian(self.model, d, self.base_frame, LWA)[2]
        az = pin.getFrameClassicalAcceleration(self.model, d, self.base_frame, LWA).linear[2]
        z = self._base_pos[2]
        terms.append(base_height_task(jz, z, az, v, refs.base_z_m, cfg.base_z_kp, cfg.base_z_kd, cfg.w_base_z))
        terms.append(
            orientation_task(self._base_rotation, refs.rotation_ref, v[3:BASE_NV], cfg.ori_kp, cfg.ori_kd, cfg.w_ori)
        )
        terms.append(
            posture_task(q[BASE_NQ:], v[BASE_NV:nv], refs.posture_pin, cfg.posture_kp, cfg.posture_kd, cfg.w_posture)
        )
        return terms

    def constraint_blocks(
        self,
        lay: VariableLayout,
        q: np.ndarray,
        v: np.ndarray,
        refs: TaskRefs,
        contacts: tuple[int, ...],
        M: np.ndarray,
        nle: np.ndarray,
        Jc: np.ndarray,
        dc: np.ndarray,
    ) -> tuple[list[Block], list[Block]]:
        """(inequality blocks, equality blocks) of this state, in row order."""
        cfg = self.cfg
        ineq = [
            friction_block(lay, contacts, self.mu, cfg.f_min_n, cfg.f_max_n, refs.fz_max_n, self.friction_sides),
            torque_limits(lay, M, nle, Jc, self.tau_max),
            joint_limits(lay, q[BASE_NQ:], v[BASE_NV:], self.q_hi_lo, cfg.joint_limit_horizon_s, cfg.qdd_max_rad_s2),
        ]
        if refs.support_xy is not None:
            ineq.append(
                com_support(
                    lay,
                    self.Jcom_xy,
                    self.com_xy,
                    self.vcom_xy,
                    self.acom_xy,
                    refs.support_xy,
                    cfg.com_hard_margin_m,
                    cfg.com_hard_horizon_s,
                    cfg.com_hard_acc_max_m_s2,
                )
            )
        eq = [
            floating_base_dynamics(lay, M, nle, Jc, refs.ext_wrench_base),
            stance_feet_fixed(lay, Jc, dc, v, cfg.contact_kd),
        ]
        return ineq, eq

    def build(self, q: np.ndarray, v: np.ndarray, refs: TaskRefs, contacts: tuple[int, ...]) -> dict:
        """Dense QP ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b`` for state (q, v) in Pinocchio order.

        Also returns ``M`` (nv, nv), ``nle`` (nv,) and ``Jc`` (3 n_c, nv) for the torque read-out,
        the row layouts ``ineq_layout`` / ``eq_layout`` (named blocks of G and A) and, for the
        solver, ``rows`` = [G; A] with ``upper`` = [h; b].
        """
        nv, d = self.nv, self.data
        self._terms(q, v)
        self.built = True
        M = self._M.copy()
        h = self.nle
        nc = len(contacts)
        lay = self._layouts.get(nc) or self._layouts.setdefault(nc, VariableLayout(nv, nc))
        if nc:  # foot_jacobian / foot_drift of each contact, without the method calls
            m, frames = self.model, self.robot.foot_frame_ids
            jac, acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
            Jc = np.concatenate([jac(m, d, frames[i], LWA)[:3] for i in contacts])
            dc = np.concatenate([acc(m, d, frames[i], LWA).linear for i in contacts])
        else:
            Jc, dc = np.zeros((0, nv)), np.zeros(0)
        ineq, eq = self.constraint_blocks(lay, q, v, refs, contacts, M, h, Jc, dc)
        blocks = ineq + eq
        key = (nc, len(ineq), *[(b.name, len(b.d)) for b in blocks])
        st = self._structures.get(key)
        if st is None:
            st = self._structures[key] = _Structure(ineq, eq)
        rows = np.concatenate([b.C for b in blocks])  # [G; A]: inequalities, then equalities
        upper = np.concatenate([b.d for b in blocks])
        terms = self.cost_terms(lay, q, v, refs, contacts)
        # P starts from the selector tasks' constant diagonals, summed once per set of (cached,
        # read-only) diagonal arrays; the entry keeps those arrays alive, so their ids stay theirs
        key = (lay.nx, *[id(t.H) for t in terms if t.H is not None and t.H.ndim == 1])
        start = self._hessian_starts.get(key)
        if start is None:
            diagonals = [t.H for t in terms if t.H is not None and t.H.ndim == 1]
            P0 = np.zeros((lay.nx, lay.nx))
            add_diagonal_terms(P0, terms)
            start = self._hessian_starts[key] = (diagonals, P0)
        P = start[1].copy()
        qv = np.zeros(lay.nx)
        add_cost_terms(P, qv, terms, diagonals_added=True)
        n_in = st.n_in
        return {
            "P": P,
            "q": qv,
            "G": rows[:n_in],
            "h": upper[:n_in],
            "A": rows[n_in:],
            "b": upper[n_in:],
            "M": M,
            "nle": h,
            "Jc": Jc,
            "rows": rows,
            "upper": upper,
            "structure": st,
            "ineq_layout": st.ineq_layout,
            "eq_layout": st.eq_layout,
        }

    def _solve_problem(self, prob: dict, nc: int) -> tuple[np.ndarray | None, str]:
        solver = self.cfg.solver
        if self._osqp is not None:
            Aall = np.vstack([prob["A"], prob["G"]])
            lo = np.concatenate([prob["b"], np.full(len(prob["h"]), -np.inf)])
            up = np.concatenate([prob["b"], prob["h"]])
            return self._osqp.solve(prob["P"], prob["q"], Aall, lo, up)
        if solver == "daqp":
            # From scratch, not warm-started from the last x: on recorded episodes DAQP takes as many
            # iterations either way (median 1, max 6; in 73 % of the steps no inequality is active),
            # and its warm-start path costs ~2 us more (a second workspace, a scan of every row).
            # DAQP reads the sense flags and leaves them as they were (tests/test_wbc_problem_speedups.py).
            st = prob["structure"]
            x, _, exitflag, _ = daqp.solve(prob["P"], prob["q"], prob["rows"], prob["upper"], st.lower, st.sense)
            return (x if exitflag > 0 else None), ("solved" if exitflag > 0 else f"failed (exitflag {exitflag})")
        init = self._x_prev.get(nc)
        with warnings.catch_warnings():  # clarabel wants sparse input; the conversion is part of its cost
            warnings.simplefilter("ignore", SparseConversionWarning)
            x = qpsolvers.solve_qp(
                prob["P"],
                prob["q"],
                prob["G"],
                prob["h"],
                prob["A"],
                prob["b"],
                solver=solver,
                initvals=init,
                **_SOLVER_SETTINGS.get(solver, {}),
            )
        return x, ("solved" if x is not None else "failed")

    def solve(self, q: np.ndarray, v: np.ndarray, refs: TaskRefs, contacts: tuple[int, ...]) -> WbcSolution:
        """Solve for one state; raises ``QPFailure`` (with the problem) if the solver fails."""
        prob = self.build(q, v, refs, contacts)
        nc = len(contacts)
        try:
            x, status = self._solve_problem(prob, nc)
        except Exception as exc:  # noqa: BLE001 - any solver error becomes a QPFailure
            x, status = None, f"{type(exc).__name__}: {exc}"
        if x is None or not math.isfinite(x @ x):  # NaN or inf anywhere (|x| is far below overflow)
            raise QPFailure(self.cfg.solver, status, problem=prob, solution=x)
        self._x_prev[nc] = x
        qdd = x[: self.nv]
        f = x[self.nv :]
        tau_full = prob["M"] @ qdd
        tau_full += prob["nle"]
        tau_full -= prob["Jc"].T @ f
        tau_pin = tau_full[BASE_NV:]
        tau_nm = self.robot.joints_from_pin_v(tau_full)
        return WbcSolution(qdd, f.reshape(nc, 3), tau_pin, tau_nm, contacts, status, prob)


def joint_vector_pin(robot: RobotModel, joint_values: np.ndarray) -> np.ndarray:
    """(n_joints,) a joint vector in pedibench order, re-ordered to Pinocchio's v order (minus the base)."""
    out = np.zeros(robot.spec.n_joints)
    out[robot.pin_v_index - BASE_NV] = joint_values
    return out


__all__ = [
    "QP_SOLVERS",
    "TaskRefs",
    "WbcSolution",
    "WholeBodyQP",
    "installed_solvers",
    "joint_vector_pin",
]
