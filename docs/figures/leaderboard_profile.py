"""Draw docs/figures/performance_profile.png: the full leaderboard's performance profile.

It reads the per-seed table of docs/results.md (cost / oracle of seeds 15-19 per task and
method; lhs is deterministic, one value for every seed, and where the table leaves its row
out it is the registry's reference lhs / oracle) and draws it with the suite's own
functions (``experiments.stats.performance_profile``,
``experiments.plots.performance_profile_figure``),
so the figure is the one ``dacph suite`` writes to ``figures/performance_profile.png``.

    python docs/figures/leaderboard_profile.py
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from experiments import plots, stats

HERE = Path(__file__).resolve().parent
METHODS = ("dac", "e2e", "residual", "lhs")


def per_seed_scores(text: str) -> dict[str, np.ndarray]:
    """{method: [seeds, tasks] normalized scores} from the per-seed table's rows."""
    cells: dict[str, dict[str, list[float]]] = {m: {} for m in METHODS}
    for line in text.splitlines():
        parts = [p.strip() for p in line.strip().strip("|").split("|")]
        if len(parts) < 3 or parts[1] not in METHODS or parts[0] in ("task", "---"):
            continue
        ratios = [float(x) for x in re.findall(r"\d+(?:\.\d+)?", parts[2].replace("*", ""))]
        cells[parts[1]][parts[0]] = ratios if len(ratios) == 5 else ratios[:1] * 5
    tasks = list(cells["dac"])
    from envs.registry import TASKS  # noqa: PLC0415 (lhs rows the table leaves out: the reference)
    for t in tasks:
        ref = TASKS[t].reference
        cells["lhs"].setdefault(t, [ref["lhs"] / ref["oracle"]] * 5)
    return {m: 1.0 / np.array([[cells[m][t][s] for t in tasks] for s in range(5)])
            for m in METHODS}


def main() -> Path:
    text = (HERE.parent / "results.md").read_text()
    table = text.split("## Per seed", 1)[1].split("\n## ", 1)[0]
    mat = per_seed_scores(table)
    taus = np.linspace(0.0, 3.0, 121)
    profiles = {m: stats.performance_profile(mat[m], taus) for m in METHODS}
    n_tasks = mat["dac"].shape[1]
    return plots.performance_profile_figure(
        taus, profiles, HERE / "performance_profile.png",
        title=f"full leaderboard (v1): {n_tasks} tasks x 5 seeds (15-19)", target=1 / 1.2)


if __name__ == "__main__":
    print(main())
