"""Confidence intervals and paired tests for benchmark figures (pure functions of numbers).

- ``bootstrap_ci``: BCa (bias-corrected, accelerated) bootstrap interval for the mean,
  median or 90th percentile of a sample, with a fixed seeded generator so a summary
  computed twice from the same rows is identical.
- ``wilson_ci``: Wilson score interval for a rate k/n (good coverage near 0 and 1,
  where most of our fall rates sit).
- ``paired_difference``: mean of paired differences a - b, its BCa interval and the
  Wilcoxon signed-rank test.
- ``mcnemar_exact``: exact McNemar test for a paired yes/no outcome (falls, reached).

Every interval is returned as ``(lo, hi)`` floats, or ``None`` where the sample is too
small to say anything (fewer than two values for a bootstrap, n = 0 for a rate).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

LEVEL = 0.95  # every interval pedibench reports
N_BOOT = 2000  # bootstrap resamples; the endpoints' Monte Carlo error is ~2 % of the width
SEED = 0  # one fixed seed: a summary is a deterministic function of its rows

_NORMAL = NormalDist()


def _p90(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.percentile(x, 90, axis=axis)


STATISTICS: dict[str, Callable[..., np.ndarray]] = {"mean": np.mean, "median": np.median, "p90": _p90}


def _finite(values: Sequence[float] | np.ndarray) -> np.ndarray:
    """The values as a float array, without None, NaN and infinities."""
    v = np.array([np.nan if x is None else x for x in values], dtype=float)
    return v[np.isfinite(v)]


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    stat: str = "mean",
    level: float = LEVEL,
    n_boot: int = N_BOOT,
    seed: int = SEED,
    method: str = "bca",
) -> tuple[float, float] | None:
    """Bootstrap interval of ``stat`` ("mean", "median", "p90") over the finite ``values``.

    ``method``: "bca" (default; corrects the bias and skew of the bootstrap distribution, which
    matters for tracking errors: they are positive and right-skewed) or "percentile".
    None for fewer than two values. A sample with no spread gives ``(v, v)``.
    """
    if stat not in STATISTICS:
        raise ValueError(f"unknown statistic {stat!r}; valid: {', '.join(STATISTICS)}")
    if method not in ("bca", "percentile"):
        raise ValueError(f"unknown bootstrap method {method!r}; valid: bca, percentile")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level {level} is not in (0, 1)")
    x = _finite(values)
    n = len(x)
    if n < 2:
        return None
    f = STATISTICS[stat]
    theta = float(f(x))
    if np.ptp(x) == 0.0:
        return (theta, theta)
    rng = np.random.default_rng(seed)
    boot = f(x[rng.integers(0, n, size=(n_boot, n))], axis=-1)
    alpha = 1.0 - level
    q = np.array([alpha / 2, 1.0 - alpha / 2])
    if method == "bca":
        # bias correction: where the estimate sits in its bootstrap distribution (ties count half)
        frac = (np.sum(boot < theta) + 0.5 * np.sum(boot == theta)) / n_boot
        frac = min(max(frac, 0.5 / n_boot), 1.0 - 0.5 / n_boot)
        z0 = _NORMAL.inv_cdf(frac)
        # acceleration from the jackknife (leave-one-out estimates, an (n, n-1) matrix)
        loo = np.broadcast_to(x, (n, n))[~np.eye(n, dtype=bool)].reshape(n, n - 1)
        jack = f(loo, axis=-1)
        d = jack.mean() - jack
        den = 6.0 * float(np.sum(d**2)) ** 1.5
        a = float(np.sum(d**3)) / den if den > 0 else 0.0
        z = np.array([_NORMAL.inv_cdf(p) for p in q])
        q = np.array([_NORMAL.cdf(z0 + (z0 + zi) / (1.0 - a * (z0 + zi))) for zi in z])
    lo, hi = np.quantile(boot, q)
    return (float(lo), float(hi))


def wilson_ci(k: int, n: int, level: float = LEVEL) -> tuple[float, float] | None:
    """Wilson score interval for the rate ``k / n``; None for n = 0."""
    if n < 0 or k < 0 or k > n:
        raise ValueError(f"not a count: {k} of {n}")
    if n == 0:
        return None
    z = _NORMAL.inv_cdf(1.0 - (1.0 - level) / 2)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # clamp the last float bit so k = 0 gives exactly 0 and k = n exactly 1
    return (max(0.0, centre - half) if k else 0.0, min(1.0, centre + half) if k < n else 1.0)


def rate_ci(flags: Sequence[bool], level: float = LEVEL) -> tuple[float, float] | None:
    """Wilson interval of the fraction of true ``flags``."""
    return wilson_ci(int(sum(bool(f) for f in flags)), len(flags), level)


@dataclass(frozen=True)
class PairedDifference:
    """a - b over paired samples: lower a is better when the values are errors."""

    n_pairs: int
    mean_a: float
    mean_b: float
    mean_diff: float  # mean of a - b
    ci95: tuple[float, float] | None  # BCa interval of mean_diff
    median_diff: float
    wilcoxon_p: float  # two-sided Wilcoxon signed-rank; 1.0 when every difference is zero

    @property
    def significant(self) -> bool:
        """Both the interval and the signed-rank test (at 5 %) say the difference is not zero."""
        return bool(self.ci95 is not None and (self.ci95[0] > 0 or self.ci95[1] < 0) and self.wilcoxon_p < 1.0 - LEVEL)

    @property
    def tests_disagree(self) -> bool:
        ci_excludes = self.ci95 is not None and (self.ci95[0] > 0 or self.ci95[1] < 0)
        return ci_excludes != (self.wilcoxon_p < 1.0 - LEVEL)

    def as_dict(self) -> dict:
        return {
            "n_pairs": self.n_pairs,
            "mean_a": self.mean_a,
            "mean_b": self.mean_b,
            "mean_diff": self.mean_diff,
            "mean_diff_ci95": list(self.ci95) if self.ci95 else None,
            "median_diff": self.median_diff,
            "wilcoxon_p": self.wilcoxon_p,
            "significant": self.significant,
        }


def paired_difference(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, seed: int = SEED
) -> PairedDifference:
    """Paired comparison of two equally long samples (pair i is a[i], b[i]); needs >= 1 pair."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be two 1-d arrays of one length, got {a.shape} and {b.shape}")
    if len(a) == 0 or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("paired samples must be non-empty and finite")
    d = a - b
    nonzero = d[d != 0.0]
    if len(nonzero) == 0:
        p = 1.0
    else:
        from scipy.stats import wilcoxon

        p = float(wilcoxon(nonzero, zero_method="wilcox", alternative="two-sided").pvalue)
    return PairedDifference(
        n_pairs=len(d),
        mean_a=float(a.mean()),
        mean_b=float(b.mean()),
        mean_diff=float(d.mean()),
        ci95=bootstrap_ci(d, "mean", seed=seed),
        median_diff=float(np.median(d)),
        wilcoxon_p=p,
    )


@dataclass(frozen=True)
class McNemar:
    """Paired yes/no outcomes: ``only_a`` pairs where only A had it, ``only_b`` where only B did."""

    n_pairs: int
    count_a: int  # pairs where A had the outcome (e.g. fell)
    count_b: int
    only_a: int
    only_b: int
    p: float  # exact two-sided p (binomial on the discordant pairs)

    @property
    def significant(self) -> bool:
        return self.p < 1.0 - LEVEL

    def as_dict(self) -> dict:
        return {
            "n_pairs": self.n_pairs,
            "count_a": self.count_a,
            "count_b": self.count_b,
            "only_a": self.only_a,
            "only_b": self.only_b,
            "mcnemar_p": self.p,
            "significant": self.significant,
        }


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> McNemar:
    """Exact McNemar test of paired outcomes ``a[i]``, ``b[i]``."""
    if len(a) != len(b):
        raise ValueError(f"paired outcomes of different lengths {len(a)} and {len(b)}")
    a_, b_ = [bool(x) for x in a], [bool(x) for x in b]
    only_a = sum(x and not y for x, y in zip(a_, b_, strict=True))
    only_b = sum(y and not x for x, y in zip(a_, b_, strict=True))
    return McNemar(len(a_), sum(a_), sum(b_), only_a, only_b, mcnemar_p(only_a, only_b))


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Two-sided exact p: 2 P(X <= min) for X ~ Binomial(only_a + only_b, 1/2), capped at 1."""
    m = only_a + only_b
    if m == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(m, i) for i in range(k + 1)) / 2.0**m
    return min(1.0, 2.0 * tail)
