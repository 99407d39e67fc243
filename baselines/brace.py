"""Brace: where to put the CoM so that the stance feet can carry a push at the swing foot within friction.

A robot on three feet with its swing foot pushed by an external force ``F`` at ``p_F`` stands still only if
the stance feet's forces ``f_i`` at ``p_i`` balance the push and the weight ``W`` at the CoM ``c``:

    sum f_i + F + W = 0,        sum p_i x f_i + p_F x F + c x W = 0,        |f_t,i| <= mu f_z,i.

The yaw row of the moment balance does not contain ``c`` (the weight is vertical): the feet's tangential
forces alone must cancel both the push and its moment about the vertical axis, and each foot can give at
most ``mu`` times its share of the weight. The CoM decides that share (roll and pitch rows): a foot
close to the push's line of action counters its force with little yaw moment left over, so loading it is
what lets a slippery stance hold. On ANYmal C with the `slippery` experiment's target (foot ~0.7 m ahead
of the CoM) a sideways push needs the front stance foot loaded: at mu = 0.1 the three-leg stance carries
19 N sideways with the CoM at the triangle's incenter and 33 N with the CoM next to the front foot.

Every equation is linear in ``(f, c)``, so ``brace_com`` solves small linear programs (HiGHS, scipy):

- the CoM nearest (L1) to the nominal one at which the stance carries ``safety`` times the push, with the
  CoM at least ``margin_m`` inside the support polygon, the friction cones the polygons of ``sides`` edges
  inscribed in ``mu`` (the whole-body QP's) and every foot at least ``f_min_n`` of normal force;
- if there is none, the CoM that carries the largest multiple of the push.

A static model: the swing leg's mass is in the CoM, the push is taken as constant, the ground is level
(normal +z), and accelerations are left to the controller that follows the point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from pedibench.core.errors import PedibenchError


@dataclass(frozen=True)
class BraceConfig:
    """Settings of ``brace_com`` (forces N, lengths m)."""

    safety: float = 1.15  # the CoM is placed where the stance carries this multiple of the push
    margin_m: float = 0.05  # the braced CoM stays this far inside the support polygon
    sides: int = 8  # friction polygon inscribed in the cone (8: the QP's octagon below nominal friction)
    f_min_n: float = 10.0  # every stance foot keeps at least this normal force
    # how ``CoMBrace`` moves the CoM reference there (the CoM's own acceleration needs friction too)
    replan_s: float = 0.05  # the point is planned again this often while the push lasts
    omega_rad_s: float = 4.0  # bandwidth of the critically damped filter toward it
    speed_max_m_s: float = 0.2  # and the reference's speed limit
    engage_m: float = 1e-3  # a planned shift shorter than this is none (the CoM stays where it was)

    def __post_init__(self):
        if not (math.isfinite(self.safety) and self.safety >= 1.0):
            raise PedibenchError(f"brace setting safety={self.safety!r}: must be finite and >= 1")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise PedibenchError(f"brace setting margin_m={self.margin_m!r}: must be finite and >= 0")
        if not (isinstance(self.sides, int) and self.sides >= 3):
            raise PedibenchError(f"brace setting sides={self.sides!r}: must be an integer >= 3")
        if not (math.isfinite(self.f_min_n) and self.f_min_n >= 0):
            raise PedibenchError(f"brace setting f_min_n={self.f_min_n!r}: must be finite and >= 0")
        for name in ("replan_s", "omega_rad_s", "speed_max_m_s", "engage_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise PedibenchError(f"brace setting {name}={v!r}: must be finite and > 0")


@dataclass(frozen=True)
class Brace:
    """A braced CoM: ``com_xy`` (2,) m world; ``capacity`` the multiple of the push the stance then carries
    (at least ``safety`` where ``holds`` with margin, the most any CoM allows otherwise); ``forces_world_n``
    (n, 3) one set of stance forces that does it."""

    com_xy: np.ndarray
    capacity: float
    forces_world_n: np.ndarray

    @property
    def holds(self) -> bool:
        """Whether a static stance within friction exists for the push itself."""
        return self.capacity >= 1.0


def _hull(feet_xy: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (k, 2) of the feet (n, 2); k < 3 where they are coincident or collinear."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(feet_xy, float)})
    if len(pts) < 3:
        return np.array(pts).reshape(-1, 2)

    def turn(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    hull: list[tuple[float, float]] = []
    for seq in (pts, pts[::-1]):  # Andrew's monotone chain, counter-clockwise
        part: list[tuple[float, float]] = []
        for p in seq:
            while len(part) >= 2 and turn(part[-2], part[-1], p) <= 0:
                part.pop()
            part.append(p)
        hull += part[:-1]
    return np.array(hull).reshape(-1, 2)


def support_halfplanes(feet_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals (k, 2) and offsets (k,) of the convex hull of the feet (n, 2): inside is ``N c <= d``."""
    h = _hull(feet_xy)
    if len({(float(x), float(y)) for x, y in np.asarray(feet_xy, float)}) < 3:
        raise PedibenchError(f"brace: the support polygon needs at least 3 distinct feet, got {len(h)}")
    if len(h) < 3:
        raise PedibenchError("brace: the stance feet are on one line (no support polygon)")
    edge = np.roll(h, -1, axis=0) - h
    normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1)  # outward for a counter-clockwise hull
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return normal, (normal * h).sum(axis=1)


def _skew(p: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def brace_com(
    feet_world: np.ndarray,
    com_nominal_xy: np.ndarray,
    push_point_world: np.ndarray,
    push_force_world_n: np.ndarray,
    weight_n: float,
    mu: float,
    cfg: BraceConfig | None = None,
) -> Brace:
    """The CoM (world xy) nearest ``com_nominal_xy`` at which stance feet at ``feet_world`` (n, 3) m carry
    ``cfg.safety`` x the push ``push_force_world_n`` (3,) N at ``push_point_world`` (3,) m and the weight
    ``weight_n`` within friction ``mu``; where no CoM does, the one that carries the largest multiple."""
    cfg = cfg or BraceConfig()
    feet = np.asarray(feet_world, float)
    F = np.asarray(push_force_world_n, float)
    pF = np.asarray(push_point_world, float)
    c0 = np.asarray(com_nominal_xy, float)
    if not (math.isfinite(mu) and mu > 0 and math.isfinite(weight_n) and weight_n > 0):
        raise PedibenchError(f"brace: mu={mu!r} and weight_n={weight_n!r} must be finite and > 0")
    n = len(feet)
    normals, offsets = support_halfplanes(feet[:, :2])
    # variables: f (3n), c (2), then per LP either |c - c0| bounds u (2) or the push scale s (1)
    nf = 3 * n
    ang = np.arange(cfg.sides) * (2.0 * math.pi / cfg.sides)
    mu_in = mu * math.cos(math.pi / cfg.sides)  # the inscribed polygon's reach along its edge normals

    def rows(nv: int, s_col: int | None, s_val: float):
        a_eq = np.zeros((6, nv))
        b_eq = np.zeros(6)
        for k in range(3):
            a_eq[k, k:nf:3] = 1.0
        a_eq[3:6, :nf] = np.hstack([_skew(p) for p in feet])
        a_eq[3, nf + 1] = -weight_n  # c x (0, 0, -W) = (-c_y W, c_x W, 0)
        a_eq[4, nf] = weight_n
        b_eq[2] = weight_n
        push = np.concatenate([F, np.cross(pF, F)])
        if s_col is None:
            b_eq -= s_val * push
        else:
            a_eq[:, s_col] = push
        a_ub = []
        b_ub = []
        for i in range(n):
            for a in ang:
                r = np.zeros(nv)
                r[3 * i : 3 * i + 3] = (math.cos(a), math.sin(a), -mu_in)
                a_ub.append(r)
                b_ub.append(0.0)
            r = np.zeros(nv)
            r[3 * i + 2] = -1.0
            a_ub.append(r)
            b_ub.append(-cfg.f_min_n)
        for nrm, off in zip(normals, offsets, strict=True):
            r = np.zeros(nv)
            r[nf : nf + 2] = nrm
            a_ub.append(r)
            b_ub.append(off - cfg.margin_m)
        return a_eq, b_eq, np.array(a_ub), np.array(b_ub)

    # nearest CoM carrying safety x the push: min sum u, |c - c0| <= u
    nv = nf + 4
    a_eq, b_eq, a_ub, b_ub = rows(nv, None, cfg.safety)
    extra = np.zeros((4, nv))
    for k in range(2):
        extra[2 * k, nf + k], extra[2 * k, nf + 2 + k] = 1.0, -1.0
        extra[2 * k + 1, nf + k], extra[2 * k + 1, nf + 2 + k] = -1.0, -1.0
    a_ub = np.vstack([a_ub, extra])
    b_ub = np.concatenate([b_ub, [c0[0], -c0[0], c0[1], -c0[1]]])
    cost = np.zeros(nv)
    cost[nf + 2 :] = 1.0
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=[(None, None)] * nv, method="highs")
    if res.status == 0:
        x = res.x
        return Brace(com_xy=x[nf : nf + 2].copy(), capacity=cfg.safety, forces_world_n=x[:nf].reshape(n, 3))
    if not F.any():  # nothing pushes, and the weight alone is not carried with margin: no multiple to find
        return Brace(com_xy=c0.copy(), capacity=0.0, forces_world_n=np.zeros((n, 3)))
    # none: the CoM that carries the largest multiple of the push
    nv = nf + 3
    a_eq, b_eq, a_ub, b_ub = rows(nv, nf + 2, 0.0)
    cost = np.zeros(nv)
    cost[-1] = -1.0
    bounds = [(None, None)] * (nf + 2) + [(0.0, None)]
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status != 0:  # not even the weight alone (a polygon too small for the margin)
        return Brace(com_xy=c0.copy(), capacity=0.0, forces_world_n=np.zeros((n, 3)))
    x = res.x
    return Brace(com_xy=x[nf : nf + 2].copy(), capacity=float(x[-1]), forces_world_n=x[:nf].reshape(n, 3))


class CoMBrace:
    """The CoM reference's shift (world xy) toward the braced CoM while a push at the swing foot lasts.

    ``update`` once per control step: with a push it plans ``brace_com`` (every ``replan_s``) from the
    nominal CoM and moves the shift there through a critically damped filter (``omega_rad_s``) whose speed
    is limited (``speed_max_m_s``); without one the shift returns to zero the same way. A plan within
    ``engage_m`` of the nominal CoM is no shift, so where friction is ample (or nothing pushes) the shift
    stays exactly zero and the controller is the one without the brace. ``last`` is the latest plan.
    """

    def __init__(self, cfg: BraceConfig | None = None):
        self.cfg = cfg or BraceConfig()
        self.reset()

    def reset(self) -> None:
        self.offset_xy = np.zeros(2)  # m, world: the shift of the CoM reference
        self.vel_xy = np.zeros(2)  # m/s
        self._want_xy = np.zeros(2)
        self._t_plan = -math.inf
        self.last: Brace | None = None
        self.plans = 0
        # the shift, its velocity and its goal are all exactly zero (the common case: nothing to do per step)
        self.at_rest = True

    def update(
        self,
        t_s: float,
        dt_s: float,
        feet_world: np.ndarray,
        com_nominal_xy: np.ndarray,
        push_point_world: np.ndarray,
        push_force_world_n: np.ndarray | None,
        weight_n: float,
        mu: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(shift (2,) m, its velocity (2,) m/s) of the CoM reference, world xy, at ``t_s``."""
        cfg = self.cfg
        if push_force_world_n is None:
            self._t_plan = -math.inf
            if self.at_rest:  # the goal is zero already, and so are the shift and its velocity
                return self.offset_xy, self.vel_xy
            self._want_xy = np.zeros(2)
        elif t_s - self._t_plan >= cfg.replan_s - 1e-9 and len(_hull(np.asarray(feet_world, float)[:, :2])) < 3:
            # stance feet coincident or on one line (a degenerate state): no support polygon to plan in, no shift
            self._want_xy = np.zeros(2)
            self._t_plan = t_s
            self.last = None
        elif t_s - self._t_plan >= cfg.replan_s - 1e-9:
            b = brace_com(feet_world, com_nominal_xy, push_point_world, push_force_world_n, weight_n, mu, cfg)
            shift = b.com_xy - np.asarray(com_nominal_xy, float)
            self._want_xy = shift if np.linalg.norm(shift) > cfg.engage_m else np.zeros(2)
            self._t_plan = t_s
            self.last = b
            self.plans += 1
        if not (self._want_xy.any() or self.offset_xy.any() or self.vel_xy.any()):
            self.at_rest = True
            return self.offset_xy, self.vel_xy  # exactly zero: nothing to do
        self.at_rest = False
        w = cfg.omega_rad_s
        acc = w * w * (self._want_xy - self.offset_xy) - 2.0 * w * self.vel_xy
        self.vel_xy = self.vel_xy + dt_s * acc
        speed = float(np.linalg.norm(self.vel_xy))
        if speed > cfg.speed_max_m_s:
            self.vel_xy *= cfg.speed_max_m_s / speed
        self.offset_xy = self.offset_xy + dt_s * self.vel_xy
        if not self._want_xy.any() and np.linalg.norm(self.offset_xy) < 1e-6 and np.linalg.norm(self.vel_xy) < 1e-5:
            self.offset_xy, self.vel_xy = np.zeros(2), np.zeros(2)  # back home: exactly zero again
        return self.offset_xy, self.vel_xy


__all__ = ["Brace", "BraceConfig", "CoMBrace", "brace_com", "support_halfplanes"]
