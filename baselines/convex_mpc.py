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
contacts. The QP is
solved through qpsolvers (daqp by default); a failed solve raises
``MpcFailure`` with the problem attached.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import qpsolvers

from pedibench.core.errors import QPFailure, UnknownNameError

N_STATE = 13
GRAVITY_M_S2 = 9.81
_SOLVER_SETTINGS: dict[str, dict] = {"proxqp": {"eps_abs": 1e-6}}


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
        cols: list[tuple[int, int]] = [(k, i) for k in range(N) for i in range(n_legs) if contact[k, i]]
        nu = 3 * len(cols)
        col_of = {ki: 3 * j for j, ki in enumerate(cols)}
        Sx = np.zeros((N * N_STATE, N_STATE))
        Su = np.zeros((N * N_STATE, nu))
        prev_x = np.eye(N_STATE)
        prev_u = np.zeros((N_STATE, nu))
        for k in range(N):
            Ad, Bd = self.discrete_dynamics(float(x_ref[k, 2]), feet_rel_m[k])
            rows = slice(k * N_STATE, (k + 1) * N_STATE)
            prev_x = Ad @ prev_x
            prev_u = Ad @ prev_u
            for i in range(n_legs):
                if contact[k, i]:
                    c = col_of[(k, i)]
                    prev_u[:, c : c + 3] += Bd[:, 3 * i : 3 * i + 3]
            Sx[rows] = prev_x
            Su[rows] = prev_u
        w = np.tile(cfg.state_weights, N)
        err0 = Sx @ x0 - x_ref.ravel()
        WSu = Su * w[:, None]
        # forces regularised toward the weight shared evenly by the step's contacts (not toward zero,
        # which would unload the last steps of the horizon, where a force barely moves the state)
        f_nom = np.zeros(nu)
        for j, (k, _) in enumerate(cols):
            f_nom[3 * j + 2] = self.mass_kg * x0[12] / contact[k].sum()
        P = Su.T @ WSu + cfg.force_weight * np.eye(nu)
        q = WSu.T @ err0 - cfg.force_weight * f_nom
        # friction pyramid rows per contact: +-f_x - mu f_z <= 0, +-f_y - mu f_z <= 0
        nc = len(cols)
        G = np.zeros((4 * nc, nu))
        for j in range(nc):
            c, r = 3 * j, 4 * j
            G[r, c], G[r + 1, c] = 1.0, -1.0
            G[r + 2, c + 1], G[r + 3, c + 1] = 1.0, -1.0
            G[r : r + 4, c + 2] = -cfg.mu
        h = np.zeros(4 * nc)
        lb = np.tile([-np.inf, -np.inf, cfg.f_min_n], nc)
        ub = np.tile([np.inf, np.inf, cfg.f_max_n], nc)
        # finite bounds for solvers that dislike infinities: friction already bounds f_x, f_y
        lb[0::3] = lb[1::3] = -cfg.mu * cfg.f_max_n
        ub[0::3] = ub[1::3] = cfg.mu * cfg.f_max_n
        problem = {"P": P, "q": q, "G": G, "h": h, "lb": lb, "ub": ub, "cols": cols}
        self.last_problem = problem
        U = self._solve_qp(problem)
        if U is None or not np.all(np.isfinite(U)):
            raise MpcFailure(cfg.solver, "no finite solution", problem=problem, solution=U)
        forces = np.zeros((N, n_legs, 3))
        for j, (k, i) in enumerate(cols):
            forces[k, i] = U[3 * j : 3 * j + 3]
        X = (Sx @ x0 + Su @ U).reshape(N, N_STATE)
        self.n_solves += 1
        return MpcSolution(forces, X, time.perf_counter() - t0, "solved")

    def _solve_qp(self, problem: dict) -> np.ndarray | None:
        if problem["P"].shape[0] == 0:
            return np.zeros(0)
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
