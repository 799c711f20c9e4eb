"""What a protocol is about to do, said before it starts: how many of its runs are finished,
interrupted or new (:func:`plan_line`), and how long the rest should take at the pace of the
finished ones (:func:`time_left`)."""
from __future__ import annotations

import contextlib
import math
import statistics
from pathlib import Path
from typing import Any, Sequence

from experiments.files import csv_float, read_csv
from experiments.rundirs import METRICS, SUMMARY, read_json


def plan_line(states: Sequence[str], what: str = "runs", *, cfgs: Sequence[Any] = (),
              workers: int | None = None) -> str:
    """What a protocol is about to do, from its runs' ``run_state``: e.g. "225 runs: 62
    finished (read, not trained again), 3 interrupted (resumed from their last checkpoint),
    160 to train" (a suite that resumes across days says where it stands). With the runs'
    ``cfgs``, the time the rest should take (:func:`time_left`; ``workers`` runs at a time)."""
    n = {k: sum(s == k for s in states) for k in ("finished", "interrupted", "new")}
    parts = [f"{n['finished']} finished (read, not trained again)"] if n["finished"] else []
    parts += [f"{n['interrupted']} interrupted (resumed from their last checkpoint)"
              ] if n["interrupted"] else []
    parts += [f"{n['new']} to train"] if n["new"] else []
    line = f"{len(states)} {what}: " + ", ".join(parts)
    left = time_left(cfgs, states, workers) if cfgs else ""
    return line + (f"; {left}" if left else "")


def run_seconds(run: Path) -> float:
    """A finished run's own time, s: its training loop over every call that made it (the last
    ``wall_time_s`` of metrics.csv) and its final evaluation (summary.json); NaN when a file
    lacks it."""
    try:
        rows = read_csv(Path(run) / METRICS)
        train = csv_float(rows[-1].get("wall_time_s")) if rows else math.nan
        return train + float(read_json(Path(run) / SUMMARY).get("eval_time_s", math.nan))
    except (OSError, ValueError, TypeError):
        return math.nan


def _duration(s: float) -> str:
    """Seconds as a person reads them: "40 s", "12 min", "5.7 h"."""
    return f"{s:.0f} s" if s < 90 else f"{s / 60:.0f} min" if s < 5400 else f"{s / 3600:.1f} h"


def time_left(cfgs: Sequence[Any], states: Sequence[str], workers: int | None) -> str:
    """How long the runs not finished should take, at the pace of the finished runs of the
    same task and method (the median of their :func:`run_seconds`; an interrupted run counts
    the share of its budget still to run), in worker hours and on ``workers`` runs at a time
    (None: not said); runs whose task and method have no finished run are counted apart.
    "" when every run is finished, or none is."""
    pace: dict[tuple[str, str], list[float]] = {}
    for c, st in zip(cfgs, states):
        if st == "finished":
            t = run_seconds(Path(c.out) / c.name)
            if math.isfinite(t):
                pace.setdefault((c.task, c.method), []).append(t)
    todo = [(c, st) for c, st in zip(cfgs, states) if st != "finished"]
    if not todo or not pace:  # nothing left, or nothing finished to time it by
        return ""
    total, untimed = 0.0, 0
    for c, st in todo:
        known = pace.get((c.task, c.method))
        if not known:
            untimed += 1
            continue
        share = 1.0
        if st == "interrupted":
            with contextlib.suppress(OSError):
                done = len(read_csv(Path(c.out) / c.name / METRICS))
                share = max(0.0, 1.0 - done / max(int(c.episodes or 1), 1))
        total += statistics.median(known) * share
    parts = []
    if untimed < len(todo):
        timed, width = len(todo) - untimed, min(workers or 1, len(todo))
        on = (f" (about {_duration(total / width)} on {width} worker{'s' * (width > 1)})"
              if workers else "")
        parts.append(f"about {_duration(total)} of worker time for {timed} of them at the "
                     f"pace of the finished runs of their task and method{on}")
    if untimed:
        parts.append(f"{untimed} not timed (no finished run of their task and method yet)")
    return "; ".join(parts)
