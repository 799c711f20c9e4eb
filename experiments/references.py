"""The classical references' tuning and scores: ``dacph references`` writes
``leaderboard/baselines/<task>-<version>.json`` (the task's current version in the registry).

Every reference (``agents.references``: ``pd`` and ``lqr``) has two gains and is tuned on every
task by one procedure with one budget (``TUNING``):

- objective: the mean evaluation cost (``info["cost"]``) on the first ``TUNING_STATES``
  validation states (``experiments.evaluate.validation_seeds``: the states the learned methods
  select their policy on, disjoint from the 50 evaluation states, which only score);
- search: a grid in log10 of the two gains over the reference's box (``BOXES``), 4 x 4 points,
  then twice a 3 x 3 grid centred on the best point so far at half the last spacing (8 new
  points each): 32 evaluations on every task, deterministic;
- the tuned gains are then scored, with lhs and the oracle, on the 50 evaluation states.

The file holds the procedure, the budget, the seeds, every evaluation of the search, the gains,
and the per-state evaluation costs of pd, lqr, lhs, the oracle and zero input (what the anchored
score and the optimum's comparison read), with the provenance (commit, package versions).
"""
from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from experiments import evaluate as ev
from experiments.files import write_json

__all__ = ["BOXES", "DATA_DIR", "TUNING", "TUNING_STATES", "baselines_path", "load_baselines",
           "load_gains", "make_tuned", "regenerate", "task_version", "tune"]

ROOT = Path(__file__).resolve().parents[1]
#: where the committed references live
DATA_DIR = ROOT / "leaderboard" / "baselines"
#: validation states the gains are tuned on
TUNING_STATES = 5
#: the search: an initial grid of GRID x GRID points, then REFINE refinements of 3 x 3
GRID, REFINE = 4, 2
#: (log10 low, log10 high) of each gain, by reference and by whether the system is fully
#: actuated (the cart-pole's PD gains are multipliers of its LQR gain's columns)
BOXES: dict[tuple[str, bool], tuple[tuple[float, float], tuple[float, float]]] = {
    ("pd", True): ((-1.0, 3.0), (-2.0, 2.0)),
    ("pd", False): ((-1.0, 1.0), (-1.0, 1.0)),
    ("lqr", True): ((-2.0, 2.0), (-2.0, 2.0)),
    ("lqr", False): ((-2.0, 2.0), (-2.0, 2.0)),
}
TUNING = {
    "objective": f"mean evaluation cost (info['cost']) on validation states "
                 f"{ev.VALIDATION_SEED_BASE}..{ev.VALIDATION_SEED_BASE + TUNING_STATES - 1}",
    "search": f"grid in log10 of the two gains: {GRID} x {GRID} over the box, then {REFINE} times "
              "3 x 3 centred on the best so far at half the last spacing",
    "budget": GRID * GRID + 8 * REFINE,
}


def task_version(task: str) -> str:
    """The registry's current version of ``task`` (``"v1"``; envs/task_versions.json): the
    version the committed files of the task are read and written under."""
    import envs  # noqa: PLC0415

    return f"v{envs.get_task(task).version}"


def baselines_path(task: str) -> Path:
    """``leaderboard/baselines/<task>-<version>.json``, the task's current version."""
    import envs  # noqa: PLC0415

    return DATA_DIR / f"{envs.get_task(task).id}.json"


def load_baselines(task: str) -> dict[str, Any]:
    """The committed references of ``task`` (``dacph references`` writes them)."""
    ev.check_task(task)
    path = baselines_path(task)
    if not path.is_file():
        raise FileNotFoundError(f"no tuned references for task {task!r} at {path}; run "
                                f"`dacph references --tasks {task}`")
    return json.loads(path.read_text())


def load_gains(task: str, name: str) -> dict[str, float]:
    """The committed tuned gains of reference ``name`` on ``task``."""
    data = load_baselines(task)
    if name not in data["references"]:
        raise ValueError(f"unknown reference {name!r}; {baselines_path(task)} has "
                         f"{sorted(data['references'])}")
    return dict(data["references"][name]["gains"])


def make_tuned(task: str, name: str, env):
    """Reference ``name`` for ``env`` (a ``dac`` env of ``task``) with its committed gains."""
    from agents.references import make_reference  # noqa: PLC0415

    return make_reference(name, env, load_gains(task, name))


def _fully_actuated(env) -> bool:
    from agents.references import _Plant  # noqa: PLC0415

    return _Plant(env).fully_actuated


def tune(task: str, name: str, *, progress=None) -> dict[str, Any]:
    """Tune reference ``name`` on ``task`` (module docstring); the search's record."""
    from agents.references import REFERENCES, make_reference  # noqa: PLC0415

    env = ev.make_env(task, "oracle")
    seeds = ev.validation_seeds(TUNING_STATES)
    vec = ev.vector_like(env, len(seeds))
    names = REFERENCES[name]
    box = BOXES[(name, _fully_actuated(env))]
    seen: dict[tuple[float, float], float] = {}

    def cost(point: tuple[float, float]) -> float:
        key = (round(point[0], 6), round(point[1], 6))
        if key not in seen:
            gains = {k: 10.0 ** v for k, v in zip(names, key)}
            c = ev.mean_cost(ev.evaluate_batch(vec, make_reference(name, vec, gains), seeds))
            seen[key] = c if math.isfinite(c) else math.inf
            if progress is not None:
                progress()
        return seen[key]

    axes = [np.linspace(lo, hi, GRID) for lo, hi in box]
    for a in axes[0]:
        for b in axes[1]:
            cost((a, b))
    step = [(hi - lo) / (GRID - 1) for lo, hi in box]
    for _ in range(REFINE):
        best = min(seen, key=seen.get)
        step = [s / 2 for s in step]
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                cost((best[0] + da * step[0], best[1] + db * step[1]))
    best = min(seen, key=seen.get)
    return {"gains": {k: 10.0 ** v for k, v in zip(names, best)},
            "log10_box": {k: list(b) for k, b in zip(names, box)},
            "tuning_cost": seen[best],
            "evaluations": [{"log10": list(k), "cost": v} for k, v in seen.items()]}


def eval_falls(task: str, policy_for) -> tuple[list[float], list[bool]]:
    """(cost, ended by a fall) of each of the task's evaluation states under ``policy_for(vec)``."""
    env = ev.make_env(task, "oracle")
    seeds = ev.eval_seeds(ev.EVAL_EPISODES)
    vec = ev.vector_like(env, len(seeds))
    rolls = ev.evaluate_batch(vec, policy_for(vec), seeds)
    return ([float(r.metrics["cost"]) for r in rolls], [bool(r.metrics["terminated"]) for r in rolls])


class ZeroInput:
    """u = 0 on every row: the floor of the anchored score where lhs does worse."""

    name, batched = "zero", True

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        u = np.zeros_like(np.asarray(info["next_u_lhs"], np.float32))
        return u


def provenance() -> dict[str, str]:
    """The commit and the package versions the numbers were computed with."""
    import importlib.metadata as md  # noqa: PLC0415

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    out = {"commit": commit}
    for pkg in ("mujoco", "pin", "numpy", "scipy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def regenerate(tasks: tuple[str, ...], *, out: Path = DATA_DIR) -> list[Path]:
    """Tune pd and lqr on each task, score them with lhs and the oracle on the evaluation
    states, and write ``out/<task>-<version>.json`` (a task's file is written when it is done)."""
    from tqdm import tqdm  # noqa: PLC0415

    from agents import make_baseline  # noqa: PLC0415
    from agents.references import REFERENCES, make_reference  # noqa: PLC0415

    for t in tasks:
        ev.check_task(t)
    paths = []
    start = provenance()  # the checkout the tuning runs from
    bar = tqdm(total=len(tasks) * len(REFERENCES) * TUNING["budget"], desc="references",
               unit="eval")
    for task in tasks:
        refs = {}
        for name in REFERENCES:
            bar.set_postfix_str(f"{task} {name}")
            refs[name] = tune(task, name, progress=lambda: bar.update(1))
        per_state = {"zero": eval_falls(task, lambda vec: ZeroInput())}
        for name in ("lhs", "oracle"):
            per_state[name] = eval_falls(task, lambda vec, n=name: make_baseline(n))
        for name, r in refs.items():
            per_state[name] = eval_falls(task, lambda vec, n=name, g=r["gains"]:
                                         make_reference(n, vec, g))
        data = {
            "task": task, "version": task_version(task),
            "procedure": {**TUNING, "tuning_seeds": ev.validation_seeds(TUNING_STATES)},
            "references": refs,
            "evaluation": {
                "seeds": ev.eval_seeds(ev.EVAL_EPISODES),
                "cost": {k: v[0] for k, v in per_state.items()},
                "fell": {k: v[1] for k, v in per_state.items()},
                "mean": {k: float(np.mean(v[0])) for k, v in per_state.items()},
            },
            "provenance": start,
        }
        path = Path(out) / baselines_path(task).name
        write_json(path, data)
        paths.append(path)
    bar.close()
    return paths
