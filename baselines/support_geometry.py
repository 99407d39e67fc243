"""Plane geometry of a support polygon (feet on the ground, seen from above), shared by ``wbc_qp`` and ``mpc_wbc``."""

from __future__ import annotations

import numpy as np

from pedibench.control.stance import support_margin


def incenter(triangle_xy: np.ndarray) -> np.ndarray:
    """(2,) the point of a triangle (3, 2) farthest from its edges (margin = inradius)."""
    a, b, c = triangle_xy
    la, lb, lc = np.linalg.norm(b - c), np.linalg.norm(c - a), np.linalg.norm(a - b)
    return (la * a + lb * b + lc * c) / (la + lb + lc)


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
