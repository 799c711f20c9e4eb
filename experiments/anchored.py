"""The anchored score: 0 at a floor, 1 at the known-plant optimum, on the task's own cost.

    score = (floor - cost) / (floor - optimum)

- cost: a run's mean evaluation cost on the task's 50 evaluation states;
- optimum: the mean of the committed optimum's per-state costs (``experiments.optimum``,
  ``leaderboard/optimum/<task>-v1.csv``);
- floor: the mean cost of ``lhs`` (u = B^+ Pi_c, the design with friction ignored), or of zero
  input where lhs **fails**, which here means: lhs costs more than doing nothing (its mean cost
  on the evaluation states is above zero input's). Both are in
  ``leaderboard/baselines/<task>-v1.json``.

A score of 1 matches the optimum, 0 the floor; below 0 is worse than the floor, and above 1
cheaper than the optimum found (which is a local optimum, so that can happen). The
denominator is the floor's gap to the optimum, never a cost near zero: ``anchors`` refuses a
task whose floor is not at least ``MIN_SPAN`` (relative) above its optimum.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

__all__ = ["Anchors", "MIN_SPAN", "anchored_score", "anchors", "gap_to_optimum", "score_rows"]

#: the smallest (floor - optimum) / floor a task may have for its score to be defined
MIN_SPAN = 0.01


@dataclass(frozen=True)
class Anchors:
    """A task's two anchors: the floor (``floor_method``: lhs or zero) and the optimum."""

    task: str
    floor_method: str
    floor: float
    optimum: float
    states: int

    def score(self, cost: float) -> float:
        return anchored_score(cost, self.floor, self.optimum)


def anchored_score(cost: float, floor: float, optimum: float) -> float:
    """(floor - cost) / (floor - optimum); a ValueError when floor is not above optimum by
    ``MIN_SPAN`` of the floor."""
    if not (math.isfinite(floor) and math.isfinite(optimum) and optimum >= 0
            and floor - optimum >= MIN_SPAN * floor):
        raise ValueError(f"the anchored score needs a floor above the optimum by at least "
                         f"{MIN_SPAN:.0%} of the floor, got floor {floor!r}, optimum {optimum!r}")
    return (floor - float(cost)) / (floor - optimum)


def floor_of(baselines: dict[str, Any]) -> tuple[str, float]:
    """(method, mean cost) of a task's floor from its baselines file's evaluation block."""
    mean = baselines["evaluation"]["mean"]
    if mean["lhs"] > mean["zero"]:
        return "zero", float(mean["zero"])
    return "lhs", float(mean["lhs"])


def anchors(task: str) -> Anchors:
    """The committed anchors of ``task`` (FileNotFoundError where a file is missing)."""
    from experiments.optimum import load_optimum  # noqa: PLC0415
    from experiments.references import load_baselines  # noqa: PLC0415

    base = load_baselines(task)
    rows = load_optimum(task)
    seeds = base["evaluation"]["seeds"]
    if [r["seed"] for r in rows] != seeds:
        raise ValueError(f"the optimum of {task!r} is not on the baselines' evaluation states "
                         f"({len(rows)} rows, {len(seeds)} states)")
    method, floor = floor_of(base)
    opt = float(np.mean([r["cost"] for r in rows]))
    anchored_score(floor, floor, opt)  # checks the span
    return Anchors(task, method, floor, opt, len(rows))


def gap_to_optimum(cost: float, optimum: float) -> float:
    """cost / optimum - 1 (0: at the optimum); the optimum's mean cost is never near zero."""
    return float(cost) / optimum - 1.0


def score_rows(rows: Iterable[dict[str, Any]], *, cost_key: str = "eval_cost"
               ) -> list[dict[str, Any]]:
    """``rows`` (each with ``task`` and ``cost_key``) with ``anchored_score`` and
    ``gap_to_optimum`` added; nan for a task without committed anchors."""
    cache: dict[str, Anchors | None] = {}
    out = []
    for r in rows:
        t = r["task"]
        if t not in cache:
            try:
                cache[t] = anchors(t)
            except (FileNotFoundError, ValueError):
                cache[t] = None
        a = cache[t]
        cost = float(r[cost_key])
        out.append({**r, "anchored_score": a.score(cost) if a else math.nan,
                    "gap_to_optimum": gap_to_optimum(cost, a.optimum) if a else math.nan})
    return out
