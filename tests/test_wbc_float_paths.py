"""The per-step geometry of ``wbc_qp`` on Python floats equals the numpy formulas it replaces, to the bit.

The controller computes the support triangle's incenter and CoM margin, the CoM support rows and the friction
estimate's slide test on floats (numpy's per-call overhead on 2-vectors was most of their cost). Each must give
exactly what the array formula gives, so that no result moves: checked here on random inputs at several scales.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pedibench.baselines.friction_estimate import slide_against, slides_against
from pedibench.baselines.support_geometry import incenter
from pedibench.baselines.wbc_qp import _norm, triangle_margin
from pedibench.baselines.wbc_tasks import VariableLayout, com_support

from pedibench.control.stance import support_margin

N_CASES = 3000


def _triangles(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        scale = 10.0 ** rng.uniform(-1.5, 0.5)
        tri = rng.standard_normal((3, 2)) * scale + rng.standard_normal(2)
        out.append(tri)
    return out


def _incenter_arrays(triangle_xy: np.ndarray) -> np.ndarray:
    """The array formula of ``incenter`` (numpy norms of 2-vectors), as it was before the float path."""
    a, b, c = triangle_xy
    la, lb, lc = np.linalg.norm(b - c), np.linalg.norm(c - a), np.linalg.norm(a - b)
    return (la * a + lb * b + lc * c) / (la + lb + lc)


def _com_support_arrays(lay, J_xy, com_xy, vcom_xy, drift_xy, polygon_xy, margin_m, horizon_s, acc_max_m_s2):
    """The array formula of ``com_support`` (numpy dots per edge), as it was before the float path."""
    T = horizon_s
    centre = polygon_xy.mean(axis=0)
    k = len(polygon_xy)
    C = np.zeros((k, lay.nx))
    d = np.zeros(k)
    for i in range(k):
        a, b = polygon_xy[i], polygon_xy[(i + 1) % k]
        n = np.array([a[1] - b[1], b[0] - a[0]])
        n /= math.sqrt(n @ n)
        if n @ (centre - a) < 0:
            n = -n
        need = 2.0 / T**2 * (margin_m - n @ (com_xy - a) - (n @ vcom_xy) * T)
        need = min(need, acc_max_m_s2)
        C[i, : lay.nv] = -(n @ J_xy)
        d[i] = n @ drift_xy - need
    return C, d


def test_norm_is_numpys_to_the_bit():
    rng = np.random.default_rng(0)
    for _ in range(N_CASES):
        x = rng.standard_normal(int(rng.integers(2, 7))) * 10.0 ** rng.uniform(-6, 3)
        assert _norm(x) == np.linalg.norm(x)
    assert _norm(np.zeros(3)) == 0.0


def test_incenter_and_margin_are_the_array_formulas_to_the_bit():
    rng = np.random.default_rng(1)
    n_inside = 0
    for tri in _triangles(rng, N_CASES):
        got = incenter(tri)
        assert got.dtype == np.float64 and got.shape == (2,)
        assert np.array_equal(got, _incenter_arrays(tri))
        # points inside (near the incenter) and outside (far off): both branches
        for p in (incenter(tri) + 0.1 * rng.standard_normal(2) * np.ptp(tri), rng.standard_normal(2) * 5.0):
            m = triangle_margin(p, tri)
            assert m == support_margin(p, tri)
            n_inside += m >= 0
    assert n_inside > N_CASES // 5  # the float branch was exercised, not only the fallback


@pytest.mark.parametrize("k", [3, 4])
def test_com_support_is_the_array_formula_to_the_bit(k):
    rng = np.random.default_rng(2 + k)
    lay = VariableLayout(18, k)
    for _ in range(N_CASES // 5):
        polygon = rng.standard_normal((k, 2)) * 0.3
        args = (
            rng.standard_normal((2, 18)),
            rng.standard_normal(2) * 0.2,
            rng.standard_normal(2) * 0.3,
            rng.standard_normal(2),
            polygon,
            0.03,
            0.25,
            float(rng.uniform(1.0, 30.0)),
        )
        block = com_support(lay, *args)
        C, d = _com_support_arrays(lay, *args)
        assert np.array_equal(block.C, C) and np.array_equal(block.d, d)


def test_slide_against_is_slides_against_to_the_bit():
    rng = np.random.default_rng(3)
    v = rng.standard_normal((N_CASES, 2)) * 10.0 ** rng.uniform(-4, 0, (N_CASES, 1))
    f = rng.standard_normal((N_CASES, 2)) * 10.0 ** rng.uniform(-2, 2, (N_CASES, 1))
    v[:10] = 0.0  # a foot at rest and a foot asked no force: never against
    f[10:20] = 0.0
    f[20:40] = -v[20:40] * 3.0  # exactly against: the boundary of the cone is far, these are inside
    want = slides_against(v, f)
    got = [slide_against(*v[i], *f[i]) for i in range(N_CASES)]
    assert got == want.tolist()
    assert 0 < sum(got) < N_CASES
