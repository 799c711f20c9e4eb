"""experiments.stats where the mutation run (docs/mutation.md) found it unchecked: the numpy
bootstrap that stands in where rliable's cannot run, that rliable's is the one used where it
runs, a confidence level other than 95 %, the verdict at its boundaries, and the helpers of
the reports (curve bands, moving averages, performance profiles, printed estimates), each
against a computation written out here."""
from __future__ import annotations

import math
import statistics

import numpy as np
import pytest

import reference_stats as ref
from experiments import stats

X = np.array([0.3, 1.9, 0.8, 2.4, 1.1, 0.2, 5.0])
Y = np.array([0.1, 0.9, 0.4, 1.6, 0.0])


def _rliable_runs() -> bool:
    """Whether rliable's bootstrap runs here with the arguments the module passes it."""
    try:
        from rliable import library

        library.get_interval_estimates({"a": np.arange(6.0)[:, None]}, lambda x: np.array([x.mean()]),
                                       reps=3, confidence_interval_size=0.9,
                                       random_state=np.random.RandomState(0))
    except Exception:  # noqa: BLE001 - any failure of rliable/arch: the fallback's case
        return False
    return True


@pytest.fixture
def numpy_backend(monkeypatch):
    """The module as it runs where rliable's bootstrap fails (put back after the test)."""
    stats._load_rliable()
    monkeypatch.setattr(stats, "rly", stats.rly)
    monkeypatch.setattr(stats, "_backend", stats._backend)
    stats._disable_rliable(TypeError("an arch that\n  refuses random_state " + "x" * 90))


def test_rliable_bootstrap_is_the_one_used_where_it_runs():
    if not _rliable_runs():
        pytest.skip("rliable's bootstrap does not run here")
    est = stats.interval_estimates({"x": X}, reps=60, ci=0.9, seed=4)["x"]
    p = stats.probability_of_improvement(X, Y, reps=60, ci=0.8, seed=5)
    assert stats.bootstrap_backend() == stats._RLIABLE
    assert (est.lo, est.hi) == pytest.approx(ref.bootstrap_interval(X, reps=60, seed=4, ci=0.9),
                                             rel=1e-12)
    assert (p.point, p.lo, p.hi) == pytest.approx(
        (ref.p_better(X, Y), *ref.p_better_interval(X, Y, reps=60, seed=5, ci=0.8)), rel=1e-12)


def test_the_numpy_bootstrap_is_a_percentile_bootstrap_too(numpy_backend):
    said = ("an arch that refuses random_state " + "x" * 90)[:80]  # white space collapsed, 80 kept
    assert stats.bootstrap_backend() == (
        f"numpy stratified percentile bootstrap (rliable.library failed: TypeError: {said})")
    m = np.random.default_rng(3).lognormal(0.0, 1.0, (6, 2))
    for s, ci in ((X, 0.9), (m, 0.95)):
        est = stats.interval_estimates({"s": s}, reps=80, ci=ci, seed=2)["s"]
        assert est.point == pytest.approx(ref.trimmed_mean(s), rel=1e-12)
        assert (est.lo, est.hi) == pytest.approx(ref.bootstrap_interval(s, reps=80, seed=2, ci=ci),
                                                 rel=1e-12)
    mean = stats.interval_estimates({"s": X}, aggregate="mean", reps=50, seed=1)["s"]
    assert (mean.lo, mean.hi) == pytest.approx(
        ref.bootstrap_interval(X, lambda s: float(np.mean(s)), reps=50, seed=1), rel=1e-12)
    x2, y2 = np.c_[X[:5], Y], np.c_[Y, X[2:]]  # two tasks, resampled within each
    for (a, b), ci in (((X, Y), 0.8), ((x2, y2), 0.95)):
        p = stats.probability_of_improvement(a, b, reps=70, ci=ci, seed=6)
        assert (p.point, p.lo, p.hi) == pytest.approx(
            (ref.p_better(a, b), *ref.p_better_interval(a, b, reps=70, seed=6, ci=ci)), rel=1e-12)
        assert p.lo < p.hi


@pytest.mark.filterwarnings("error")  # quietly: nothing is computed on an empty side
@pytest.mark.parametrize("x, y", [([np.nan, np.nan], [1.0, 2.0]), ([1.0, 2.0], [np.nan]),
                                  ([np.nan], [np.nan])])
def test_nothing_to_compare_gives_no_probability(x, y):
    p = stats.probability_of_improvement(x, y, reps=20)
    assert all(math.isnan(v) for v in (p.point, p.lo, p.hi))
    assert stats.verdict(p) == "n/a"


def test_a_method_without_scores_gets_no_estimate_and_the_others_theirs():
    est = stats.interval_estimates({"none": [], "nan": [np.nan, np.nan], "x": X}, reps=40, seed=1)
    assert list(est) == ["none", "nan", "x"]
    for name in ("none", "nan"):
        assert all(math.isnan(v) for v in (est[name].point, est[name].lo, est[name].hi))
    assert (est["x"].lo, est["x"].hi) == pytest.approx(ref.bootstrap_interval(X, reps=40, seed=1),
                                                       rel=1e-12)


@pytest.mark.parametrize("lo, hi, word", [(0.5, 0.9, "inconclusive"), (0.51, 0.9, "supported"),
                                          (1.0, 1.0, "supported"), (0.1, 0.5, "inconclusive"),
                                          (0.1, 0.49, "rejected"), (0.0, 0.0, "rejected"),
                                          (0.2, 0.8, "inconclusive")])
def test_the_verdict_at_its_boundaries(lo, hi, word):
    assert stats.verdict(stats.Estimate((lo + hi) / 2, lo, hi)) == word
    assert stats.verdict(stats.Estimate(math.nan, lo, hi)) == "n/a"


def test_a_curve_band_at_another_level_and_its_defaults():
    curves = np.random.default_rng(8).lognormal(0.0, 1.0, (6, 4))
    curves[1:, 2] = np.nan  # one run at that point: no spread
    curves[:, 3] = np.nan  # none: nan
    center, lo, hi = stats.curve_band(curves, reps=40, ci=0.8)
    for j in (0, 1):
        assert center[j] == pytest.approx(ref.trimmed_mean(curves[:, j]), rel=1e-12)
        assert (lo[j], hi[j]) == pytest.approx(
            ref.bootstrap_interval(curves[:, j], reps=40, seed=j, ci=0.8), rel=1e-12)
    assert center[2] == lo[2] == hi[2] == curves[0, 2]
    assert all(math.isnan(v[3]) for v in (center, lo, hi))
    mean, mlo, mhi = stats.curve_band(curves[:, :1], aggregate="mean", reps=40)
    assert mean[0] == pytest.approx(float(np.mean(curves[:, 0])), rel=1e-12)
    assert (mlo[0], mhi[0]) == pytest.approx(ref.bootstrap_interval(
        curves[:, 0], lambda s: float(np.mean(s)), reps=40, seed=0), rel=1e-12)
    assert stats.curve_band([[1, 2], [3, 4]], reps=5)[0].dtype == float  # integer input
    with pytest.raises(ValueError, match=r"curves must be \[runs, points\], got shape \(3,\)"):
        stats.curve_band(np.ones(3))


@pytest.mark.parametrize("window, z", [(1, 1.96), (3, 1.96), (4, 2.5)])
def test_the_moving_average_band_is_a_normal_interval_over_the_trailing_window(window, z):
    x = [2.0, 5.0, 1.0, 4.0, 4.0, 9.0, 0.5]
    mean, lo, hi = stats.moving_average_band(np.array(x), window, z=z)
    for i in range(len(x)):
        w = x[max(0, i - window + 1): i + 1]
        half = z * statistics.stdev(w) / math.sqrt(len(w)) if len(w) > 1 else 0.0
        m = statistics.fmean(w)
        assert (mean[i], lo[i], hi[i]) == pytest.approx((m, m - half, m + half), rel=1e-12)


def test_the_moving_average_band_defaults_and_refusal():
    x = np.arange(25.0) ** 1.5
    mean, lo, _ = stats.moving_average_band(x)  # 20 points, z = 1.96
    w = x[5:25]
    assert mean[24] == pytest.approx(statistics.fmean(w))
    assert lo[24] == pytest.approx(statistics.fmean(w) - 1.96 * statistics.stdev(w) / math.sqrt(20))
    assert stats.moving_average_band([1, 2])[0].dtype == float
    with pytest.raises(ValueError, match="window must be >= 1, got 0"):
        stats.moving_average_band(x, 0)


@pytest.mark.parametrize("x, share", [([1.0, 2.0, 2.0, 1.0], 2 / 3), ([3.0, 2.0, 1.0], 0.0),
                                      ([0, 1, 1, 2, 3], 1.0), ([5.0], 1.0), ([], 1.0),
                                      ([1, 0, 1, 0, 1], 0.5)])
def test_the_monotonic_fraction_counts_the_steps_that_do_not_go_down(x, share):
    assert stats.monotonic_fraction(x) == pytest.approx(share)


def test_the_performance_profile_is_the_share_strictly_above_each_tau():
    s = np.array([[1.0, np.nan], [3.0, 2.0], [2.0, 5.0]])  # five finite scores
    taus = np.array([0, 1, 2, 4.5, 5])
    assert stats.performance_profile(s, taus).tolist() == pytest.approx([1.0, 0.8, 0.4, 0.2, 0.0])
    assert np.isnan(stats.performance_profile([np.nan, np.nan], [1, 2, 3])).tolist() == [True] * 3


def test_an_estimate_prints_its_point_and_interval():
    assert stats.Estimate(1.23456, 0.98765, 2.5).fmt() == "1.23 [0.988, 2.5]"
    assert stats.Estimate(1.23456, 0.98765, 2.5).fmt(".1f") == "1.2 [1.0, 2.5]"
    assert stats.Estimate(math.nan, 0.0, 1.0).fmt() == "n/a"
    assert stats.Estimate.fmt_stored({"point": 0.5, "lo": 0.25, "hi": 1}) == "0.5 [0.25, 1]"
    assert stats.Estimate.fmt_stored({"point": 0.5, "lo": 0.25, "hi": 1}, ".2f") == "0.50 [0.25, 1.00]"
    assert stats.Estimate.fmt_stored({"point": None, "lo": None, "hi": None}) == "n/a"
    assert stats.Estimate.fmt_stored({"point": 2, "lo": None, "hi": 3}) == "2 [nan, 3]"
    assert stats.Estimate.fmt_stored(None) == stats.Estimate.fmt_stored({}) == "-"
