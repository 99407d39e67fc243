"""Terms of the whole-body inverse-dynamics QP: task cost terms and constraint blocks.

Decision variables ``x = [qdd (nv), f (3 n_c)]`` (``VariableLayout``): the free-flyer and joint
accelerations in Pinocchio's v order (base twist in the base frame) and the world-frame forces of
the ``n_c`` contact feet.

- A **task** is a small function of the state that returns its ``CostTerm``: the cost
  ``1/2 x_c' H x_c + g' x_c`` over the columns ``x_c = x[cols]``. Least-squares tasks on an
  acceleration, ``w |J qdd + drift - a_des|^2``, give ``H = w J'J`` and ``g = -w J'(a_des - drift)``.
  Selector tasks (orientation, posture, regularisation) weigh a fixed set of variables: their ``H``
  is a constant diagonal, given as a vector.
- A **constraint block** returns its named rows (``Block``): ``C x <= d`` for inequalities,
  ``C x = d`` for equalities. A ``C`` that does not depend on the state (friction pyramids,
  joint-limit selectors) is built once per problem size and shared, read-only; only its bounds are
  per state. Row offsets come from the block sizes (``RowLayout``), never typed in.

Everything here is plain arrays in, arrays out: ``pedibench.baselines.wbc_problem.WholeBodyQP``
computes the kinematics with Pinocchio and composes these functions (so do ``wbc_qp`` and
``mpc_wbc``). The arithmetic of each term is written in the order the controllers' reference
results were computed with: changing it changes their torques in the last bits.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

BASE_NV = 6  # free-flyer velocity coordinates (linear, angular) ahead of the joints in Pinocchio's v
BASE_NQ = 7  # free-flyer position coordinates (position, quaternion) ahead of the joints in Pinocchio's q


@dataclass(frozen=True)
class VariableLayout:
    """Columns of ``x = [qdd (nv), f (3 n_contacts)]``."""

    nv: int
    n_contacts: int
    nx: int = field(init=False)  # nv + 3 n_contacts

    def __post_init__(self):
        object.__setattr__(self, "nx", self.nv + 3 * self.n_contacts)

    @property
    def qdd(self) -> slice:
        return slice(0, self.nv)

    @property
    def base_angular(self) -> slice:
        """Base angular acceleration (base frame): qdd[3:6]."""
        return slice(3, BASE_NV)

    @property
    def joints(self) -> slice:
        return slice(BASE_NV, self.nv)

    @property
    def forces(self) -> slice:
        return slice(self.nv, self.nx)

    def force(self, k: int) -> slice:
        """The (3,) world-frame force of the ``k``-th contact (index into the contact tuple)."""
        return slice(self.nv + 3 * k, self.nv + 3 * k + 3)


class CostTerm(NamedTuple):
    """``1/2 x[cols]' H x[cols] + g' x[cols]``; ``H`` (k, k), or (k,) for a constant diagonal; either may be None."""

    name: str
    cols: slice
    H: np.ndarray | None
    g: np.ndarray | None


class Block(NamedTuple):
    """Named constraint rows ``C x <= d`` (inequality) or ``C x = d`` (equality); ``C`` (k, nx), ``d`` (k,)."""

    name: str
    C: np.ndarray
    d: np.ndarray


class RowLayout:
    """Row offsets of named blocks stacked in order, computed from their sizes."""

    def __init__(self, sizes: Sequence[tuple[str, int]]):
        self.names = tuple(name for name, _ in sizes)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"duplicate constraint block names in {self.names}")
        self.sizes = tuple(int(n) for _, n in sizes)
        self.offsets = tuple(int(o) for o in np.cumsum((0, *self.sizes))[:-1])
        self.n_rows = int(sum(self.sizes))

    @classmethod
    def of(cls, blocks: Sequence[Block]) -> RowLayout:
        return cls([(b.name, len(b.d)) for b in blocks])

    def rows(self, name: str) -> slice:
        i = self.names.index(name)
        return slice(self.offsets[i], self.offsets[i] + self.sizes[i])

    def __contains__(self, name: str) -> bool:
        return name in self.names


# ---------------------------------------------------------------------------------------------- tasks
def foot_position_task(
    name: str,
    J: np.ndarray,
    p: np.ndarray,
    drift: np.ndarray,
    v: np.ndarray,
    pos_ref: np.ndarray,
    vel_ref: np.ndarray,
    acc_ref: np.ndarray,
    kp: float,
    kd: float,
    w: float,
    err_max_m: float | None = None,
    fade_m: float | None = None,
) -> CostTerm:
    """Foot acceleration toward ``acc_ref + kp (pos_ref - p) + kd (vel_ref - J v)``, world frame.

    ``J`` (3, nv) translational Jacobian, ``p`` (3,) m position, ``drift`` (3,) its ``Jdot v``.
    ``err_max_m`` saturates the position error (a far target would ask huge accelerations);
    ``fade_m``: beyond this error the weight fades as ``(fade / error)^2``, so a foot chasing what it
    cannot reach gives way to the balance tasks.
    """
    # the 3-vector arithmetic on Python floats, each component as numpy computes it (the norm as a 3-vector's
    # dot, tests/test_wbc_float_paths.py); the products with J stay numpy's
    (rx, ry, rz), (px, py, pz) = _floats(pos_ref), _floats(p)
    ex, ey, ez = rx - px, ry - py, rz - pz
    if err_max_m is not None or fade_m is not None:
        n = math.sqrt(ex * ex + ey * ey + ez * ez)
        if err_max_m is not None and n > err_max_m:
            k = err_max_m / n
            ex, ey, ez = ex * k, ey * k, ez * k
        if fade_m is not None:
            w = w * min(1.0, (fade_m / n) ** 2) if n > 0 else w
    parts = zip(_floats(acc_ref), (ex, ey, ez), _floats(vel_ref), (J @ v).tolist(), _floats(drift), strict=True)
    a_des = np.array([a + kp * e + kd * (vr - j) - dr for a, e, vr, j, dr in parts])
    H = J.T @ J
    H *= w
    g = J.T @ a_des
    g *= -w
    return CostTerm(name, slice(0, J.shape[1]), H, g)


def com_xy_task(
    J_xy: np.ndarray,
    com_xy: np.ndarray,
    vcom_xy: np.ndarray,
    drift_xy: np.ndarray,
    com_ref_xy: np.ndarray,
    vel_ref_xy: np.ndarray,
    kp: float,
    kd: float,
    w: float,
) -> CostTerm:
    """Ground projection of the CoM: acceleration ``kp (ref - c) + kd (v_ref - cd)``; ``J_xy`` (2, nv)."""
    # on Python floats, each component as the array form computes it: ((kp (ref - c)) + (kd (v_ref - cd))) - drift
    a = np.array(
        [
            kp * (r - c) + kd * (vr - vc) - dr
            for r, c, vr, vc, dr in zip(
                _floats(com_ref_xy), _floats(com_xy), _floats(vel_ref_xy), _floats(vcom_xy), _floats(drift_xy),
                strict=True,
            )
        ]
    )  # fmt: skip
    H = J_xy.T @ J_xy
    H *= w
    g = J_xy.T @ a
    g *= -w
    return CostTerm("com", slice(0, J_xy.shape[1]), H, g)


def base_height_task(
    jz: np.ndarray, z_m: float, drift_z: float, v: np.ndarray, z_ref_m: float, kp: float, kd: float, w: float
) -> CostTerm:
    """Base height (world z): ``jz`` (nv,) the z row of the base Jacobian, ``drift_z`` its ``Jdot v``."""
    a_z = kp * (z_ref_m - z_m) - kd * (jz @ v) - drift_z
    H = jz[:, None] * jz[None, :]  # np.outer(jz, jz), without its wrapper
    H *= w
    return CostTerm("base_height", slice(0, len(jz)), H, (-(w * a_z)) * jz)


def orientation_task(
    rotation_base_to_world: np.ndarray,
    rotation_ref: np.ndarray,
    angvel_base: np.ndarray,
    kp: float,
    kd: float,
    w: float,
) -> CostTerm:
    """Base orientation toward ``rotation_ref``: a selector task on qdd[3:6] (local angular acceleration, no drift)."""
    e_rot = pin.log3(rotation_base_to_world.T @ rotation_ref)
    nw = -w
    g = np.array([nw * (kp * e - kd * a) for e, a in zip(e_rot.tolist(), _floats(angvel_base), strict=True)])
    return CostTerm("orientation", slice(3, BASE_NV), _const_diag(3, w), g)


def posture_task(
    joint_pos_pin: np.ndarray, joint_vel_pin: np.ndarray, posture_ref_pin: np.ndarray, kp: float, kd: float, w: float
) -> CostTerm:
    """Joint posture PD (Pinocchio v order, rad): a selector task on the joint accelerations."""
    nj = len(joint_pos_pin)
    g = kp * (posture_ref_pin - joint_pos_pin)
    g -= kd * joint_vel_pin
    g *= -w
    return CostTerm("posture", slice(BASE_NV, BASE_NV + nj), _const_diag(nj, w), g)


def regularisation_task(lay: VariableLayout, w_qdd: float, w_force: float) -> CostTerm:
    """Small weights on every acceleration and force, so the Hessian is positive definite."""
    return CostTerm("regularisation", slice(0, lay.nx), _reg_diag(lay.nv, lay.n_contacts, w_qdd, w_force), None)


def force_tracking_task(lay: VariableLayout, forces_ref_n: np.ndarray, w: float) -> CostTerm:
    """``w |f - f_ref|^2`` on the contact forces; ``forces_ref_n`` (n_c, 3) N world frame, in contact order."""
    n = 3 * lay.n_contacts
    return CostTerm("force_tracking", lay.forces, w * np.eye(n), (-w) * np.asarray(forces_ref_n).reshape(n))


def _floats(x) -> list[float]:
    """A small vector's components as Python floats (their float64 values)."""
    return x.tolist() if type(x) is np.ndarray and x.dtype == np.float64 else np.asarray(x, float).tolist()


@functools.lru_cache(maxsize=64)
def _const_diag(n: int, w: float) -> np.ndarray:
    out = np.full(n, w)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=64)
def _reg_diag(nv: int, nc: int, w_qdd: float, w_force: float) -> np.ndarray:
    out = np.empty(nv + 3 * nc)
    out[:nv] = w_qdd
    out[nv:] = w_force
    out.setflags(write=False)
    return out


# ---------------------------------------------------------------------------------- equality blocks
def floating_base_dynamics(
    lay: VariableLayout, M: np.ndarray, nle: np.ndarray, Jc: np.ndarray, ext_wrench_base: np.ndarray | None
) -> Block:
    """The unactuated rows of ``M qdd + h = S' tau + J_c' f (+ w_ext)``: ``M_b qdd - J_cb' f = w_ext - h_b``."""
    C = np.empty((BASE_NV, lay.nx))
    C[:, : lay.nv] = M[:BASE_NV]
    np.negative(Jc[:, :BASE_NV].T, out=C[:, lay.nv :])
    d = -nle[:BASE_NV] if ext_wrench_base is None else ext_wrench_base - nle[:BASE_NV]
    return Block("dynamics", C, d)


def stance_feet_fixed(
    lay: VariableLayout, Jc: np.ndarray, drift: np.ndarray, v: np.ndarray, damping_1_s: float = 0.0
) -> Block:
    """Contact feet do not accelerate: ``J_c qdd = -Jdot_c v`` (optionally ``- kd J_c v``, damping their velocity)."""
    C = np.empty((3 * lay.n_contacts, lay.nx))
    C[:, : lay.nv] = Jc
    C[:, lay.nv :] = 0.0
    d = -drift - damping_1_s * (Jc @ v) if damping_1_s else -drift
    return Block("contact", C, d)


# -------------------------------------------------------------------------------- inequality blocks
@functools.lru_cache(maxsize=64)
def _friction_rows(nv: int, nc: int, mu_inner: float) -> np.ndarray:
    nx = nv + 3 * nc
    C = np.zeros((6 * nc, nx))
    for k in range(nc):
        c, r = nv + 3 * k, 6 * k
        C[r, c], C[r, c + 2] = 1.0, -mu_inner
        C[r + 1, c], C[r + 1, c + 2] = -1.0, -mu_inner
        C[r + 2, c + 1], C[r + 2, c + 2] = 1.0, -mu_inner
        C[r + 3, c + 1], C[r + 3, c + 2] = -1.0, -mu_inner
        C[r + 4, c + 2] = -1.0
        C[r + 5, c + 2] = 1.0
    C.setflags(write=False)
    return C


@functools.lru_cache(maxsize=64)
def _polygon_friction_rows(nv: int, nc: int, mu: float, sides: int) -> np.ndarray:
    """``sides`` edges per contact, ``n_k . f_t <= mu cos(pi / sides) f_z`` (the polygon inscribed in the cone,
    edge normals at ``2 pi k / sides``), then ``-f_z <= ...`` and ``f_z <= ...``: ``sides + 2`` rows per contact."""
    nx, m = nv + 3 * nc, sides + 2
    C = np.zeros((m * nc, nx))
    ang = 2.0 * np.pi * np.arange(sides) / sides
    inner = mu * math.cos(math.pi / sides)
    for k in range(nc):
        c, r = nv + 3 * k, m * k
        C[r : r + sides, c] = np.cos(ang)
        C[r : r + sides, c + 1] = np.sin(ang)
        C[r : r + sides, c + 2] = -inner
        C[r + sides, c + 2] = -1.0
        C[r + sides + 1, c + 2] = 1.0
    C.setflags(write=False)
    return C


@functools.lru_cache(maxsize=64)
def _normal_force_bounds(nc: int, f_min_n: float, f_max_n: float, rows_per_contact: int = 6) -> np.ndarray:
    m = rows_per_contact
    d = np.zeros(m * nc)
    d[m - 2 :: m] = -f_min_n
    d[m - 1 :: m] = f_max_n
    d.setflags(write=False)
    return d


def friction_block(
    lay: VariableLayout,
    contacts: Sequence[int],
    mu: float,
    f_min_n: float,
    f_max_n: float,
    fz_max_n: dict[int, float] | None = None,
    sides: int = 4,
) -> Block:
    """Inner friction pyramid ``|f_x|, |f_y| <= mu/sqrt(2) f_z`` and ``f_min <= f_z <= f_max``, 6 rows per contact.

    ``fz_max_n`` {leg: N} lowers a foot's ``f_max`` (a foot being unloaded; ``f_min`` follows it down).
    ``sides`` > 4: the polygon of that many edges inscribed in the cone instead (``sides + 2`` rows per
    contact): 8 edges allow ``0.92 mu f_z`` along any axis where the pyramid allows ``0.71 mu f_z``.
    """
    m = 6 if sides == 4 else sides + 2
    d = _normal_force_bounds(len(contacts), f_min_n, f_max_n, m).copy()
    for k, leg in enumerate(contacts):
        if fz_max_n and leg in fz_max_n:
            fmax = fz_max_n[leg]
            d[m * k + m - 2] = -min(f_min_n, fmax)
            d[m * k + m - 1] = fmax
    if sides != 4:
        return Block("friction", _polygon_friction_rows(lay.nv, lay.n_contacts, mu, sides), d)
    # inner pyramid: conservative
    return Block("friction", _friction_rows(lay.nv, lay.n_contacts, mu / math.sqrt(2.0)), d)


def torque_limits(lay: VariableLayout, M: np.ndarray, nle: np.ndarray, Jc: np.ndarray, tau_max: np.ndarray) -> Block:
    """``|tau| <= tau_max`` on ``tau = M_j qdd + h_j - J_cj' f`` (joint rows, Pinocchio v order), 2 rows per joint."""
    nj = lay.nv - BASE_NV
    C = np.empty((2 * nj, lay.nx))
    C[:nj, : lay.nv] = M[BASE_NV:]
    np.negative(Jc[:, BASE_NV:].T, out=C[:nj, lay.nv :])
    np.negative(C[:nj], out=C[nj:])
    d = np.empty(2 * nj)
    np.subtract(tau_max, nle[BASE_NV:], out=d[:nj])
    np.add(tau_max, nle[BASE_NV:], out=d[nj:])
    return Block("torque_limits", C, d)


@functools.lru_cache(maxsize=64)
def _joint_selector_rows(nv: int, nc: int) -> np.ndarray:
    nj = nv - BASE_NV
    C = np.zeros((2 * nj, nv + 3 * nc))
    idx = np.arange(nj)
    C[idx, BASE_NV + idx] = 1.0
    C[nj + idx, BASE_NV + idx] = -1.0
    C.setflags(write=False)
    return C


def joint_limits(
    lay: VariableLayout,
    joint_pos: np.ndarray,
    joint_vel: np.ndarray,
    q_hi_lo: np.ndarray,
    horizon_s: float,
    qdd_max: float,
) -> Block:
    """Joint position limits as acceleration bounds: the limit is not passed within ``horizon_s`` at constant qdd.

    ``q_hi_lo`` (2, n_joints) rad: upper limits, then lower limits (Pinocchio order). Rows ``qdd_j <= ub``
    then ``-qdd_j <= -lb``, with ``2 (limit - q - v T) / T^2`` clipped to ``+-qdd_max``.
    """
    T = horizon_s
    nj = len(joint_pos)
    d = np.empty(2 * nj)
    both = d.reshape(2, nj)  # [ub; lb], both limits in one pass
    np.subtract(q_hi_lo, joint_pos, out=both)
    both -= joint_vel * T
    both *= 2
    both /= T**2
    np.maximum(both, -qdd_max, out=both)
    np.minimum(both, qdd_max, out=both)
    ub, lb = both[0], both[1]
    np.minimum(lb, ub, out=lb)  # past a limit: keep the box non-empty
    np.negative(lb, out=lb)
    return Block("joint_limits", _joint_selector_rows(lay.nv, lay.n_contacts), d)


def com_support(
    lay: VariableLayout,
    J_xy: np.ndarray,
    com_xy: np.ndarray,
    vcom_xy: np.ndarray,
    drift_xy: np.ndarray,
    polygon_xy: np.ndarray,
    margin_m: float,
    horizon_s: float,
    acc_max_m_s2: float,
) -> Block:
    """The CoM, extrapolated over ``horizon_s``, stays ``margin_m`` inside the convex support polygon (k, 2).

    Per edge ``i`` with inward normal ``n_i``: ``n_i . cdd >= 2/T^2 (m - g_i - n_i . cd T)``
    (``g_i``: the CoM's distance inside edge i), the demand capped at ``acc_max_m_s2``.
    """
    T = horizon_s
    # The 2-vector arithmetic on Python floats, in numpy's order: the mean sums the rows in order, a dot of two
    # 2-vectors is x0 y0 + x1 y1; matches the array form bit for bit on the reference build
    # (tests/test_wbc_float_paths.py).
    pts = np.asarray(polygon_xy, float).tolist()
    k = len(pts)
    sx, sy = pts[0]
    for x, y in pts[1:]:
        sx, sy = sx + x, sy + y
    cx, cy = sx / k, sy / k
    px, py = com_xy.tolist()
    vx, vy = vcom_xy.tolist()
    gx, gy = drift_xy.tolist()
    C = np.zeros((k, lay.nx))
    d = np.zeros(k)
    for i in range(k):
        (ax, ay), (bx, by) = pts[i], pts[(i + 1) % k]
        nx, ny = ay - by, bx - ax
        length = math.sqrt(nx * nx + ny * ny)
        nx, ny = nx / length, ny / length
        if nx * (cx - ax) + ny * (cy - ay) < 0:
            nx, ny = -nx, -ny  # inward
        need = 2.0 / T**2 * (margin_m - (nx * (px - ax) + ny * (py - ay)) - (nx * vx + ny * vy) * T)
        need = min(need, acc_max_m_s2)  # far outside already: ask a bounded recovery
        row = C[i, : lay.nv]
        np.matmul(np.array([nx, ny]), J_xy, out=row)  # -(n @ J_xy), written in place
        np.negative(row, out=row)
        d[i] = (nx * gx + ny * gy) - need
    return Block("com_support", C, d)


# ---------------------------------------------------------------------------------------- assembly
def add_diagonal_terms(P: np.ndarray, terms: Sequence[CostTerm]) -> None:
    """Add the constant diagonals (selector tasks) of ``terms`` into ``P`` (nx, nx), in term order."""
    nx = P.shape[0]
    flat = P.reshape(-1)
    for t in terms:
        if t.H is not None and t.H.ndim == 1:
            start = t.cols.start * (nx + 1)
            flat[start : start + len(t.H) * (nx + 1) : nx + 1] += t.H


def add_cost_terms(P: np.ndarray, q: np.ndarray, terms: Sequence[CostTerm], diagonals_added: bool = False) -> None:
    """Add ``terms`` into ``P`` (nx, nx) and ``q`` (nx,) in place.

    Constant diagonals (selector tasks) go in first, in term order (``add_diagonal_terms``; skipped if
    ``diagonals_added``: ``P`` starts from them), then every dense ``H`` and every ``g`` in term
    order: a fixed summation order, so a QP built twice is the same to the bit.
    """
    if not diagonals_added:
        add_diagonal_terms(P, terms)
    for t in terms:
        # in place through the view: ``P[c, c] += H`` would also write the view back onto itself (a slice's
        # view; an index array would give a copy and drop the term)
        assert type(t.cols) is slice, f"cost term {t.name!r}: columns must be a slice"
        if t.H is not None and t.H.ndim == 2:
            block = P[t.cols, t.cols]
            block += t.H
        if t.g is not None:
            part = q[t.cols]
            part += t.g
