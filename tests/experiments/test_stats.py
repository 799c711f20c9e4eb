"""experiments.stats against references written out in the test (reference_stats): the IQM
against a trimmed mean computed by sorting (and scipy's), the bootstrap intervals against a
plain percentile bootstrap over the same draws, the probability of improvement against the
Mann-Whitney statistic over every pair."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import trim_mean

import reference_stats as ref
from experiments import stats

#: a skewed sample with an outlier: its IQM (drop 2 of 9 at each end) is far from its mean
SKEWED = np.array([0.8, 1.1, 0.9, 1.3, 0.7, 1.0, 1.2, 9.0, 25.0])


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 8, 9, 12])
def test_the_iqm_is_the_mean_of_the_middle_half(n):
    x = np.random.default_rng(n).lognormal(0.0, 1.5, n)
    assert stats.iqm(x) == pytest.approx(ref.trimmed_mean(x), rel=1e-12)
    assert stats.iqm(x) == pytest.approx(trim_mean(x, 0.25), rel=1e-12)
    est = stats.interval_estimates({"x": x}, reps=50)["x"]
    assert est.point == pytest.approx(ref.trimmed_mean(x), rel=1e-12)


def test_the_iqm_is_not_the_mean():
    """What makes the two differ: with 9 runs the two lowest and two highest are dropped."""
    assert ref.trimmed_mean(SKEWED) == pytest.approx(np.mean([0.9, 1.0, 1.1, 1.2, 1.3]))
    assert stats.iqm(SKEWED) == pytest.approx(1.1, rel=1e-12)
    assert abs(np.mean(SKEWED) - 1.1) > 3
    assert stats.interval_estimates({"s": SKEWED}, reps=50)["s"].point == pytest.approx(1.1)


def test_runs_by_tasks_pool_every_score_before_trimming():
    m = np.random.default_rng(7).lognormal(0.0, 1.0, (6, 3))
    assert stats.iqm(m) == pytest.approx(ref.trimmed_mean(m), rel=1e-12)
    assert stats.iqm(m) == pytest.approx(trim_mean(m.ravel(), 0.25), rel=1e-12)


@pytest.mark.parametrize("shape, seed", [((9,), 0), ((5, 3), 4), ((12,), 11)])
def test_the_interval_is_a_percentile_bootstrap_of_the_iqm(shape, seed):
    s = np.random.default_rng(seed).lognormal(0.0, 1.0, shape)
    if len(shape) == 1:
        s[0] = 30.0  # an outlier the IQM trims and the mean would not
    est = stats.interval_estimates({"a": s}, reps=400, seed=seed)["a"]
    lo, hi = ref.bootstrap_interval(s, reps=400, seed=seed)
    assert (est.lo, est.hi) == pytest.approx((lo, hi), rel=1e-12)
    assert est.lo <= est.point <= est.hi


def _median_of_task_means(s: np.ndarray) -> float:
    s = np.asarray(s, float)
    means = sorted(float(c.mean()) for c in (s[:, None] if s.ndim == 1 else s).T)
    k = len(means)
    return means[k // 2] if k % 2 else (means[k // 2 - 1] + means[k // 2]) / 2


@pytest.mark.parametrize("aggregate, func", [("mean", lambda s: float(np.mean(s))),
                                             ("median", _median_of_task_means)])
@pytest.mark.parametrize("shape", [(9,), (4, 3)])
def test_the_other_aggregates_have_their_own_point_and_interval(aggregate, func, shape):
    """"mean" pools runs x tasks; "median" is rliable's, the median of the tasks' means (for
    one task the mean over runs, as the docstring says)."""
    s = SKEWED if shape == (9,) else np.random.default_rng(2).lognormal(0.0, 1.0, shape)
    est = stats.interval_estimates({"s": s}, aggregate=aggregate, reps=300, seed=3)["s"]
    assert est.point == pytest.approx(func(s), rel=1e-12)
    assert (est.lo, est.hi) == pytest.approx(ref.bootstrap_interval(s, func, reps=300, seed=3),
                                             rel=1e-12)


def test_non_finite_runs_are_dropped_and_one_run_has_no_spread():
    est = stats.interval_estimates({"a": np.r_[SKEWED, np.nan], "b": np.array([2.5, np.nan])},
                                   reps=200)
    assert est["a"].point == pytest.approx(1.1)
    assert (est["a"].lo, est["a"].hi) == pytest.approx(
        ref.bootstrap_interval(SKEWED, reps=200), rel=1e-12)
    assert (est["b"].point, est["b"].lo, est["b"].hi) == (2.5, 2.5, 2.5)


def test_a_curve_band_is_each_points_own_interval():
    curves = np.random.default_rng(5).lognormal(0.0, 1.0, (7, 3))
    curves[2, 1] = np.nan  # a shorter run: dropped at that point only
    center, lo, hi = stats.curve_band(curves, reps=100, seed=2)
    for j in range(3):
        col = curves[:, j][np.isfinite(curves[:, j])]
        assert center[j] == pytest.approx(ref.trimmed_mean(col), rel=1e-12)
        assert (lo[j], hi[j]) == pytest.approx(ref.bootstrap_interval(col, reps=100, seed=2 + j),
                                               rel=1e-12)


@pytest.mark.parametrize("nx, ny, tasks, seed", [(5, 5, 1, 0), (6, 4, 1, 1), (4, 4, 3, 2)])
def test_the_probability_of_improvement_is_the_mann_whitney_statistic(nx, ny, tasks, seed):
    rng = np.random.default_rng(seed)
    x = np.round(rng.normal(0.5, 1.0, (nx, tasks)), 1)  # rounded: some ties, counted half
    y = np.round(rng.normal(0.0, 1.0, (ny, tasks)), 1)
    p = stats.probability_of_improvement(x, y, reps=300, seed=seed)
    assert p.point == pytest.approx(ref.p_better(x, y), rel=1e-12)
    assert (p.lo, p.hi) == pytest.approx(ref.p_better_interval(x, y, reps=300, seed=seed),
                                         rel=1e-12)
    # the other way round is the complement, pair by pair
    assert stats.probability_of_improvement(y, x, reps=50).point == pytest.approx(1 - p.point)
    assert stats.verdict(p) == ref.verdict(p.lo, p.hi)


def test_p_counts_ties_as_half():
    assert stats.probability_of_improvement([1.0, 2.0], [1.0, 2.0], reps=20).point == 0.5
    assert stats.probability_of_improvement([3.0, 3.0], [1.0, 3.0], reps=20).point == 0.75


def _rliable_interval(data, func, *, reps: int, seed: int, ci: float = 0.95):
    """rliable.library.get_interval_estimates itself, its draws seeded as the module seeds
    them (numpy's global generator from ``seed``)."""
    import warnings

    from rliable import library

    key = "k"
    with warnings.catch_warnings(), stats._seeded_global(seed):
        warnings.simplefilter("ignore", FutureWarning)
        _, ivals = library.get_interval_estimates({key: data}, func, reps=reps,
                                                  confidence_interval_size=ci,
                                                  random_state=np.random.RandomState(seed))
    return tuple(float(v) for v in np.asarray(ivals[key]).reshape(2))


@pytest.mark.parametrize("shape, seed", [((5, 1), 0), ((5, 13), 1), ((2, 3), 2), ((9, 4), 3)])
def test_the_intervals_are_rliables_own_to_the_last_bit(shape, seed):
    """The intervals, computed as one array operation over every replication, are those of
    rliable's loop over replications: its draws, its statistic, its percentiles."""
    pytest.importorskip("arch")
    from rliable import metrics

    s = np.random.default_rng(seed).lognormal(0.0, 1.0, shape)
    for aggregate, f in (("iqm", metrics.aggregate_iqm), ("mean", metrics.aggregate_mean),
                         ("median", metrics.aggregate_median)):
        est = stats.interval_estimates({"s": s}, aggregate=aggregate, reps=200, ci=0.9,
                                       seed=seed)["s"]
        assert (est.lo, est.hi) == _rliable_interval(s, lambda x: np.array([f(x)]), reps=200,
                                                     seed=seed, ci=0.9), aggregate


@pytest.mark.parametrize("nx, ny, tasks", [(1, 5, 4), (5, 1, 1), (5, 5, 3), (3, 3, 1)])
def test_the_p_intervals_are_rliables_own_to_the_last_bit(nx, ny, tasks):
    """One run against five (a controller against the references' seeds), five against one,
    and equal numbers of runs: every replication at once, rliable's interval exactly."""
    pytest.importorskip("arch")
    from rliable import metrics

    rng = np.random.default_rng(nx * 10 + ny)
    x = np.round(rng.normal(0.3, 1.0, (nx, tasks)), 1)  # ties, counted half
    y = np.round(rng.normal(0.0, 1.0, (ny, tasks)), 1)
    p = stats.probability_of_improvement(x, y, reps=200, seed=4)
    assert (p.lo, p.hi) == _rliable_interval(
        [x, y], lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=200,
        seed=4)
