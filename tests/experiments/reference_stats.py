"""Independent references for the statistics of ``experiments.stats``, written out here so the
tests do not check the module against itself: the interquartile mean, the Mann-Whitney
probability of improvement, and a plain percentile bootstrap over the same resampling draws
(the draws are the only thing taken from how the module works: which generator, seeded how,
drawing which indices in which order)."""
from __future__ import annotations

from typing import Callable, Iterator

import numpy as np

from experiments import stats


def trimmed_mean(values) -> float:
    """The interquartile mean written out: sort every value (runs x tasks pooled), drop
    floor(n / 4) from each end, average the rest."""
    v = sorted(float(x) for x in np.asarray(values, float).ravel())
    cut = len(v) // 4
    kept = v[cut: len(v) - cut]
    return sum(kept) / len(kept)


def p_better(x, y) -> float:
    """P(a run of x scores above a run of y), ties counting half: the Mann-Whitney statistic
    over every pair, averaged over tasks (columns) for [runs, tasks] input."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    x, y = (x[:, None] if x.ndim == 1 else x), (y[:, None] if y.ndim == 1 else y)
    per_task = []
    for j in range(x.shape[1]):
        a, b = x[:, j], y[:, j]
        wins = sum(1.0 if xi > yi else 0.5 if xi == yi else 0.0 for xi in a for yi in b)
        per_task.append(wins / (len(a) * len(b)))
    return sum(per_task) / len(per_task)


def _index_draws(shapes: list[tuple[int, int]], reps: int, seed: int
                 ) -> Iterator[list[np.ndarray]]:
    """Per replication, one [runs, tasks] array of run indices (resampled with replacement
    within each task) per input, as the backend in use draws them: rliable's stratified
    bootstrap calls ``np.random.choice`` on numpy's global generator seeded with ``seed``
    (one array per input, in order); the numpy fallback ``default_rng(seed).integers``."""
    if stats.bootstrap_backend().startswith("rliable"):
        rs = np.random.RandomState(seed)
        draw = lambda n, shape: rs.choice(n, shape, replace=True)  # noqa: E731
    else:
        rng = np.random.default_rng(seed)
        draw = lambda n, shape: rng.integers(0, n, size=shape)  # noqa: E731
    for _ in range(reps):
        yield [draw(shape[0], shape) for shape in shapes]


def _resample(s: np.ndarray, idx: np.ndarray) -> np.ndarray:
    return s[idx, np.arange(s.shape[1])[None, :]]


def _percentiles(draws: list[float], ci: float) -> tuple[float, float]:
    a = 100 * (1 - ci) / 2
    lo, hi = np.percentile(np.asarray(draws), [a, 100 - a])
    return float(lo), float(hi)


def _as_2d(x) -> np.ndarray:
    s = np.asarray(x, float)
    return s[:, None] if s.ndim == 1 else s


def bootstrap_interval(scores, func: Callable[[np.ndarray], float] = trimmed_mean, *,
                       reps: int, seed: int = 0, ci: float = 0.95) -> tuple[float, float]:
    """Percentile interval of ``func`` over resamples of the runs within each task."""
    s = _as_2d(scores)
    draws = [func(_resample(s, idx)) for (idx,) in _index_draws([s.shape], reps, seed)]
    return _percentiles(draws, ci)


def p_better_interval(x, y, *, reps: int, seed: int = 0, ci: float = 0.95
                      ) -> tuple[float, float]:
    """Percentile interval of ``p_better`` with x's and y's runs resampled independently."""
    sx, sy = _as_2d(x), _as_2d(y)
    draws = [p_better(_resample(sx, ix), _resample(sy, iy))
             for ix, iy in _index_draws([sx.shape, sy.shape], reps, seed)]
    return _percentiles(draws, ci)


def verdict(lo: float, hi: float) -> str:
    """The documented rule: supported when the CI lies above 0.5, rejected below."""
    return "supported" if lo > 0.5 else "rejected" if hi < 0.5 else "inconclusive"
