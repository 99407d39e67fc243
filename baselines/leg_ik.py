"""The swing leg's inverse kinematics: a three-joint chain taken from the Pinocchio model, its forward
kinematics and Jacobian, and damped least squares (DLS) with joint-limit boxes.

Two implementations of the same chain, both tested against Pinocchio: ``LegChain`` is vectorised over
targets (numpy; the workspace oracle and path checks), ``_ScalarChain`` is pure Python (one target per
control step, where numpy's per-call overhead dominates at this size).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pedibench.core.errors import PedibenchError
from pedibench.robots.model import RobotModel


def _basis_with_z(axis: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit ``axis``."""
    a = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, a)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(a, x), a])


@dataclass(frozen=True)
class LegChain:
    """A 3-joint serial leg in the base frame, each joint rotating about its local z.

    foot(q) = o1 + W1 Rz(q1) (t2 + P2 Rz(q2) (t3 + P3 Rz(q3) pf)), all in m.
    """

    o1: np.ndarray  # (3,) first joint origin, base frame
    W1: np.ndarray  # (3, 3) first joint frame (z = axis), base frame
    P2: np.ndarray  # (3, 3) joint-2 frame in joint-1 frame
    t2: np.ndarray  # (3,)
    P3: np.ndarray
    t3: np.ndarray
    pf: np.ndarray  # (3,) foot point in joint-3 frame
    lower_rad: np.ndarray  # (3,) IK limits
    upper_rad: np.ndarray

    @classmethod
    def from_pinocchio(cls, robot: RobotModel, leg: str, q_reference: np.ndarray) -> LegChain:
        """The chain of ``leg`` from the Pinocchio model; ``q_reference`` (3,) picks the knee side."""
        m = robot.pin_model
        data = m.createData()
        pin.forwardKinematics(m, data, pin.neutral(m))
        idx = robot.spec.leg_joint_indices(leg)
        jids = [int(robot.pin_joint_ids[i]) for i in idx]
        if m.parents[jids[0]] != 1 or m.parents[jids[1]] != jids[0] or m.parents[jids[2]] != jids[1]:
            raise PedibenchError(f"leg {leg}: joints {[m.names[j] for j in jids]} are not a chain on the base")
        foot = m.frames[robot.foot_frame_ids[robot.spec.legs.index(leg)]]
        if foot.parentJoint != jids[2]:
            raise PedibenchError(f"leg {leg}: foot frame {foot.name} is not on joint {m.names[jids[2]]}")
        B = [_basis_with_z(data.joints[j].S[3:6].copy()) for j in jids]
        M = [m.jointPlacements[j] for j in jids]
        lower = robot.joint_lower_rad[list(idx)].copy()
        upper = robot.joint_upper_rad[list(idx)].copy()
        lower[1], upper[1] = max(lower[1], -math.pi), min(upper[1], math.pi)
        knee = float(q_reference[2])
        if knee < 0:
            lower[2], upper[2] = max(lower[2], -math.pi + 0.05), min(upper[2], -0.05)
        else:
            lower[2], upper[2] = max(lower[2], 0.05), min(upper[2], math.pi - 0.05)
        return cls(
            o1=M[0].translation.copy(),
            W1=M[0].rotation @ B[0],
            P2=B[0].T @ M[1].rotation @ B[1],
            t2=B[0].T @ M[1].translation,
            P3=B[1].T @ M[2].rotation @ B[2],
            t3=B[1].T @ M[2].translation,
            pf=B[2].T @ foot.placement.translation,
            lower_rad=lower,
            upper_rad=upper,
        )

    def scalar(self) -> _ScalarChain:
        return _ScalarChain(self)

    # -------------------------------------------------------------- vectorised (numpy)
    def fk_jac(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Foot (N, 3) m and Jacobian (N, 3, 3) m/rad, base frame, for q (N, 3) rad."""
        c, s = np.cos(q), np.sin(q)

        def rz(v, k):  # Rz(q_k) v for v (N, 3)
            return np.stack([c[:, k] * v[:, 0] - s[:, k] * v[:, 1], s[:, k] * v[:, 0] + c[:, k] * v[:, 1], v[:, 2]], 1)

        def zx(u):  # e_z x u
            return np.stack([-u[:, 1], u[:, 0], np.zeros(len(u))], 1)

        n = len(q)
        u3 = rz(np.broadcast_to(self.pf, (n, 3)), 2)
        u2 = rz(self.t3 + u3 @ self.P3.T, 1)
        u1 = rz(self.t2 + u2 @ self.P2.T, 0)
        foot = self.o1 + u1 @ self.W1.T
        j1 = zx(u1) @ self.W1.T
        j2 = rz(zx(u2) @ self.P2.T, 0) @ self.W1.T
        j3 = rz(rz(zx(u3) @ self.P3.T, 1) @ self.P2.T, 0) @ self.W1.T
        return foot, np.stack([j1, j2, j3], axis=2)

    def solve_batch(
        self, targets: np.ndarray, q0: np.ndarray, damping_m: float = 0.01, iters: int = 40, max_step: float = 0.25
    ) -> tuple[np.ndarray, np.ndarray]:
        """DLS for N targets (N, 3) m, same steps as the scalar solver.

        ``q0`` is one start (3,) for all targets or one per target (N, 3).
        Returns (q (N, 3) rad, residual (N,) m).
        """
        q = np.broadcast_to(np.asarray(q0, float), (len(targets), 3)).copy()
        lam2 = damping_m**2 * np.eye(3)
        radius = np.full((len(targets), 1), max_step)
        foot, J = self.fk_jac(q)
        e = targets - foot
        err = np.linalg.norm(e, axis=1)
        for _ in range(iters):
            dq = self._dls(J, e, lam2)
            big = np.abs(dq).max(axis=1, keepdims=True)
            dq *= np.minimum(1.0, radius / np.maximum(big, 1e-12))
            box_lo = np.maximum(self.lower_rad - q, -radius)
            box_hi = np.minimum(self.upper_rad - q, radius)
            out = np.any((dq < box_lo) | (dq > box_hi), axis=1)
            if out.any():  # box-constrained step, as in the scalar solver
                dq[out] = self._box_dls(J[out], e[out], lam2, box_lo[out], box_hi[out])
            q_n = np.clip(q + dq, self.lower_rad, self.upper_rad)
            foot_n, J_n = self.fk_jac(q_n)
            e_n = targets - foot_n
            err_n = np.linalg.norm(e_n, axis=1)
            ok = err_n < err  # accept only improving steps, as in the scalar solver
            q[ok], J[ok], e[ok], err[ok] = q_n[ok], J_n[ok], e_n[ok], err_n[ok]
            radius = np.where(ok[:, None], np.minimum(2 * radius, max_step), 0.25 * radius)
        return q, err

    @staticmethod
    def _box_dls(J, e, lam2, box_lo, box_hi, sweeps: int = 30) -> np.ndarray:
        Jt = np.swapaxes(J, 1, 2)
        H = Jt @ J + lam2
        g = (Jt @ e[:, :, None])[:, :, 0]
        d = np.zeros_like(g)
        for _ in range(sweeps):
            prev = d.copy()
            for i in range(3):
                r = g[:, i] - (H[:, i, :] * d).sum(axis=1) + H[:, i, i] * d[:, i]
                d[:, i] = np.clip(r / H[:, i, i], box_lo[:, i], box_hi[:, i])
            if np.max(np.abs(d - prev)) < 1e-10:
                break
        return d

    @staticmethod
    def _dls(J: np.ndarray, e: np.ndarray, lam2: np.ndarray) -> np.ndarray:
        Jt = np.swapaxes(J, 1, 2)
        return np.linalg.solve(Jt @ J + lam2, (Jt @ e[:, :, None]))[:, :, 0]


_ZERO3 = (0.0, 0.0, 0.0)


def _dls_step(a, b, c, ex: float, ey: float, ez: float, lam2: float) -> tuple[float, float, float]:
    """Solve (J^T J + lam2 I) dq = J^T e for J with columns a, b, c (3 floats each)."""
    gaa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + lam2
    gbb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2] + lam2
    gcc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + lam2
    gab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    gac = a[0] * c[0] + a[1] * c[1] + a[2] * c[2]
    gbc = b[0] * c[0] + b[1] * c[1] + b[2] * c[2]
    ra = a[0] * ex + a[1] * ey + a[2] * ez
    rb = b[0] * ex + b[1] * ey + b[2] * ez
    rc = c[0] * ex + c[1] * ey + c[2] * ez
    # symmetric 3x3 inverse by cofactors (positive definite thanks to the damping)
    k00 = gbb * gcc - gbc * gbc
    k01 = gac * gbc - gab * gcc
    k02 = gab * gbc - gac * gbb
    k11 = gaa * gcc - gac * gac
    k12 = gab * gac - gaa * gbc
    k22 = gaa * gbb - gab * gab
    det = gaa * k00 + gab * k01 + gac * k02
    return (
        (k00 * ra + k01 * rb + k02 * rc) / det,
        (k01 * ra + k11 * rb + k12 * rc) / det,
        (k02 * ra + k12 * rb + k22 * rc) / det,
    )


def _box_dls_step(a, b, c, ex, ey, ez, lam2, lo, hi, sweeps: int = 10) -> tuple[float, float, float]:
    """min |J d - e|^2 + lam2 |d|^2 s.t. lo <= d <= hi, by projected Gauss-Seidel (3 variables)."""
    haa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + lam2
    hab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    hac = a[0] * c[0] + a[1] * c[1] + a[2] * c[2]
    hbb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2] + lam2
    hbc = b[0] * c[0] + b[1] * c[1] + b[2] * c[2]
    hcc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + lam2
    ga = a[0] * ex + a[1] * ey + a[2] * ez
    gb = b[0] * ex + b[1] * ey + b[2] * ez
    gc = c[0] * ex + c[1] * ey + c[2] * ez
    d1 = d2 = d3 = 0.0
    for _ in range(sweeps):
        p1, p2, p3 = d1, d2, d3
        d1 = min(max((ga - hab * d2 - hac * d3) / haa, lo[0]), hi[0])
        d2 = min(max((gb - hab * d1 - hbc * d3) / hbb, lo[1]), hi[1])
        d3 = min(max((gc - hac * d1 - hbc * d2) / hcc, lo[2]), hi[2])
        if abs(d1 - p1) + abs(d2 - p2) + abs(d3 - p3) < 1e-10:
            break
    return d1, d2, d3


class _ScalarChain:
    """The same chain in plain Python floats: ~10x faster than numpy for one 3x3 problem."""

    def __init__(self, chain: LegChain):
        self.o1 = tuple(map(float, chain.o1))
        self.W1 = tuple(map(float, chain.W1.ravel()))
        self.P2 = tuple(map(float, chain.P2.ravel()))
        self.t2 = tuple(map(float, chain.t2))
        self.P3 = tuple(map(float, chain.P3.ravel()))
        self.t3 = tuple(map(float, chain.t3))
        self.pf = tuple(map(float, chain.pf))
        self.lower = tuple(map(float, chain.lower_rad))
        self.upper = tuple(map(float, chain.upper_rad))

    def fk_jac(self, q1: float, q2: float, q3: float):
        """(foot (3 floats), Jacobian columns j1, j2, j3 (3 floats each)), base frame."""
        c1, s1, c2, s2, c3, s3 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3)
        W, P2, P3 = self.W1, self.P2, self.P3
        # u3 = Rz3 pf
        x, y, z = self.pf
        u3x, u3y, u3z = c3 * x - s3 * y, s3 * x + c3 * y, z
        # u2 = Rz2 (t3 + P3 u3)
        x = self.t3[0] + P3[0] * u3x + P3[1] * u3y + P3[2] * u3z
        y = self.t3[1] + P3[3] * u3x + P3[4] * u3y + P3[5] * u3z
        z = self.t3[2] + P3[6] * u3x + P3[7] * u3y + P3[8] * u3z
        u2x, u2y, u2z = c2 * x - s2 * y, s2 * x + c2 * y, z
        # u1 = Rz1 (t2 + P2 u2)
        x = self.t2[0] + P2[0] * u2x + P2[1] * u2y + P2[2] * u2z
        y = self.t2[1] + P2[3] * u2x + P2[4] * u2y + P2[5] * u2z
        z = self.t2[2] + P2[6] * u2x + P2[7] * u2y + P2[8] * u2z
        u1x, u1y, u1z = c1 * x - s1 * y, s1 * x + c1 * y, z
        foot = (
            self.o1[0] + W[0] * u1x + W[1] * u1y + W[2] * u1z,
            self.o1[1] + W[3] * u1x + W[4] * u1y + W[5] * u1z,
            self.o1[2] + W[6] * u1x + W[7] * u1y + W[8] * u1z,
        )
        # Jacobian column k = W_k (e_z x u_k), with W_k = W1 Rz1 P2 ... composed on the vector.
        j1 = (W[1] * u1x - W[0] * u1y, W[4] * u1x - W[3] * u1y, W[7] * u1x - W[6] * u1y)
        # column 2: W1 Rz1 P2 (-u2y, u2x, 0)
        x = -P2[0] * u2y + P2[1] * u2x
        y = -P2[3] * u2y + P2[4] * u2x
        z = -P2[6] * u2y + P2[7] * u2x
        x, y = c1 * x - s1 * y, s1 * x + c1 * y
        j2 = (W[0] * x + W[1] * y + W[2] * z, W[3] * x + W[4] * y + W[5] * z, W[6] * x + W[7] * y + W[8] * z)
        # column 3: W1 Rz1 P2 Rz2 P3 (-u3y, u3x, 0)
        x = -P3[0] * u3y + P3[1] * u3x
        y = -P3[3] * u3y + P3[4] * u3x
        z = -P3[6] * u3y + P3[7] * u3x
        x, y = c2 * x - s2 * y, s2 * x + c2 * y
        x, y, z = (
            P2[0] * x + P2[1] * y + P2[2] * z,
            P2[3] * x + P2[4] * y + P2[5] * z,
            P2[6] * x + P2[7] * y + P2[8] * z,
        )
        x, y = c1 * x - s1 * y, s1 * x + c1 * y
        j3 = (W[0] * x + W[1] * y + W[2] * z, W[3] * x + W[4] * y + W[5] * z, W[6] * x + W[7] * y + W[8] * z)
        return foot, j1, j2, j3

    def solve(self, target, q0, damping_m: float, tol_m: float, max_iters: int, max_step: float = 0.25):
        """Damped least squares from q0 (3 floats) toward target (3 floats, m, base frame).

        Each step solves min |J d - e|^2 + damping^2 |d|^2 within the joint limits and a
        trust radius (<= ``max_step`` rad per joint). A step is accepted only if it lowers
        the error; otherwise the radius shrinks by 4. So the error never increases and the
        iteration cannot cycle, also on unreachable targets near the stretched-leg singularity.

        Returns (q (3 floats), residual m, iterations used). Stops when the error is
        below ``tol_m``, after ``max_iters`` steps, or when no step of radius >= 1e-7 rad helps.
        """
        tx, ty, tz = map(float, target)  # numpy scalars are several times slower than floats here
        q1, q2, q3 = map(float, q0)
        lo, hi = self.lower, self.upper
        lam2 = damping_m * damping_m
        radius = max_step
        foot, a, b, c = self.fk_jac(q1, q2, q3)
        ex, ey, ez = tx - foot[0], ty - foot[1], tz - foot[2]
        err = math.sqrt(ex * ex + ey * ey + ez * ez)
        it = 0
        while err >= tol_m and it < max_iters:
            it += 1
            d1, d2, d3 = _dls_step(a, b, c, ex, ey, ez, lam2)
            big = max(abs(d1), abs(d2), abs(d3))
            if big > radius:  # scale, keeping the direction, before looking at the limits
                d1, d2, d3 = d1 * radius / big, d2 * radius / big, d3 * radius / big
            l1, l2, l3 = max(lo[0] - q1, -radius), max(lo[1] - q2, -radius), max(lo[2] - q3, -radius)
            u1, u2, u3 = min(hi[0] - q1, radius), min(hi[1] - q2, radius), min(hi[2] - q3, radius)
            if not (l1 <= d1 <= u1 and l2 <= d2 <= u2 and l3 <= d3 <= u3):
                # The step leaves the joint limits: solve it as a box-constrained QP instead of
                # clipping it, so the free joints still minimise the error.
                d1, d2, d3 = _box_dls_step(a, b, c, ex, ey, ez, lam2, (l1, l2, l3), (u1, u2, u3))
            n1 = min(max(q1 + d1, lo[0]), hi[0])
            n2 = min(max(q2 + d2, lo[1]), hi[1])
            n3 = min(max(q3 + d3, lo[2]), hi[2])
            if abs(n1 - q1) + abs(n2 - q2) + abs(n3 - q3) < 1e-12:
                break  # stationary: the closest reachable point (possibly against a limit)
            foot_n, an, bn, cn = self.fk_jac(n1, n2, n3)
            fx, fy, fz = tx - foot_n[0], ty - foot_n[1], tz - foot_n[2]
            err_n = math.sqrt(fx * fx + fy * fy + fz * fz)
            if err_n < err:
                q1, q2, q3, a, b, c, ex, ey, ez, err = n1, n2, n3, an, bn, cn, fx, fy, fz, err_n
                radius = min(2.0 * radius, max_step)
            else:
                radius *= 0.25
                if radius < 1e-7:
                    break
        return (q1, q2, q3), err, it
