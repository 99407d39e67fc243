"""``fixed_base_ik``: the paper's fixed-base inverse-kinematics baseline.

The swing leg's (``RobotSpec.swing_leg``) three joints are solved by damped
least squares (DLS) with the base taken as fixed; the three stance legs hold
their angles. Nothing here is robot-specific: the chain, limits and stance
sizes come from the robot model and spec.

How a fixed-base baseline can run on a floating robot at all
------------------------------------------------------------
Lifting the swing foot from the nominal stance tips the robot over the
diagonal of its neighbours. So the controller first moves
(``StanceTransition``, ~1 s: shift the CoM over the stance feet's triangle
with four feet down, then lift the swing foot by the spec's
``stance_lift_m``) into ``pedibench.control.stance.three_leg_stance``, whose CoM
projection has the spec's ``stance_margin_m`` inside the support triangle. From then on the base is *assumed* to
stay at that posture's base pose ("fixed base"): the IK is solved in that
pose's base frame, and the measured base pose is never fed back.

Frames: the controller declares ``target_frame = Frame.CONTROL`` (origin =
base position at episode start, x = heading, z up). The stance posture is
solved from the nominal pose at the origin, and is level with zero yaw, so
its base pose in the control frame is the pure translation
``stance.base_pos_world - (0, 0, nominal_base_height_m)``; a control-frame
target minus that offset is the target in the stance base frame.

IK: the leg chain is taken from the Pinocchio model (joint placements, axes,
foot frame) and rewritten so that every joint turns about its local z axis;
the foot position and its 3x3 Jacobian then cost ~150 float operations. A
scalar pure-Python version serves ``compute`` (numpy's per-call overhead
dominates at this size) and a numpy version vectorised over targets serves
``kinematic_workspace``. Both are tested against Pinocchio. Joint limits are
the URDF ones, with the hip flexion kept in [-pi, pi] and the knee kept on the
stance knee's side of straight (no knee flip through the singularity); each DLS step is
clamped to them. On an unreachable target DLS converges to the closest
reachable point (the damped step vanishes where J^T e = 0); the command then
says ``info["unreachable"] = True`` with the residual.

Commands: PD joint targets; the swing-leg target moves toward the IK solution
at <= ``max_joint_speed_rad_s`` (a new far target would otherwise be a step
for the PD). ``joint_path`` says how: ``per_joint`` clips each joint's step
(the original limiter: each joint arrives on its own), ``straight`` scales the
whole step (a straight line in joint space, all joints arrive together).
``auto`` (default) keeps ``per_joint`` unless, for this robot, its paths from
the stance posture to the close-range box's targets take the swing foot below
the stance feet while ``straight`` ones do not (``choose_joint_path``): Go2's
knee, extending before its thigh has swung forward, would otherwise scrape the
foot along the ground and tip the robot; ANYmal C keeps ``per_joint``.
Feed-forward: ``static_stance_torques`` on the stance feet at the assumed
posture, refreshed when the swing command has moved by more than
``ff_refresh_rad``; it removes the ~1-2 cm sag the spec's PD (ANYmal C: kp = 400)
has under the leg's and body's weight.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from pedibench.control.landing import Landing
from pedibench.control.stance import (
    FootholdTransition,
    StanceTransition,
    ThreeLegStance,
    stance_transition,
    stance_transition_from,
    three_leg_stance,
)
from pedibench.control.stand import static_stance_torques
from pedibench.core.errors import PedibenchError, check_target
from pedibench.core.frames import ControlFrame, Frame
from pedibench.core.state import JointCommand, RobotState, quat_to_rotation
from pedibench.robots.model import RobotModel, load_robot
from pedibench.robots.spec import DEFAULT_ROBOT


@dataclass(frozen=True)
class FixedBaseIKConfig:
    lift_m: float | None = None  # stance posture: swing-foot lift, m (None: the spec's stance_lift_m)
    margin_m: float | None = None  # stance posture: CoM margin in the triangle, m (None: the spec's)
    damping_m: float = 0.01  # DLS damping lambda (J is in m/rad)
    tol_m: float = 1e-4  # stop iterating when the foot error is below this, m
    max_iters: int = 20  # DLS iterations per compute call (warm-started across calls)
    restart_iters: int = 25  # DLS iterations per seed of the multi-start on an unreachable target
    unreachable_tol_m: float = 0.005  # residual above this (after settling) flags the target unreachable, m
    max_joint_speed_rad_s: float = 2.0  # swing-leg command rate limit, rad/s
    ff_refresh_rad: float = 0.02  # recompute the gravity feed-forward after this much swing motion, rad
    control_dt_s: float = 0.02  # 50 Hz, as the paper's policy
    joint_path: str = "auto"  # rate-limited swing path: per_joint | straight | auto (see the module docstring)


# ----------------------------------------------------------------------------- leg chain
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


# ----------------------------------------------------------------------------- controller
class FixedBaseIKController:
    """Landing, three-leg stance on the landed feet, then DLS on the swing leg in the stance base frame."""

    name = "fixed_base_ik"
    target_frame = Frame.CONTROL

    def __init__(self, robot: RobotModel, cfg: FixedBaseIKConfig = FixedBaseIKConfig()):
        self.cfg = cfg
        self.control_dt_s: float | None = cfg.control_dt_s
        self.robot = robot
        self.landing = Landing(robot)
        # The flat-ground posture: what the IK assumes until an episode has landed (and the oracle's).
        self.stance: ThreeLegStance = three_leg_stance(robot, cfg.lift_m, cfg.margin_m)
        self.transition: StanceTransition | FootholdTransition = stance_transition(robot, cfg.lift_m, cfg.margin_m)
        self.swing_idx = list(robot.spec.leg_joint_indices(robot.spec.swing_leg))
        self.chain = LegChain.from_pinocchio(robot, robot.spec.swing_leg, self.stance.joint_pos_rad[self.swing_idx])
        self._scalar = self.chain.scalar()
        grid = [np.linspace(lo, hi, 4)[1:3] for lo, hi in zip(self.chain.lower_rad, self.chain.upper_rad, strict=True)]
        seeds = np.array(np.meshgrid(*grid, indexing="ij")).reshape(3, -1).T  # (8, 3) spread over the IK limits
        self._seeds = [tuple(map(float, x)) for x in seeds]
        self._restart_target: tuple[float, float, float] | None = None
        self._next_seed = 0
        # stance base pose in the control frame; for the flat posture a pure translation (see docstring)
        self.stance_base_in_control = self.stance.base_pos_world - np.array([0.0, 0.0, robot.nominal_base_height_m])
        self._stance_rotation_in_control = np.eye(3)
        self.joint_path = choose_joint_path(self) if cfg.joint_path == "auto" else cfg.joint_path
        if self.joint_path not in JOINT_PATHS:
            raise PedibenchError(f"fixed_base_ik joint_path {self.joint_path!r}; valid: {', '.join(JOINT_PATHS)}, auto")
        self._t0_s = 0.0
        self._t_transition_s: float | None = None
        self._start_posture()

    def _start_posture(self) -> None:
        self._q_ik = tuple(map(float, self.stance.joint_pos_rad[self.swing_idx]))
        self._q_cmd = self.stance.joint_pos_rad.copy()
        self._tau_ff = self.transition.tau_stance_nm.copy()
        self._q_ff = self._q_cmd[self.swing_idx].copy()

    def reset(self, robot: RobotModel, state: RobotState) -> None:
        self._t0_s = state.time_s
        self._restart_target = None
        self._frame = ControlFrame.lock(state)
        self.landing.reset(state)
        self._t_transition_s = None

    def _plan_stance(self, state: RobotState) -> None:
        """The stance posture on the feet as they landed; the IK's base frame from then on."""
        # The feet's heights as measured (that is where the ground is), but their horizontal positions
        # where the held joint targets put them: under load the PD lets each foot splay ~2 cm inward,
        # and a posture planned on the loaded positions would build that deflection in twice
        # (measured on flat ground: 0.0149 m close-range mean error instead of 0.0124 m over 30 targets).
        feet = self.robot.foot_positions(
            self.robot.pin_q(state.base_pos_world, state.base_quat_wxyz, self.landing.q_hold_rad)
        )
        feet[:, 2] = state.foot_pos_world[:, 2]
        self.transition, self.stance = stance_transition_from(
            self.robot, state, self.landing.q_hold_rad, self.cfg.lift_m, self.cfg.margin_m, feet_world=feet
        )
        self.stance_base_in_control = self._frame.from_world(self.stance.base_pos_world)
        self._stance_rotation_in_control = self._frame.rotation_control_to_world.T @ quat_to_rotation(
            self.stance.base_quat_wxyz
        )
        self._t_transition_s = state.time_s
        self._start_posture()

    def target_in_stance_base(self, target_control: np.ndarray) -> np.ndarray:
        """(3,) m: a control-frame target in the stance posture's base frame."""
        p = np.asarray(target_control, float) - self.stance_base_in_control
        return self._stance_rotation_in_control.T @ p

    def solve(self, target_in_base) -> tuple[tuple[float, float, float], float, int]:
        """One warm-started DLS solve (what ``compute`` pays per control step).

        DLS alone can stop in a local minimum against a joint limit. So while the
        target looks unreachable, a multi-start runs: 8 seeds spread over the IK
        limits, *one seed per call* (bounded cost per control step), restarted for
        each new target; a seed's result is taken only if it is at least 1 mm closer.
        Returns (swing joint angles rad, residual m, iterations of the warm-started solve).
        """
        c = self.cfg
        q, err, it = self._scalar.solve(target_in_base, self._q_ik, c.damping_m, c.tol_m, c.max_iters)
        if err > c.unreachable_tol_m:
            if self._restart_target is None or math.dist(self._restart_target, target_in_base) > 1e-3:
                self._restart_target = tuple(target_in_base)
                self._next_seed = 0
            if self._next_seed < len(self._seeds):
                seed = self._seeds[self._next_seed]
                self._next_seed += 1
                qs, es, _ = self._scalar.solve(target_in_base, seed, c.damping_m, c.tol_m, c.restart_iters)
                if es < err - 1e-3:
                    q, err = qs, es
        self._q_ik = q
        return q, err, it

    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand:
        target = check_target(target)
        if self._t_transition_s is None:
            cmd = self.landing.command(state)
            if not self.landing.done:
                return JointCommand(cmd.joint_pos_target_rad, None, cmd.torque_ff_nm, {"in_transition": True})
            self._plan_stance(state)
        assert self._t_transition_s is not None
        t = state.time_s - self._t_transition_s
        if t < self.transition.duration_s:
            q_t, tau_t = self.transition.at(t)
            return JointCommand(joint_pos_target_rad=q_t, torque_ff_nm=tau_t, info={"in_transition": True})
        q_ik, residual, iters = self.solve(tuple(self.target_in_stance_base(target)))
        # rate-limit the swing command toward the IK solution
        step = self.cfg.max_joint_speed_rad_s * self.cfg.control_dt_s
        cur = self._q_cmd[self.swing_idx]
        self._q_cmd[self.swing_idx] = cur + _limited_step(np.asarray(q_ik) - cur, step, self.joint_path)
        if np.max(np.abs(self._q_cmd[self.swing_idx] - self._q_ff)) > self.cfg.ff_refresh_rad:
            self._q_ff = self._q_cmd[self.swing_idx].copy()
            self._tau_ff = static_stance_torques(self.robot, self._assumed_q_pin(), self.stance.stance_legs)
        return JointCommand(
            joint_pos_target_rad=self._q_cmd.copy(),
            torque_ff_nm=self._tau_ff.copy(),
            info={
                "unreachable": bool(residual > self.cfg.unreachable_tol_m),
                "ik_residual_m": float(residual),
                "ik_iterations": float(iters),
                "in_transition": False,
            },
        )

    def _assumed_q_pin(self) -> np.ndarray:
        q = self.stance.q_pin.copy()
        q[self.robot.pin_q_index[self.swing_idx]] = self._q_cmd[self.swing_idx]
        return q

    def reachable_in_base(self, targets_base: np.ndarray) -> np.ndarray:
        """Which targets (N, 3) m in the nominal (start) base frame = control frame the stance reaches."""
        return kinematic_workspace(self.robot, targets_base)


JOINT_PATHS = ("per_joint", "straight")


def _limited_step(delta: np.ndarray, step: float, joint_path: str) -> np.ndarray:
    """The rate-limited part of ``delta`` (..., 3) rad: each joint clipped, or the whole step scaled."""
    if joint_path == "per_joint":
        return np.clip(delta, -step, step)
    big = np.abs(delta).max(axis=-1, keepdims=True)
    return delta * np.minimum(1.0, step / np.maximum(big, 1e-12))


def swing_path_floor_margin(ctrl: FixedBaseIKController, targets_control: np.ndarray, joint_path: str) -> np.ndarray:
    """(N,) m: how far the swing foot's lowest point on its rate-limited path, from the flat stance posture
    to the IK solution of each target, stays above the stance feet (< 0: below them, into the ground).
    Targets whose solution itself is below the stance feet get +inf (the path must go down there)."""
    c = ctrl.cfg
    targets_base = (np.asarray(targets_control, float) - ctrl.stance_base_in_control) @ ctrl._stance_rotation_in_control
    start = ctrl.stance.joint_pos_rad[ctrl.swing_idx]
    goal, _ = ctrl.chain.solve_batch(targets_base, start, c.damping_m, iters=60)
    floor = float((ctrl.stance.stance_feet_world - ctrl.stance.base_pos_world)[:, 2].mean())
    step = c.max_joint_speed_rad_s * c.control_dt_s
    q = np.broadcast_to(start, goal.shape).copy()
    lowest = np.full(len(goal), np.inf)
    for _ in range(int(np.ceil(np.abs(goal - start).max() / step)) + 1):
        q = q + _limited_step(goal - q, step, joint_path)
        lowest = np.minimum(lowest, ctrl.chain.fk_jac(q)[0][:, 2])
    goal_z = ctrl.chain.fk_jac(goal)[0][:, 2]
    return np.where(goal_z >= floor, lowest - floor, np.inf)


def choose_joint_path(ctrl: FixedBaseIKController, n_targets: int = 100) -> str:
    """``per_joint`` unless its paths to the close-range box's targets (seed 0) go below the stance feet
    and ``straight`` paths do not."""
    lo, hi = close_range_box_control(ctrl.robot.spec.name)
    targets = np.random.default_rng(0).uniform(lo, hi, (n_targets, 3))
    if swing_path_floor_margin(ctrl, targets, "per_joint").min() >= 0:
        return "per_joint"
    return "straight" if swing_path_floor_margin(ctrl, targets, "straight").min() >= 0 else "per_joint"


def make_fixed_base_ik(robot: RobotModel, arg: str | None = None) -> FixedBaseIKController:
    """Factory; there are no variants, so any ``arg`` is refused rather than ignored."""
    if arg:
        raise PedibenchError(f"fixed_base_ik takes no argument, got {arg!r}")
    return FixedBaseIKController(robot)


# ----------------------------------------------------------------------------- workspace
def kinematic_workspace(
    robot: RobotModel, targets_control: np.ndarray, tol_m: float = 0.05, cfg: FixedBaseIKConfig = FixedBaseIKConfig()
) -> np.ndarray:
    """(N,) bool: which control-frame targets (N, 3) m the fixed-base swing leg reaches within ``tol_m``.

    No simulation: DLS from the stance posture's swing-leg angles, in the same
    stance base frame, with the same IK limits as the controller.
    """
    targets = np.asarray(targets_control, float)
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise PedibenchError(f"targets_control must be (N, 3), got {targets.shape}")
    stance = three_leg_stance(robot, cfg.lift_m, cfg.margin_m)
    idx = list(robot.spec.leg_joint_indices(robot.spec.swing_leg))
    chain = LegChain.from_pinocchio(robot, robot.spec.swing_leg, stance.joint_pos_rad[idx])
    offset = stance.base_pos_world - np.array([0.0, 0.0, robot.nominal_base_height_m])
    _, residual = chain.solve_batch(targets - offset, stance.joint_pos_rad[idx], cfg.damping_m, iters=60)
    return np.isfinite(residual) & (residual <= tol_m)


# ----------------------------------------------------------------------------- benchmark
def close_range_box_control(robot: str = DEFAULT_ROBOT) -> tuple[np.ndarray, np.ndarray]:
    """The benchmark's close-range box (lower (3,), upper (3,)) m in the control frame, scaled to ``robot``.

    Read from ``experiments/close_range_tracking.toml``, the one place it is defined.
    """
    from pedibench.harness.experiment import load_experiment

    t = load_experiment("close_range_tracking", robot=robot).targets
    return np.array(t.low), np.array(t.high)


def bench(quick: bool = True, robot: str = DEFAULT_ROBOT) -> dict[str, float]:
    """Time the IK on random close-range targets.

    Returns (microseconds):
    - ``fixed_base_ik_solve_us_median`` / ``_p99``: one warm-started ``solve`` per call with a
      *new* random target every call (the worst case for a control step; unreachable targets
      also pay the multi-start, which sets the p99);
    - ``fixed_base_ik_compute_us_median``: a full ``compute`` call with a held target
      (the usual case in an episode: target constant, IK already converged).
    """
    model = load_robot(robot)
    ctrl = FixedBaseIKController(model)
    rng = np.random.default_rng(0)
    lo, hi = close_range_box_control(robot)
    n = 2000 if quick else 20000
    targets = [tuple(ctrl.target_in_stance_base(t)) for t in rng.uniform(lo, hi, (n, 3))]
    times = np.empty(n)
    for i, tgt in enumerate(targets):
        t0 = time.perf_counter()
        ctrl.solve(tgt)
        times[i] = time.perf_counter() - t0
    times_us = times * 1e6
    state = RobotState(
        time_s=0.0,
        base_pos_world=np.array([0.0, 0.0, model.nominal_base_height_m]),
        base_quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
        base_linvel_world=np.zeros(3),
        base_angvel_base=np.zeros(3),
        joint_pos_rad=model.nominal_joint_pos_rad.copy(),
        joint_vel_rad_s=np.zeros(model.spec.n_joints),
        joint_torque_nm=np.zeros(model.spec.n_joints),
        foot_pos_world=model.foot_positions(model.nominal_pin_q()),
        foot_contact=np.ones(model.spec.n_legs, dtype=bool),
    )
    held = (lo + hi) / 2  # the box centre (ANYmal C: 0.6, -0.25, -0.25 m)
    ctrl.reset(model, dataclasses.replace(state, time_s=0.0))
    for k in range(200):  # land, shift onto three legs, converge and let the rate limiter arrive
        state = dataclasses.replace(state, time_s=0.02 * k)
        ctrl.compute(state, held)
    if (ctrl.compute(state, held).info or {}).get("in_transition", True):
        raise PedibenchError("fixed_base_ik bench: still in the stance transition after 4 s")
    m = 500 if quick else 5000
    ctimes = np.empty(m)
    for i in range(m):
        t0 = time.perf_counter()
        ctrl.compute(state, held)
        ctimes[i] = time.perf_counter() - t0
    return {
        "fixed_base_ik_solve_us_median": float(np.median(times_us)),
        "fixed_base_ik_solve_us_p99": float(np.percentile(times_us, 99)),
        "fixed_base_ik_compute_us_median": float(np.median(ctimes) * 1e6),
    }
