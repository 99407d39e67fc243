"""Intervals and paired tests against textbook values and seeded simulations of the estimators."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from pedibench.report.stats import bootstrap_ci, mcnemar_exact, mcnemar_p, paired_difference, rate_ci, wilson_ci


@pytest.mark.parametrize(
    ("k", "n", "lo", "hi"),
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (Wilson score, no continuity correction)
    [(81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611), (1, 29, 0.0061, 0.1718)],
)
def test_wilson_matches_textbook(k, n, lo, hi):
    got = wilson_ci(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-5)


def test_wilson_edges_and_bad_counts():
    assert wilson_ci(0, 0) is None
    assert wilson_ci(5, 5)[1] == 1.0 and wilson_ci(0, 5)[0] == 0.0
    assert rate_ci([True, False, False, False]) == wilson_ci(1, 4)
    with pytest.raises(ValueError):
        wilson_ci(6, 5)


def test_wilson_coverage_on_simulated_counts():
    rng = np.random.default_rng(0)
    for p, n in ((0.1, 50), (0.5, 30), (0.03, 100)):
        ks = rng.binomial(n, p, size=4000)
        cover = np.mean([lo <= p <= hi for lo, hi in (wilson_ci(int(k), n) for k in ks)])
        assert 0.92 <= cover <= 0.985, (p, n, cover)


# true mean, median and 90th percentile of the two sampled distributions
TRUTH = {
    "normal": {"mean": 0.02, "median": 0.02, "p90": 0.02 + 0.01 * sps.norm.ppf(0.9)},
    "exponential": {"mean": 0.02, "median": 0.02 * math.log(2), "p90": 0.02 * math.log(10)},
}


@pytest.mark.parametrize("dist", ["normal", "exponential"])
@pytest.mark.parametrize("stat", ["mean", "median", "p90"])
def test_bootstrap_covers_known_statistic(dist, stat):
    """300 seeded samples of 60: the 95 % BCa interval covers the true value about 95 % of the time."""
    rng = np.random.default_rng(1)
    n_rep, cover = 300, 0
    for r in range(n_rep):
        x = rng.normal(0.02, 0.01, 60) if dist == "normal" else rng.exponential(0.02, 60)
        lo, hi = bootstrap_ci(x, stat, n_boot=1000, seed=r)
        cover += lo <= TRUTH[dist][stat] <= hi
    # binomial sd of the coverage over 300 replications is 1.3 %; the bootstrap of a p90 from
    # 60 values is known to under-cover a little (about 92 %), so the band is 0.90-0.985
    assert 0.90 <= cover / n_rep <= 0.985, cover / n_rep


def test_bootstrap_agrees_with_scipy_bca_and_normal_theory():
    x = np.random.default_rng(2).exponential(0.02, 80)
    ours = bootstrap_ci(x, "mean", n_boot=20000)
    ref = sps.bootstrap((x,), np.mean, method="BCa", n_resamples=20000, rng=np.random.default_rng(5))
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert ours == pytest.approx((ref.confidence_interval.low, ref.confidence_interval.high), abs=0.03 * width)
    # and the t interval (the mean of 80 values is close to normal): same width within 10 %
    t = sps.t.ppf(0.975, 79) * x.std(ddof=1) / math.sqrt(80)
    assert ours[1] - ours[0] == pytest.approx(2 * t, rel=0.10)


def test_bootstrap_is_deterministic_and_handles_small_samples():
    x = [0.01, 0.03, 0.02, 0.05, None, float("nan"), 0.04]
    assert bootstrap_ci(x) == bootstrap_ci(x)  # fixed seed: summaries do not change between runs
    lo, hi = bootstrap_ci(x)
    assert 0.01 <= lo < np.mean([0.01, 0.03, 0.02, 0.05, 0.04]) < hi <= 0.05
    assert bootstrap_ci([0.02]) is None and bootstrap_ci([]) is None
    assert bootstrap_ci([0.02, 0.02, 0.02]) == (0.02, 0.02)
    with pytest.raises(ValueError):
        bootstrap_ci(x, "mode")


def _paired_sample(rng, n=60, shift=0.0):
    """Errors of two controllers on the same targets: a shared per-target difficulty plus noise."""
    difficulty = rng.exponential(0.02, n)
    a = difficulty + rng.normal(0, 0.002, n)
    b = difficulty + rng.normal(0, 0.002, n) + shift
    return a, b


def test_paired_test_finds_a_planted_difference():
    a, b = _paired_sample(np.random.default_rng(3), shift=0.0015)
    d = paired_difference(a, b)
    assert d.significant and d.wilcoxon_p < 1e-3
    assert d.ci95[0] < -0.0015 < d.ci95[1] < 0  # interval covers the planted -1.5 mm and excludes 0
    # unpaired, the same shift is lost in the between-target spread
    assert sps.mannwhitneyu(a, b).pvalue > 0.05


def test_paired_test_sees_nothing_in_identical_runs_and_noise():
    a, _ = _paired_sample(np.random.default_rng(4))
    same = paired_difference(a, a.copy())
    assert same.mean_diff == 0.0 and same.wilcoxon_p == 1.0 and not same.significant
    assert same.ci95 == (0.0, 0.0)
    # no planted shift: false alarms at about the nominal 5 % over 200 seeded samples
    rng = np.random.default_rng(5)
    alarms = sum(paired_difference(*_paired_sample(rng, n=40)).significant for _ in range(200))
    assert alarms <= 20, alarms  # 5 % of 200 is 10; sd 3


def test_paired_difference_rejects_bad_input():
    with pytest.raises(ValueError):
        paired_difference([1.0, 2.0], [1.0])
    with pytest.raises(ValueError):
        paired_difference([], [])


def test_mcnemar_hand_computed_table():
    # 10 discordant pairs, 1 one way and 9 the other: p = 2 (C(10,0) + C(10,1)) / 2^10 = 22/1024
    assert mcnemar_p(1, 9) == pytest.approx(22 / 1024, rel=1e-12)
    assert mcnemar_p(9, 1) == mcnemar_p(1, 9)
    assert mcnemar_p(0, 0) == 1.0 and mcnemar_p(3, 3) == 1.0
    assert mcnemar_p(0, 6) == pytest.approx(2 / 64)
    assert mcnemar_p(0, 6) == pytest.approx(sps.binomtest(0, 6, 0.5).pvalue)
    fell_a = [True] * 1 + [False] * 9 + [True] * 5 + [False] * 85  # 1 only-A, 9 only-B, 5 both, 85 neither
    fell_b = [False] * 1 + [True] * 9 + [True] * 5 + [False] * 85
    m = mcnemar_exact(fell_a, fell_b)
    assert (m.n_pairs, m.count_a, m.count_b, m.only_a, m.only_b) == (100, 6, 14, 1, 9)
    assert m.p == pytest.approx(22 / 1024) and m.significant
