"""Plane geometry of a support polygon (feet on the ground, seen from above), shared by ``wbc_qp`` and ``mpc_wbc``."""

from __future__ import annotations

import math

import numpy as np

from pedibench.control.stance import support_margin


def incenter(triangle_xy: np.ndarray) -> np.ndarray:
    """(2,) the point of a triangle (3, 2) farthest from its edges (margin = inradius): the side lengths'
    weighted mean of the vertices. On Python floats: ``wbc_qp`` calls it at every step, and numpy's per-call cost
    on 2-vectors was most of it; it equals the array formula bit for bit on the reference build
    (tests/test_wbc_float_paths.py)."""
    (ax, ay), (bx, by), (cx, cy) = np.asarray(triangle_xy, float).tolist()
    la = math.sqrt((bx - cx) * (bx - cx) + (by - cy) * (by - cy))
    lb = math.sqrt((cx - ax) * (cx - ax) + (cy - ay) * (cy - ay))
    lc = math.sqrt((ax - bx) * (ax - bx) + (ay - by) * (ay - by))
    s = la + lb + lc
    return np.array([(la * ax + lb * bx + lc * cx) / s, (la * ay + lb * by + lc * cy) / s])


def distance_to_hull(p: np.ndarray, pts: np.ndarray) -> float:
    """Distance (m) from ``p`` (2,) to the support of ``pts`` (k, 2): a point, a segment or a triangle (0 inside)."""
    if len(pts) == 1:
        return float(np.linalg.norm(p - pts[0]))
    if len(pts) >= 3 and support_margin(p, pts[:3]) >= 0:
        return 0.0
    best = np.inf
    for i in range(len(pts)):
        a, b = pts[i], pts[(i + 1) % len(pts)]
        t = np.clip((p - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(p - (a + t * (b - a)))))
    return best
