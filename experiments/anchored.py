"""The anchored score: 0 at a floor, 1 at the known-plant optimum, on the task's own cost.

    score = (floor - cost) / (floor - optimum)

- cost: a run's mean evaluation cost on the task's 50 evaluation states;
- optimum: the mean of the committed optimum's per-state costs (``experiments.optimum``,
  ``leaderboard/optimum/<task>-<version>.csv``, the task's current version in the registry;
  read when asked, so a file added there counts from the next report on);
- floor: the mean cost of ``lhs`` (u = B^+ Pi_c, the design with friction ignored), or of zero
  input where lhs **fails**, which here means: lhs costs more than doing nothing (its mean cost
  on the evaluation states is above zero input's). Both are in
  ``leaderboard/baselines/<task>-<version>.json``.

A score of 1 matches the optimum, 0 the floor; below 0 is worse than the floor, and above 1
cheaper than the optimum found (which is a local optimum, so that can happen). The
denominator is the floor's gap to the optimum, never a cost near zero: ``anchors`` refuses a
task whose floor is not at least ``MIN_SPAN`` (relative) above its optimum.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

__all__ = ["Anchors", "MIN_SPAN", "anchored_score", "anchors", "anchors_or_why", "gap_to_optimum",
           "score_rows"]

#: the smallest (floor - optimum) / floor a task may have for its score to be defined
MIN_SPAN = 0.01
#: how close a row's oracle cost must be to the anchors' for the row to be scored
ORACLE_RTOL = 1e-6


@dataclass(frozen=True)
class Anchors:
    """A task's two anchors: the floor (``floor_method``: lhs or zero) and the optimum."""

    task: str
    floor_method: str
    floor: float
    optimum: float
    states: int
    #: the oracle's mean cost on the same states: a row is scored only where its own oracle
    #: reference agrees (the same task design and evaluation states)
    oracle: float = math.nan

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
    return Anchors(task, method, floor, opt, len(rows), float(base["evaluation"]["mean"]["oracle"]))


def anchors_or_why(task: str) -> tuple[Anchors | None, str]:
    """``(anchors(task), "")``, or ``(None, why not)``: the committed file that is missing, or
    why the files give no score (a one-line reason for a table's row)."""
    try:
        return anchors(task), ""
    except FileNotFoundError as e:
        from experiments.optimum import optimum_path  # noqa: PLC0415
        from experiments.references import baselines_path  # noqa: PLC0415

        root = Path(__file__).resolve().parents[1]
        for what, path in (("tuned references (the floor)", baselines_path(task)),
                           ("optimum", optimum_path(task))):
            if not path.is_file():
                shown = path.relative_to(root) if path.is_relative_to(root) else path
                return None, f"no {what} committed ({shown})"
        return None, str(e)
    except ValueError as e:
        return None, " ".join(str(e).split())


def gap_to_optimum(cost: float, optimum: float) -> float:
    """cost / optimum - 1 (0: at the optimum); the optimum's mean cost is never near zero."""
    return float(cost) / optimum - 1.0


def score_rows(rows: Iterable[dict[str, Any]], *, cost_key: str = "eval_cost"
               ) -> list[dict[str, Any]]:
    """``rows`` (each with ``task`` and ``cost_key``) with ``anchored_score`` and
    ``gap_to_optimum`` added; nan for a task without committed anchors, and for a row whose
    ``oracle_cost`` (where it has one) is not the anchors' oracle cost to ``ORACLE_RTOL``: a run
    on other states (``--quick``, ``--eval-episodes``) or another design (``--env``)."""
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
        if a is not None and "oracle_cost" in r and not math.isclose(
                float(r["oracle_cost"]), a.oracle, rel_tol=ORACLE_RTOL):
            a = None
        cost = float(r[cost_key])
        out.append({**r, "anchored_score": a.score(cost) if a else math.nan,
                    "gap_to_optimum": gap_to_optimum(cost, a.optimum) if a else math.nan})
    return out


def markdown_section(rows: list[dict[str, Any]], tasks, methods, seeds, *, reps: int
                     ) -> list[str]:
    """The leaderboard's anchored-score table: per task and method the IQM [95 % CI] over
    seeds of the anchored score and of the gap to the optimum (``rows``: ``score_rows``'s);
    no lines when no task has committed anchors."""
    from experiments import stats  # noqa: PLC0415

    anchored = [t for t in tasks if any(r["task"] == t and math.isfinite(r["anchored_score"])
                                        for r in rows)]
    if not anchored:
        return []

    def est(t: str, key: str) -> dict[str, Any]:
        return stats.interval_estimates(
            {m: np.array([next((r[key] for r in rows if r["task"] == t and r["method"] == m
                                and r["seed"] == s), math.nan) for s in seeds])
             for m in methods}, reps=reps)

    head = "| task | floor | optimum | " + " | ".join(methods) + " |"
    L = ["## Anchored score", "",
         "score = (floor - cost) / (floor - optimum): 0 at the floor (lhs, or zero input where lhs "
         "costs more), 1 at the known-plant optimum (`leaderboard/optimum/`, docs/references.md); "
         "IQM [95 % CI] over seeds, and below it the gap to the optimum, cost / optimum - 1.", "",
         head, "|---" * (len(methods) + 3) + "|"]
    for t in anchored:
        a = anchors(t)
        s, g = est(t, "anchored_score"), est(t, "gap_to_optimum")
        L.append(f"| {t} | {a.floor_method} {a.floor:.4g} | {a.optimum:.4g} | "
                 + " | ".join(f"{s[m].fmt('.3g')}<br>gap {g[m].fmt('.3g')}" for m in methods)
                 + " |")
    return L + [""]


def reference_table(tasks: Iterable[str]) -> str:
    """Markdown, from the committed files: per task the optimum, and for lhs, the oracle, pd
    and lqr their mean cost, anchored score and gap to the optimum; the states where the optimum
    is not within 2 % of (or below) the cheapest reference on that state."""
    from experiments.optimum import load_optimum  # noqa: PLC0415
    from experiments.references import load_baselines  # noqa: PLC0415

    names = ("lhs", "oracle", "pd", "lqr")
    L = ["| task | floor | optimum | " + " | ".join(names) + " | states within 2 % |",
         "|---" * (len(names) + 4) + "|"]
    for t in tasks:
        try:
            a, base, rows = anchors(t), load_baselines(t), load_optimum(t)
        except (FileNotFoundError, ValueError):
            continue
        costs = base["evaluation"]["cost"]
        opt = np.array([r["cost"] for r in rows])
        best = np.min([costs[m] for m in names], axis=0)
        ok = int(np.sum(opt <= 1.02 * best))
        cells = []
        for m in names:
            c = float(np.mean(costs[m]))
            cells.append(f"{c:.4g} ({a.score(c):.2f}, gap {gap_to_optimum(c, a.optimum):+.0%})")
        L.append(f"| {t} | {a.floor_method} | {a.optimum:.4g} | " + " | ".join(cells)
                 + f" | {ok}/{len(opt)} |")
    return "\n".join(L)
