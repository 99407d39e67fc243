"""Convex model-predictive control of ground reaction forces on a single rigid body.

Di Carlo et al. 2018 ("Dynamic Locomotion in the MIT Cheetah 3 Through Convex
Model-Predictive Control"): the robot is one rigid body of mass ``m`` and
body-frame inertia ``I_b``; the inputs are the world-frame forces of the feet.
State (13,): roll, pitch, yaw (rad), CoM position (m, world), angular velocity
(rad/s, world), CoM velocity (m/s, world) and the constant ``g`` (m/s^2), so
gravity is linear in the state. With small roll and pitch the dynamics are
linear at each step k of the horizon, given that step's reference yaw ``psi_k``
and foot positions ``r_i`` relative to the CoM::

    d(rpy)/dt = Rz(psi_k)^T w
    d(p)/dt   = v
    d(w)/dt   = I_w^-1 sum_i r_i x f_i,    I_w = Rz(psi_k) I_b Rz(psi_k)^T
    d(v)/dt   = sum_i f_i / m - g e_z

Discretisation is exact zero-order hold (the continuous matrix is nilpotent:
``A^3 = 0``). The horizon is condensed (``X = S_x x0 + S_u U``) into one dense
QP over the forces of the feet in contact at each step; a foot that the gait
schedule marks as not in contact at a step has no force variables there, which
is exactly its zero-force bound. Constraints: friction pyramids
``|f_x|, |f_y| <= mu f_z`` and ``f_min <= f_z <= f_max`` per contact. The cost is the weighted state error plus
``force_weight |f - f_nom|^2``, ``f_nom`` the weight shared evenly by the step's
contacts. The condensation is in closed form (``ConvexMpc._condense``: the products of the
step matrices reduce to running sums), and the QP goes to DAQP directly (the default; other solvers
through qpsolvers); a failed solve raises ``MpcFailure`` with the problem attached.
"""

from __future__ import annotations

import time
from ctypes import c_int
from dataclasses import dataclass

import numpy as np
import qpsolvers

from pedibench.core.errors import QPFailure, UnknownNameError

try:  # DAQP is called directly when installed (qpsolvers lists it then too)
    import daqp
except ImportError:  # pragma: no cover - qpsolvers then lists the solvers there are
    daqp = None

N_STATE = 13
GRAVITY_M_S2 = 9.81
_SOLVER_SETTINGS: dict[str, dict] = {"proxqp": {"eps_abs": 1e-6}}
_DAQP_INF = 1e30  # DAQP's "no bound"


class MpcFailure(QPFailure):
    """The MPC's QP could not be solved (``problem`` holds P, q, G, h, lb, ub)."""


@dataclass(frozen=True)
class MpcConfig:
    """Horizon, limits and weights of the convex MPC.

    Weights are per state component (roll, pitch, yaw; x, y, z; w_x, w_y, w_z;
    v_x, v_y, v_z), dimensionless relative to ``force_weight`` (per N^2).
    """

    horizon_steps: int = 10
    dt_s: float = 0.04
    mu: float = 0.6
    f_min_n: float = 5.0
    f_max_n: float = 600.0
    weight_rpy: tuple[float, float, float] = (25.0, 25.0, 10.0)
    weight_pos: tuple[float, float, float] = (20.0, 20.0, 100.0)
    weight_angvel: tuple[float, float, float] = (1.0, 1.0, 0.3)
    weight_linvel: tuple[float, float, float] = (2.0, 2.0, 1.0)
    force_weight: float = 1e-5
    solver: str = "daqp"

    def __post_init__(self):
        if self.horizon_steps < 1 or self.dt_s <= 0:
            raise ValueError(f"MPC horizon {self.horizon_steps} x {self.dt_s} s must be positive")
        if self.solver not in qpsolvers.available_solvers:
            raise UnknownNameError("QP solver", self.solver, qpsolvers.available_solvers)

    @property
    def state_weights(self) -> np.ndarray:
        """(13,) diagonal of the state cost (the constant g entry has weight 0)."""
        return np.array([*self.weight_rpy, *self.weight_pos, *self.weight_angvel, *self.weight_linvel, 0.0])


@dataclass(frozen=True)
class MpcSolution:
    """Forces (N, n_legs, 3) N in the world frame (zero where a foot is not in contact)."""

    forces_world_n: np.ndarray
    predicted_states: np.ndarray  # (N, 13) the model's prediction under these forces
    solve_time_s: float  # build + solve
    status: str

    @property
    def first_forces_n(self) -> np.ndarray:
        """(n_legs, 3) the forces to apply now."""
        return self.forces_world_n[0]


def srb_state(
    rpy_rad: np.ndarray, com_world_m: np.ndarray, angvel_world_rad_s: np.ndarray, com_vel_world_m_s: np.ndarray
) -> np.ndarray:
    """(13,) MPC state from its parts (the last entry is g)."""
    return np.concatenate([rpy_rad, com_world_m, angvel_world_rad_s, com_vel_world_m_s, [GRAVITY_M_S2]])


def rpy_from_rotation(R: np.ndarray) -> np.ndarray:
    """(3,) roll, pitch, yaw (ZYX convention) of a rotation matrix."""
    pitch = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class ConvexMpc:
    """The condensed single-rigid-body force MPC for one robot (mass and body inertia)."""

    def __init__(self, mass_kg: float, inertia_body_kg_m2: np.ndarray, cfg: MpcConfig | None = None):
        self.cfg = cfg or MpcConfig()
        self.mass_kg = float(mass_kg)
        self.inertia_body = np.asarray(inertia_body_kg_m2, float).reshape(3, 3)
        self._inertia_inv = np.linalg.inv(self.inertia_body)
        self._constraint_cache: dict[int, tuple] = {}  # per contact count: G, h, bounds, DAQP's arrays
        self.n_solves = 0
        self.last_problem: dict | None = None

    def discrete_dynamics(self, yaw_rad: float, feet_rel_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH ``(A_d (13, 13), B_d (13, 3 n_legs))`` for one step at yaw ``yaw_rad``.

        ``feet_rel_m`` (n_legs, 3): foot positions minus the CoM, world frame.
        """
        dt = self.cfg.dt_s
        Rz = _rz(yaw_rad)
        Iw_inv = np.linalg.inv(Rz @ self.inertia_body @ Rz.T)
        A = np.zeros((N_STATE, N_STATE))
        A[0:3, 6:9] = Rz.T
        A[3:6, 9:12] = np.eye(3)
        A[11, 12] = -1.0
        n = len(feet_rel_m)
        B = np.zeros((N_STATE, 3 * n))
        for i, r in enumerate(feet_rel_m):
            B[6:9, 3 * i : 3 * i + 3] = Iw_inv @ _skew(r)
            B[9:12, 3 * i : 3 * i + 3] = np.eye(3) / self.mass_kg
        A2 = A @ A  # A^3 = 0
        Ad = np.eye(N_STATE) + A * dt + A2 * (dt * dt / 2)
        Bd = (np.eye(N_STATE) * dt + A * (dt * dt / 2) + A2 * (dt**3 / 6)) @ B
        return Ad, Bd

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, feet_rel_m: np.ndarray, contact: np.ndarray) -> MpcSolution:
        """Forces over the horizon.

        Args:
            x0: (13,) current state (``srb_state``).
            x_ref: (N, 13) reference states for steps 1..N.
            feet_rel_m: (N, n_legs, 3) foot positions relative to the CoM at each step, world frame.
            contact: (N, n_legs) bool contact schedule.

        Raises ``MpcFailure`` if the solver fails or returns non-finite forces.
        """
        t0 = time.perf_counter()
        cfg = self.cfg
        N = cfg.horizon_steps
        contact = np.asarray(contact, bool)
        n_legs = contact.shape[1]
        if x_ref.shape != (N, N_STATE) or feet_rel_m.shape != (N, n_legs, 3) or contact.shape[0] != N:
            raise ValueError(
                f"MPC inputs: x_ref {x_ref.shape}, feet {feet_rel_m.shape}, contact {contact.shape}; horizon {N}"
            )
        # variable layout: the forces of the feet in contact, step by step
        ks, legs = np.nonzero(contact)  # row-major: step by step, legs in order within a step
        cols: list[tuple[int, int]] = list(zip(ks.tolist(), legs.tolist(), strict=True))
        nc = len(cols)
        nu = 3 * nc
        free, Su = self._condense(x0, x_ref, feet_rel_m, ks, legs)
        w = np.tile(cfg.state_weights, N)
        err0 = free.ravel() - x_ref.ravel()
        WSu = Su * w[:, None]
        # forces regularised toward the weight shared evenly by the step's contacts (not toward zero,
        # which would unload the last steps of the horizon, where a force barely moves the state)
        f_nom = np.zeros(nu)
        f_nom[2::3] = self.mass_kg * x0[12] / contact.sum(axis=1)[ks]
        P = Su.T @ WSu
        P.flat[:: nu + 1] += cfg.force_weight
        q = WSu.T @ err0 - cfg.force_weight * f_nom
        G, h, lb, ub = self._constraints(nc)
        problem = {"P": P, "q": q, "G": G, "h": h, "lb": lb, "ub": ub, "cols": cols}
        self.last_problem = problem
        U = self._solve_qp(problem)
        if U is None or not np.all(np.isfinite(U)):
            raise MpcFailure(cfg.solver, "no finite solution", problem=problem, solution=U)
        forces = np.zeros((N, n_legs, 3))
        forces[ks, legs] = U.reshape(nc, 3)
        X = free + (Su @ U).reshape(N, N_STATE)
        self.n_solves += 1
        return MpcSolution(forces, X, time.perf_counter() - t0, "solved")

    def _condense(
        self, x0: np.ndarray, x_ref: np.ndarray, feet_rel_m: np.ndarray, ks: np.ndarray, legs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The condensed horizon, in closed form: ``free`` (N, 13), the states without forces, and ``S_u``
        (13 N, 3 n_c), the states' response to the contact forces ``(ks[c], legs[c])``.

        ``A_d = I + dt A + dt^2/2 A^2`` only adds ``dt Rz^T w`` to the angles, ``dt v`` to the position and
        gravity to ``p_z``, ``v_z``, so a product ``A_d(k) ... A_d(j+1)`` is the identity plus
        ``dt sum_{m=j+1..k} Rz_m^T`` (angles from w) and ``(k - j) dt`` (position from v): a force at step j
        reaches step k >= j through these sums, with no matrix products along the horizon
        (``discrete_dynamics`` is the step-by-step form; tests/test_convex_mpc.py checks they agree).
        """
        N, dt = self.cfg.horizon_steps, self.cfg.dt_s
        c, s = np.cos(x_ref[:, 2]), np.sin(x_ref[:, 2])
        RzT = np.zeros((N, 3, 3))  # Rz(yaw_k)^T
        RzT[:, 0, 0], RzT[:, 0, 1], RzT[:, 1, 0], RzT[:, 1, 1], RzT[:, 2, 2] = c, s, -s, c, 1.0
        cum = np.cumsum(RzT, axis=0)  # (N, 3, 3): sum_{m <= k} Rz_m^T
        # the free response x_{k+1} = A_d(k) x_k: w and v stay, except v_z, which gravity lowers by dt g a step
        x0 = np.asarray(x0, float)
        g, n1 = x0[12], np.arange(1.0, N + 1.0)  # n1: steps taken, k + 1
        free = np.tile(x0, (N, 1))
        free[:, 0:3] += dt * (cum @ x0[6:9])
        free[:, 3:6] += dt * n1[:, None] * x0[9:12]
        free[:, 5] -= 0.5 * dt * dt * g * n1 * n1
        free[:, 11] -= dt * g * n1
        # per contact c (step j = ks[c]): the angular acceleration per newton, I_w^-1 [r]_x (3, 3)
        nc = len(ks)
        r = feet_rel_m[ks, legs]  # (nc, 3)
        skew = np.zeros((nc, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
        skew[:, 1, 0], skew[:, 2, 0], skew[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
        RzT_j = RzT[ks]
        Iw_inv = RzT_j.transpose(0, 2, 1) @ self._inertia_inv @ RzT_j  # Rz I_b^-1 Rz^T
        Bw = Iw_inv @ skew  # (nc, 3, 3)
        steps = np.arange(N)
        after = (steps[:, None] >= ks[None, :]).astype(float)  # (N, nc): step k feels the force of step j <= k
        n_after = after * (steps[:, None] - ks[None, :])
        # angles: dt^2/2 Rz_j^T Bw (the step itself) + dt^2 (sum_{m=j+1..k} Rz_m^T) Bw (the steps after)
        Bw_rows = Bw.transpose(1, 0, 2)  # (3, nc, 3): state row, contact, force component
        cum_Bw = (cum.reshape(3 * N, 3) @ Bw_rows.reshape(3, 3 * nc)).reshape(N, 3, nc, 3)  # cum_k Bw_c, one GEMM
        own = ((0.5 * dt * dt) * (RzT_j @ Bw) - (dt * dt) * (cum[ks] @ Bw)).transpose(1, 0, 2)  # (3, nc, 3)
        mask = after[:, None, :, None]
        su = np.zeros((N, N_STATE, nc, 3))  # step, state row, contact, force component: S_u's layout
        su[:, 0:3] = ((dt * dt) * cum_Bw + own[None]) * mask
        inv_m = 1.0 / self.mass_kg
        diag = np.arange(3)
        su[:, 3 + diag, :, diag] = (0.5 * dt * dt + dt * dt * n_after) * after * inv_m  # (N, nc) on each axis
        su[:, 6:9] = (dt * Bw_rows)[None] * mask
        su[:, 9 + diag, :, diag] = dt * inv_m * after
        return free, su.reshape(N * N_STATE, 3 * len(ks))

    def _constraints(self, nc: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Friction rows ``G f <= h`` and the force bounds of ``nc`` contacts (built once per count)."""
        cached = self._constraint_cache.get(nc)
        if cached is None:
            cfg = self.cfg
            # friction pyramid rows per contact: +-f_x - mu f_z <= 0, +-f_y - mu f_z <= 0
            block = np.array([[1.0, 0.0, -cfg.mu], [-1.0, 0.0, -cfg.mu], [0.0, 1.0, -cfg.mu], [0.0, -1.0, -cfg.mu]])
            G = np.kron(np.eye(nc), block)
            h = np.zeros(4 * nc)
            # finite bounds for solvers that dislike infinities: friction already bounds f_x, f_y
            lb = np.tile([-cfg.mu * cfg.f_max_n, -cfg.mu * cfg.f_max_n, cfg.f_min_n], nc)
            ub = np.tile([cfg.mu * cfg.f_max_n, cfg.mu * cfg.f_max_n, cfg.f_max_n], nc)
            # DAQP's form: the first 3 nc bounds are on the variables, the rest on G's rows
            daqp_upper = np.concatenate([ub, h])
            daqp_lower = np.concatenate([lb, np.full(4 * nc, -_DAQP_INF)])
            sense = np.zeros(7 * nc, dtype=c_int)
            cached = self._constraint_cache[nc] = (G, h, lb, ub, daqp_upper, daqp_lower, sense)
        return cached[:4]

    def _solve_qp(self, problem: dict) -> np.ndarray | None:
        if problem["P"].shape[0] == 0:
            return np.zeros(0)
        if self.cfg.solver == "daqp" and daqp is not None:
            # DAQP directly, as qpsolvers would call it, without its per-call checks and copies
            _, _, _, _, upper, lower, sense = self._constraint_cache[len(problem["cols"])]
            x, _, exitflag, _ = daqp.solve(problem["P"], problem["q"], problem["G"], upper, lower, sense)
            if exitflag <= 0:
                raise MpcFailure("daqp", f"failed (exitflag {exitflag})", problem=problem)
            return x
        try:
            return qpsolvers.solve_qp(
                problem["P"],
                problem["q"],
                problem["G"],
                problem["h"],
                lb=problem["lb"],
                ub=problem["ub"],
                solver=self.cfg.solver,
                **_SOLVER_SETTINGS.get(self.cfg.solver, {}),
            )
        except Exception as exc:  # noqa: BLE001 - any solver error becomes an MpcFailure
            raise MpcFailure(self.cfg.solver, f"{type(exc).__name__}: {exc}", problem=problem) from exc
