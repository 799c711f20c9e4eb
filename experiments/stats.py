"""Statistics across seeds: interquartile mean (IQM) with 95 % stratified-bootstrap CIs (rliable).

Scores are arranged as rliable expects them: ``[num_runs, num_tasks]`` per method (one task here,
the pendulum, so ``[num_seeds, 1]``). The point estimate is ``rliable.metrics.aggregate_iqm``; the
interval is rliable's percentile stratified bootstrap (``rliable.library.get_interval_estimates``).

rliable's bootstrap lives in ``rliable.library``, which needs ``arch``: arch 7.2 does not import
under pandas 3 (``deprecate_kwarg`` changed signature; the project pins pandas < 3), and arch 8
imports but no longer takes the ``random_state`` keyword that rliable 1.2 passes. Where rliable's
bootstrap cannot run we resample runs within each task ourselves (the same stratified percentile
bootstrap, numpy only) and say so in :func:`bootstrap_backend`, which reports print.

rliable 1.2's ``StratifiedBootstrap.update_indices`` draws its resamples from numpy's global
generator (``np.random.choice``), not from the ``random_state`` it is handed, so its intervals
moved with whatever had used that generator before (the same runs gave CIs that differed in the
second or third digit from one report to the next). Every rliable call here runs with the global
generator seeded from the call's seed and restored afterwards (``_seeded_global``). Every method
of a call draws from that same seed, so the same scores get the same interval whatever else the
call holds (a seed offset by the method's place gave one arm two intervals in one report).

rliable's bootstrap is computed here as one array operation over every replication
(:func:`_rliable_draws`, :func:`_iqm_rows`, :func:`_p_rows`), not by rliable's loop of one
Python call per replication (about 1 s per interval at 2000 replications): the same draws
(rliable's ``np.random.choice`` on the generator seeded with the call's seed, in its order),
the same statistic on each resample and the same percentiles, so the same interval;
``tests/experiments/test_stats.py`` checks it against ``rliable.library.get_interval_estimates``
itself. A probability of improvement between two methods with different numbers of runs,
both above one, interleaves draws of two ranges in a way no one array call reproduces: that
case runs rliable's own loop.
"""
from __future__ import annotations

import contextlib
import math
import warnings
from dataclasses import dataclass
from typing import Callable, Iterator, Mapping, Sequence

import numpy as np

_RLIABLE = "rliable.library.get_interval_estimates (stratified percentile bootstrap)"
rl_metrics = None  # rliable.metrics, imported on first use (it loads scipy: about 1.5 s)
rly = None  # rliable.library where it imports, else None (the numpy bootstrap)
_backend = ""


def _load_rliable() -> None:
    """Import rliable on first use rather than with this module, which every report and the
    CLI's parsing import."""
    global rl_metrics, rly, _backend
    if rl_metrics is not None:
        return
    from rliable import metrics  # noqa: PLC0415

    try:  # rliable.library needs a working `arch`
        from rliable import library  # noqa: PLC0415

        rly, _backend = library, _RLIABLE
    except Exception as err:  # noqa: BLE001 - any import-time failure of arch/pandas
        _backend = (f"numpy stratified percentile bootstrap (rliable.library unavailable: "
                    f"{type(err).__name__}: {' '.join(str(err).split())[:80]})")
    rl_metrics = metrics


def bootstrap_backend() -> str:
    """Which bootstrap produced the intervals (rliable's, or the numpy fallback and why)."""
    _load_rliable()
    return _backend


@contextlib.contextmanager
def _seeded_global(seed: int) -> Iterator[None]:
    """numpy's global generator seeded with ``seed`` inside, and as it was after (see above)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _disable_rliable(err: Exception) -> None:
    global rly, _backend
    rly = None
    _backend = (f"numpy stratified percentile bootstrap (rliable.library failed: "
                f"{type(err).__name__}: {' '.join(str(err).split())[:80]})")

CI = 0.95
REPS = 2000


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its confidence interval [lo, hi]."""

    point: float
    lo: float
    hi: float

    def fmt(self, spec: str = ".3g") -> str:
        if not math.isfinite(self.point):
            return "n/a"
        return f"{self.point:{spec}} [{self.lo:{spec}}, {self.hi:{spec}}]"

    @classmethod
    def fmt_stored(cls, d: Mapping | None, spec: str = ".3g") -> str:
        """``fmt`` of an Estimate as summary.json stores it (``vars``; JSON has no nan: None,
        so a non-finite point prints "n/a"); "-" when there is none."""
        if not d:
            return "-"
        nan = lambda v: math.nan if v is None else float(v)  # noqa: E731
        return cls(nan(d["point"]), nan(d["lo"]), nan(d["hi"])).fmt(spec)


def _rliable_draws(seed: int, n_runs: Sequence[int], n_tasks: int, reps: int
                   ) -> list[np.ndarray] | None:
    """The run indices rliable's stratified bootstrap draws for inputs of ``n_runs`` runs each
    (over ``n_tasks`` tasks), every replication at once: one ``[reps, runs, tasks]`` array per
    input, or None where one array call cannot reproduce them.

    rliable draws, per replication and input in order, ``np.random.choice(runs, (runs, tasks))``
    from numpy's legacy generator seeded with ``seed``: ``randint(0, runs)`` element by element,
    each a masked rejection on MT19937's 32-bit output, which a single call of the same range
    consumes in the same order. A range of one draws nothing (every index is 0). Inputs of two
    different ranges, both above one, interleave two rejection rules: None."""
    ranges = {n for n in n_runs if n > 1}
    if len(ranges) > 1:
        return None
    rs = np.random.RandomState(seed)
    drawn = [n for n in n_runs if n > 1]
    block = (rs.randint(0, drawn[0], size=(reps, len(drawn), drawn[0], n_tasks))
             if drawn else None)
    out, k = [], 0
    for n in n_runs:
        if n > 1:
            out.append(block[:, k])
            k += 1
        else:
            out.append(np.zeros((reps, n, n_tasks), dtype=np.int64))
    return out


def _resampled(s: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``s`` [runs, tasks] resampled by ``idx`` [reps, runs, tasks]: [reps, runs, tasks]."""
    return s[idx, np.arange(s.shape[1])[None, None, :]]


def _iqm_rows(r: np.ndarray) -> np.ndarray:
    """rliable's aggregate_iqm of each resample (scipy's trim_mean of every score pooled)."""
    from scipy.stats import trim_mean  # noqa: PLC0415

    return trim_mean(r.reshape(r.shape[0], -1), 0.25, axis=1)


#: each aggregate of ``interval_estimates`` on every resample at once ([reps, runs, tasks]),
#: as rliable.metrics computes it on one
_ROWS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "iqm": _iqm_rows,
    "mean": lambda r: np.mean(np.mean(r, axis=1), axis=1),
    "median": lambda r: np.median(np.mean(r, axis=1), axis=1),
}


def _p_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's probability_of_improvement of each pair of resamples ([reps, runs, tasks]):
    per task the Mann-Whitney U of x over y (ties half) over nx * ny, averaged over tasks."""
    gt = (x[:, :, None, :] > y[:, None, :, :]).sum(axis=(1, 2))
    eq = (x[:, :, None, :] == y[:, None, :, :]).sum(axis=(1, 2))
    per_task = (gt + 0.5 * eq) / (x.shape[1] * y.shape[1])
    return np.mean(per_task, axis=1)


def _percentile_interval(draws: np.ndarray, ci: float) -> tuple[float, float]:
    """arch's percentile interval (what rliable's ``method='percentile'`` returns)."""
    alpha = (1.0 - ci) / 2
    lo, hi = np.percentile(draws, [100 * alpha, 100 * (1.0 - alpha)])
    return float(lo), float(hi)


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of ``scores`` ([runs] or [runs, tasks]), rliable's aggregate_iqm."""
    s = _as_runs_tasks(scores)
    _load_rliable()
    return float(rl_metrics.aggregate_iqm(s))


def _as_runs_tasks(scores) -> np.ndarray:
    s = np.asarray(scores, dtype=float)
    if s.ndim == 1:
        s = s[:, None]
    if s.ndim != 2 or s.shape[0] == 0:
        raise ValueError(f"scores must be [runs] or [runs, tasks] with >= 1 run, got shape {s.shape}")
    return s


def _numpy_bootstrap(s: np.ndarray, func: Callable[[np.ndarray], float], reps: int, ci: float,
                     rng: np.random.Generator) -> tuple[float, float]:
    """Percentile CI of ``func`` resampling runs with replacement inside each task (column)."""
    n, t = s.shape
    stats = np.empty(reps)
    for r in range(reps):
        idx = rng.integers(0, n, size=(n, t))
        stats[r] = func(np.take_along_axis(s, idx, axis=0))
    a = (1 - ci) / 2
    return float(np.quantile(stats, a)), float(np.quantile(stats, 1 - a))


def interval_estimates(score_dict: Mapping[str, np.ndarray], *, aggregate: str = "iqm",
                       reps: int = REPS, ci: float = CI, seed: int = 0) -> dict[str, Estimate]:
    """``{method: Estimate}`` of the IQM over runs (or ``"mean"``; or ``"median"``, rliable's
    median over tasks of each task's mean over runs: for one task the mean, not a median over
    runs), 95 % CIs.

    Non-finite scores (e.g. a never-reached threshold stored as nan) are dropped per method; a
    method with no finite score gets a nan estimate. One run gives a zero-width interval.
    """
    _load_rliable()
    funcs = {"iqm": rl_metrics.aggregate_iqm, "mean": rl_metrics.aggregate_mean,
             "median": rl_metrics.aggregate_median}
    if aggregate not in funcs:
        raise ValueError(f"unknown aggregate {aggregate!r}; accepted: {sorted(funcs)}")
    func = funcs[aggregate]
    out: dict[str, Estimate] = {}
    for name, scores in score_dict.items():
        s = _as_runs_tasks(scores) if np.size(scores) else np.zeros((0, 1))
        s = s[np.isfinite(s).all(axis=1)] if s.size else s
        if s.shape[0] == 0:
            out[name] = Estimate(math.nan, math.nan, math.nan)
            continue
        point = float(func(s))
        if s.shape[0] == 1:
            out[name] = Estimate(point, point, point)
            continue
        if rly is not None:  # rliable's bootstrap, every replication at once (module docstring)
            (idx,) = _rliable_draws(seed, [s.shape[0]], s.shape[1], reps)
            lo, hi = _percentile_interval(_ROWS[aggregate](_resampled(s, idx)), ci)
        else:
            lo, hi = _numpy_bootstrap(s, lambda x: float(func(x)), reps, ci,
                                      np.random.default_rng(seed))
        out[name] = Estimate(point, lo, hi)
    return out


def curve_band(curves: np.ndarray, *, aggregate: str = "iqm", reps: int = 500, ci: float = CI,
               seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-point aggregate and 95 % bootstrap band of learning curves ``[runs, points]``.

    nan entries (a run that is shorter) are ignored at that point. Returns (center, lo, hi).
    """
    c = np.asarray(curves, dtype=float)
    if c.ndim != 2:
        raise ValueError(f"curves must be [runs, points], got shape {c.shape}")
    center, lo, hi = (np.full(c.shape[1], np.nan) for _ in range(3))
    for j in range(c.shape[1]):
        col = c[:, j][np.isfinite(c[:, j])]
        if col.size == 0:
            continue
        est = interval_estimates({"x": col}, aggregate=aggregate, reps=reps, ci=ci, seed=seed + j)["x"]
        center[j], lo[j], hi[j] = est.point, est.lo, est.hi
    return center, lo, hi


def moving_average_band(x: np.ndarray, window: int = 20, *, z: float = 1.96
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trailing moving average of ``x`` over ``window`` points (fewer at the start) with a normal
    95 % confidence band mean +- z * std / sqrt(n) of the points in the window (one run: the
    paper's "moving average reward and its corresponding confidence level")."""
    x = np.asarray(x, dtype=float)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    mean, lo, hi = (np.empty_like(x) for _ in range(3))
    for i in range(x.size):
        w = x[max(0, i - window + 1): i + 1]
        m = float(w.mean())
        half = z * float(w.std(ddof=1)) / math.sqrt(w.size) if w.size > 1 else 0.0
        mean[i], lo[i], hi[i] = m, m - half, m + half
    return mean, lo, hi


def monotonic_fraction(x: np.ndarray) -> float:
    """Share of consecutive steps of ``x`` that do not decrease (1.0 = monotonic increase)."""
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return 1.0
    return float(np.mean(np.diff(x) >= 0))


def performance_profile(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Fraction of runs whose score exceeds each tau (``scores`` [runs, tasks], nan dropped):
    rliable's score distribution (``create_performance_profile``) for one method."""
    s = np.asarray(scores, dtype=float).ravel()
    s = s[np.isfinite(s)]
    if s.size == 0:
        return np.full(len(taus), np.nan)
    return np.array([float(np.mean(s > t)) for t in np.asarray(taus, float)])


def probability_of_improvement(x, y, *, reps: int = REPS, ci: float = CI, seed: int = 0
                               ) -> Estimate:
    """P(X > Y): the chance that a run of X scores above a run of Y (Mann-Whitney U over
    runs, averaged over tasks; rliable's ``probability_of_improvement``), with a 95 %
    stratified-bootstrap CI. ``x``, ``y``: [runs] or [runs, tasks] (higher is better; negate a
    cost). 0.5 is no difference; a CI above 0.5 says X is better, one below says Y is."""
    sx, sy = _as_runs_tasks(x), _as_runs_tasks(y)
    sx, sy = sx[np.isfinite(sx).all(axis=1)], sy[np.isfinite(sy).all(axis=1)]
    if not (len(sx) and len(sy)):
        return Estimate(math.nan, math.nan, math.nan)
    _load_rliable()
    func = rl_metrics.probability_of_improvement
    point = float(func(sx, sy))
    draws = (_rliable_draws(seed, [len(sx), len(sy)], sx.shape[1], reps)
             if rly is not None and sx.shape[1] == sy.shape[1] else None)
    if draws is not None:
        ix, iy = draws
        lo, hi = _percentile_interval(_p_rows(_resampled(sx, ix), _resampled(sy, iy)), ci)
        return Estimate(point, lo, hi)
    if rly is not None:
        try:
            with warnings.catch_warnings(), _seeded_global(seed):
                warnings.simplefilter("ignore", FutureWarning)
                _, ivals = rly.get_interval_estimates(
                    {"x,y": [sx, sy]}, lambda a, b: np.array([func(a, b)]), reps=reps,
                    confidence_interval_size=ci, random_state=np.random.RandomState(seed))
            lo, hi = (float(v) for v in np.asarray(ivals["x,y"]).reshape(2))
            return Estimate(point, lo, hi)
        except TypeError as err:  # rliable 1.2 against arch >= 8
            _disable_rliable(err)
    rng = np.random.default_rng(seed)
    draws = np.empty(reps)
    for r in range(reps):
        ix = np.take_along_axis(sx, rng.integers(0, len(sx), size=sx.shape), axis=0)
        iy = np.take_along_axis(sy, rng.integers(0, len(sy), size=sy.shape), axis=0)
        draws[r] = func(ix, iy)
    a = (1 - ci) / 2
    return Estimate(point, float(np.quantile(draws, a)), float(np.quantile(draws, 1 - a)))


def verdict(p: Estimate) -> str:
    """The verdict a probability of improvement P(A better than B) gives: **supported** when its
    CI lies above 0.5, **rejected** when it lies below (the data favour B), **inconclusive**
    otherwise; "n/a" when there was nothing to compare."""
    if not math.isfinite(p.point):
        return "n/a"
    return "supported" if p.lo > 0.5 else "rejected" if p.hi < 0.5 else "inconclusive"
