"""``dacph suite``: every task x every method x seeds, one resumable leaderboard.

Each task is a ``dacph compare`` of its own (``out/TASK/``: report.md, figures, summary.json,
runs/), with the same methods, seeds, SAC settings and protocol for every task; the task's own
budget and design come from the registry (``dacph list``). All runs of all tasks go to one
worker pool (or one Ray, ``--backend ray [--address HOST:PORT]``), so the cores stay busy
across tasks. A task's report is written as soon as its last run ends, with a partial
leaderboard of the tasks reported so far (it names the tasks still running); an interrupted
suite reuses finished runs and resumes unfinished ones when started again with the same
``--out``.

Across tasks the score of a run is its **normalized score** oracle cost / cost on the task's
own evaluation cost (1 = the oracle's cost, above 1 = cheaper than the oracle, towards 0 =
far worse). It never divides by a cost that can be about zero: the oracle's cost on every task
is a sum of positive state costs over episodes that start away from the target (the registry
states it). The aggregate is rliable's IQM over runs x tasks with stratified-bootstrap 95 %
CIs, and a performance profile (the fraction of runs whose score exceeds tau).
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from agents import SACConfig
from experiments import anchored
from experiments import evaluate as ev
from experiments import plots
from experiments import rundirs as rd
from experiments import stats
from experiments.checks import check_fields
from experiments.files import atomic_write_text, csv_float, read_csv, write_csv, write_json
from experiments.launch import launch
from experiments.pool import backend_description, check_backend
from experiments.protocols import compare as cmp
from experiments.protocols.batch import training_jobs
from experiments.protocols.train import provenance
from experiments.report import jsonable, md_row
from experiments.workers import init_worker

#: --quick: per-task budget capped at this many episodes (the quick SAC of compare --quick)
QUICK_EPISODES = 20
QUICK_SEEDS = 2
FULL_SEEDS = 5
#: the score thresholds at which the leaderboard counts runs (score >= 1 / 1.2: within 1.2x)
TARGET_RATIO = 1.2
#: seeds 0-4 were used to choose task designs and SAC defaults; the suite reports from 10 on
FIRST_FRESH_SEED = 10


@dataclass(frozen=True)
class SuiteConfig:
    """``dacph suite``: every task x method x seed, per-task reports and one leaderboard."""

    tasks: tuple[str, ...] = ()
    """Tasks to run (default: every registered task, ``dacph list``)."""
    out: Path = Path("runs/suite")
    """Output folder: leaderboard.md, summary.json, scores.csv, figures/, and one compare
    folder per task (``out/TASK/``)."""
    quick: bool = False
    """Quick protocol: 2 seeds, each task's budget capped at 20 episodes, and compare --quick's
    SAC and evaluation (a smoke-level leaderboard, not the benchmark's)."""
    methods: tuple[str, ...] = ev.ALL_METHODS
    """Methods: dac, e2e, residual (SAC) and lhs, oracle (no learning)."""
    seeds: int | None = None
    """Seeds per method and task, first_seed..first_seed+N-1 (None: 5; 2 with --quick)."""
    first_seed: int = FIRST_FRESH_SEED
    """The first seed: 10 by default, above every seed used to tune a task's design or the
    SAC defaults (0-4), so the leaderboard reports on fresh seeds."""
    episodes: int | None = None
    """Training budget for every task (None: each task's own; capped at 20 with --quick)."""
    env: tuple[str, ...] = ()
    """Extra environment keywords KEY=VALUE for every task and method (e.g. ``reward=port``)."""
    sac: SACConfig = field(default_factory=lambda: cmp.DEFAULT_SAC)
    """SAC hyperparameters, the same for every learned method; a task's own settings
    (``dacph list``) go on the fields left at their defaults (not with --quick)."""
    eval_episodes: int | None = None
    """Final-evaluation states per run (None: the registry's 50, ``dacph list``; 5 with
    --quick). The leaderboard's scores divide by the oracle's cost on the same states."""
    select: Literal["best", "last"] = "best"
    """The policy each learned run reports (``dacph compare --select``): ``best`` on the
    validation states, or ``last``."""
    workers: int | None = None
    """Parallel runs on this machine: worker processes, or the CPUs of a local Ray (None:
    os.cpu_count())."""
    backend: Literal["process", "ray"] = "process"
    """Where the runs go: ``process``, a process pool on this machine; ``ray``, one Ray task
    per run (a local Ray, or the cluster at --address; the ray extra)."""
    address: str | None = None
    """With --backend ray: HOST:PORT of a running Ray cluster's head (``ray start --head``)
    to run on; --out must be on a filesystem every node sees (README)."""
    record: int = 1
    """Per task: final-policy rollouts per method saved as .rrd (the first seed)."""
    bootstrap_reps: int = 2000
    """Bootstrap replications of the confidence intervals."""
    progress: bool = True
    """Show a progress bar over finished runs."""
    reuse_stale: bool = False
    """Reuse finished runs (and resume interrupted ones) in --out even when they were made by
    other code or under another task design (their provenance.json differs); by default such a
    run is refused with the difference named."""
    seed_batch: bool = True
    """Train the seeds of a learned method in lockstep as seed batches (``dacph compare``'s
    default); --no-seed-batch: every seed in a process of its own, the reference path."""

    def resolved_tasks(self) -> tuple[str, ...]:
        known = ev.task_table()
        tasks = self.tasks or tuple(known)
        bad = [t for t in tasks if t not in known]
        if bad:
            raise ValueError(f"unknown task(s) {bad} in --tasks; known tasks: {', '.join(known)}")
        if len(set(tasks)) != len(tasks):
            raise ValueError(f"--tasks names a task twice: {list(tasks)}")
        return tasks

    def compare_config(self, task: str) -> cmp.CompareConfig:
        episodes = self.episodes
        if self.quick:
            budget = ev.task_table()[task].episodes if episodes is None else episodes
            episodes = min(budget, QUICK_EPISODES)
        seeds = self.seeds if self.seeds is not None else (QUICK_SEEDS if self.quick else FULL_SEEDS)
        return cmp.CompareConfig(task=task, out=Path(self.out) / task, quick=self.quick,
                                 methods=self.methods, seeds=seeds, first_seed=self.first_seed,
                                 episodes=episodes,
                                 env=self.env, sac=self.sac, eval_episodes=self.eval_episodes,
                                 select=self.select,
                                 workers=self.workers,
                                 backend=self.backend, address=self.address,
                                 record=self.record, bootstrap_reps=self.bootstrap_reps,
                                 reuse_stale=self.reuse_stale, seed_batch=self.seed_batch,
                                 progress=False)


def run_suite(cfg: SuiteConfig) -> Path:
    """Run or reuse every task's compare, then write the leaderboard; returns leaderboard.md."""
    init_worker()
    t0 = time.perf_counter()
    check_fields(cfg, {"workers": 1, "record": 0, "bootstrap_reps": 20, "seeds": 1,
                       "first_seed": 0, "episodes": 1})
    # a bad --backend or --address is refused now, not after every task's runs were validated
    # (each builds its environments: seconds over the registry's tasks)
    check_backend(cfg.backend, cfg.address)
    if cfg.address is not None:
        from experiments.ray_backend import check_reachable  # noqa: PLC0415

        check_reachable(cfg.address)
    tasks = cfg.resolved_tasks()
    for m in cfg.methods:
        ev.check_method(m)
    if "oracle" not in cfg.methods:
        raise ValueError("the suite's normalized score needs the oracle: keep 'oracle' in --methods")
    compares = {t: cfg.compare_config(t) for t in tasks}
    plan = {t: c.train_configs() for t, c in compares.items()}  # validates before anything runs
    flat = [c for t in tasks for c in plan[t]]
    # each task's place in ``flat``
    span = {t: range(sum(len(plan[u]) for u in tasks[:j]), sum(len(plan[u]) for u in tasks[:j + 1]))
            for j, t in enumerate(tasks)}
    ended: dict[int, dict[str, Any]] = {}
    reports: dict[str, Path] = {}

    def report(t: str) -> None:
        t1 = time.perf_counter()
        reports[t] = cmp.report_compare(compares[t], plan[t], [ended[j] for j in span[t]],
                                        t_runs=t1 - t0, t0=t1)

    def on_done(i: int, result: dict[str, Any]) -> None:
        """A task's report as soon as its last run is in, and the leaderboard of the tasks
        reported so far while others still run (a long suite that stops leaves both)."""
        ended[i] = result
        t = flat[i].task
        if any(j not in ended for j in span[t]):
            return
        try:
            report(t)
            waiting = [u for u in tasks if u not in reports]
            if waiting:
                _leaderboard(cfg, [u for u in tasks if u in reports], compares, reports,
                             t_runs=time.perf_counter() - t0, t0=t0, pending=waiting)
        except Exception as e:  # noqa: BLE001 - the runs go on; the end of the suite retries
            reports.pop(t, None)
            warnings.warn(f"the report of {t} failed while other runs go on ({type(e).__name__}: "
                          f"{e}); it is written again when every run has ended", stacklevel=1)

    def leaderboard(_done: list[dict[str, Any]]) -> Path:
        """The reports of the tasks not reported yet, then the whole leaderboard."""
        t_runs = time.perf_counter() - t0
        for t in tasks:
            if t not in reports:
                report(t)
        return _leaderboard(cfg, tasks, compares, reports, t_runs=t_runs, t0=t0)

    jobs = training_jobs(flat, seed_batch=cfg.seed_batch, backend=cfg.backend,
                         address=cfg.address, workers=cfg.workers)
    # one suite a folder: a second is refused at its start
    return launch("suite", cfg.out, flat,
                  provenance=provenance, backend=cfg.backend, address=cfg.address,
                  workers=cfg.workers, progress=cfg.progress, **jobs,
                  what=f"runs in {len(tasks)} task{'s' * (len(tasks) > 1)}", on_done=on_done,
                  report=leaderboard)


# ---------------------------------------------------------------------------- leaderboard
def _scores(tasks, compares) -> tuple[list[dict[str, Any]], list[str]]:
    """One row per (task, method, seed) from each task's results.csv, with its score."""
    rows = []
    for t in tasks:
        for r in read_csv(Path(compares[t].out) / "results.csv"):
            cost, oracle = csv_float(r["eval_cost"]), csv_float(r["oracle_cost"])
            rows.append({"task": t, "method": r["method"], "seed": int(r["seed"]),
                         "eval_cost": cost, "oracle_cost": oracle,
                         "cost_ratio": csv_float(r["cost_ratio"]),
                         "score": oracle / cost if cost > 0 else math.nan,
                         "rms_u_minus_oracle": csv_float(r["rms_u_minus_oracle"]),
                         "falls": int(r["falls"]),
                         "episodes_to_threshold": r["episodes_to_threshold"] or None,
                         "selected_episode": r.get("selected_episode") or None,
                         "last_cost_ratio": csv_float(r.get("last_cost_ratio") or "nan")})
    methods = list(dict.fromkeys(r["method"] for r in rows))
    return anchored.score_rows(rows), methods


def _within(rows, tasks, methods, ratio) -> dict[tuple[str, str], int]:
    """(task, method) -> runs whose ``ratio(row)`` is within TARGET_RATIO x the oracle."""
    return {(t, m): sum(ratio(r) <= TARGET_RATIO for r in rows
                        if r["task"] == t and r["method"] == m) for t in tasks for m in methods}


def _leaderboard(cfg: SuiteConfig, tasks, compares, reports, *, t_runs: float, t0: float,
                 pending: list[str] | tuple[str, ...] = ()) -> Path:
    """leaderboard.md, summary.json, scores.csv and the figures over ``tasks``; ``pending``:
    the suite's tasks whose runs are still going (a partial leaderboard, which says so)."""
    out = Path(cfg.out)
    (out / rd.FIGURES).mkdir(parents=True, exist_ok=True)
    rows, methods = _scores(tasks, compares)
    seeds = compares[tasks[0]].seed_list()
    n_seeds = len(seeds)
    # [seeds, tasks] per method (rliable's layout)
    mat = {m: np.array([[next((r["score"] for r in rows if r["task"] == t and r["method"] == m
                                and r["seed"] == s), math.nan) for t in tasks]
                        for s in seeds]) for m in methods}
    agg = stats.interval_estimates(mat, reps=cfg.bootstrap_reps)
    per_task = {t: stats.interval_estimates(
        {m: mat[m][:, j] for m in methods}, reps=cfg.bootstrap_reps) for j, t in enumerate(tasks)}
    top = max([1.5] + [float(np.nanmax(v)) * 1.05 for v in mat.values() if np.isfinite(v).any()])
    taus = np.linspace(0.0, top, 121)
    profiles = {m: stats.performance_profile(mat[m], taus) for m in methods}
    part = f" (partial: {len(tasks)} of {len(tasks) + len(pending)} tasks)" if pending else ""
    fig = plots.performance_profile_figure(
        taus, profiles, out / rd.FIGURES / "performance_profile.png",
        title=f"dacph suite: {len(tasks)} tasks x {n_seeds} seeds" + part, target=1 / TARGET_RATIO)
    bars = plots.suite_scores_figure(per_task, agg, out / rd.FIGURES / "scores_by_task.png",
                                     title="normalized score (oracle cost / cost), IQM and 95 % CI"
                                           + part)
    within = _within(rows, tasks, methods, lambda r: r["cost_ratio"])
    # the same count for the last policy of each run (nan: the last policy is the reported one)
    within_last = _within(rows, tasks, methods, lambda r: (
        r["last_cost_ratio"] if math.isfinite(r["last_cost_ratio"]) else r["cost_ratio"]))
    write_csv(out / "scores.csv", rows)
    task_summary = {t: rd.read_json(Path(compares[t].out) / "summary.json") for t in tasks}
    summary = {
        "tasks": list(tasks), "pending_tasks": list(pending),
        "methods": methods, "seeds": n_seeds, "seed_list": seeds,
        "quick": cfg.quick,
        "episodes": {t: compares[t].resolved_episodes() for t in tasks},
        "sac": (cmp.quick_sac(cfg.sac) if cfg.quick else cfg.sac).to_dict(),
        "task_sac": {t: compares[t].resolved_sac().to_dict() for t in tasks},
        "env": list(cfg.env),
        "score": "oracle cost / cost (task's evaluation cost)",
        "aggregate_iqm": {m: vars(e) for m, e in agg.items()},
        "per_task_iqm": {t: {m: vars(e) for m, e in v.items()} for t, v in per_task.items()},
        "within_target": {f"{t}/{m}": k for (t, m), k in within.items()},
        "within_target_last_policy": {f"{t}/{m}": k for (t, m), k in within_last.items()},
        "select": cfg.select,
        "target_ratio": TARGET_RATIO, "bootstrap": stats.bootstrap_backend(),
        "wall_time_s": {"runs": t_runs, "total": time.perf_counter() - t0},
        # the runs' own training-loop wall time over every call that made them (a suite resumed
        # across days took far longer than its last call), and how many that call reused
        **{k: sum(task_summary[t][k] for t in tasks) for k in ("run_wall_s_sum", "runs_reused",
                                                              "runs")},
        "backend": cfg.backend, "address": cfg.address,
        "ran_on": backend_description(cfg.backend, cfg.address, cfg.workers,
                                      sum(len(compares[t].train_configs()) for t in tasks)),
        "reports": {t: str(p) for t, p in reports.items()},
        "figures": [str(fig), str(bars)],
    }
    write_json(out / "summary.json", jsonable(summary))
    path = out / "leaderboard.md"
    falls = {(t, m): sum(r["falls"] for r in rows if r["task"] == t and r["method"] == m)
             for t in tasks for m in methods}
    lines = anchored.markdown_section(rows, tasks, methods, seeds, reps=cfg.bootstrap_reps)
    atomic_write_text(path, _markdown(cfg, tasks, methods, n_seeds, summary, agg, per_task,
                                      within, falls, compares, [fig, bars], within_last,
                                      anchored_lines=lines))
    return path


def _markdown(cfg, tasks, methods, n_seeds, s, agg, per_task, within, falls, compares,
              figs, within_last, anchored_lines=()) -> str:
    best = cfg.select == "best"
    pending = s["pending_tasks"]
    L = ["# dacph suite: leaderboard" + (" (partial)" if pending else ""), ""]
    if pending:
        L += [f"**Partial: {len(tasks)} of {len(tasks) + len(pending)} tasks reported; not in it: "
              f"{', '.join(pending)}, whose runs had not all ended well when this was written.** "
              "The suite rewrites this file as each task's runs end, and the whole of it at the "
              "end (an interrupted suite, or one with failed runs, resumes with the same "
              "command).", ""]
    n = lambda k, word: f"{k} {word}" + ("" if k == 1 else "s")  # noqa: E731
    L += [f"{n(len(tasks), 'task')} x {n(len(methods), 'method')} x {n(n_seeds, 'seed')} "
          f"({s['seed_list'][0]}.."
         f"{s['seed_list'][-1]}" + (", none used to tune a task)" if s["seed_list"][0] >= FIRST_FRESH_SEED
                                    else "; seeds below 10 were used to tune task designs)")
         + (" (**--quick**: budgets capped at "
            f"{QUICK_EPISODES} episodes, 64x64 SAC; a smoke-level leaderboard)" if cfg.quick else "")
         + ". Every method of a task runs on the task's design, budget and evaluation states.", "",
         "Score of a run: oracle cost / cost, both on the task's own evaluation cost "
         "(1 = the oracle's cost; above 1 = cheaper than the oracle, which is a reference, not a "
         f"bound). 'within {TARGET_RATIO}x': seeds whose final cost is at most {TARGET_RATIO}x the "
         "oracle's. IQM over seeds (over seeds x tasks for the aggregate) with 95 % CIs from "
         f"{s['bootstrap']}. IQM at fewer than 4 runs is the plain mean.", "",
         ("Reported policy, the same rule for every learned method: the learning-curve point "
          "with the lowest cost on the validation states, which are disjoint from the evaluation "
          "states the scores come from (`--select best`); the last column counts the runs whose "
          "last policy is within the target." if best else
          "Reported policy: the last one of each run (`--select last`)."), "",
         "## Aggregate over tasks", "",
         md_row(["method", "normalized score IQM [95 % CI]", f"runs within {TARGET_RATIO}x"]
                + ([f"last policy within {TARGET_RATIO}x"] if best else [])),
         "|---|---|---|" + ("---|" if best else "")]
    for m in methods:
        k = sum(within[(t, m)] for t in tasks)
        kl = sum(within_last[(t, m)] for t in tasks)
        L.append(md_row([m, agg[m].fmt(".3g"), f"{k}/{n_seeds * len(tasks)}"]
                        + ([f"{kl}/{n_seeds * len(tasks)}"] if best else [])))
    L += ["", *anchored_lines]
    L += ["", "## Per task", "",
          md_row(["task", "budget [episodes]", *methods]), "|---" * (len(methods) + 2) + "|"]
    for t in tasks:
        cells = [f"{per_task[t][m].fmt('.3g')} ({within[(t, m)]}/{n_seeds})" for m in methods]
        L.append(md_row([t, s["episodes"][t], *cells]))
    own = {t: {k: v for k, v in s["task_sac"][t].items() if s["sac"].get(k) != v} for t in tasks}
    L += ["", "Cells: normalized score IQM [95 % CI] (seeds within "
          f"{TARGET_RATIO}x of the oracle's cost).", ""]
    L += [f"- `{t}` runs with its own SAC settings (`dacph list`), for every learned method: "
          + ", ".join(f"`{k}` = {v}" for k, v in kw.items()) for t, kw in own.items() if kw]
    L += [""] if any(own.values()) else []
    L += ["## Per task: cost / oracle, RMS |u - u*|, episodes to 1.1x the oracle, falls", "",
          "IQM [95 % CI] over seeds, from each task's compare report (linked below, with its "
          "learning curves). Episodes to 1.1x: first learning-curve point within 10 % of the "
          "oracle's cost (budget + 1 when never); falls: evaluation episodes ended by a fall, "
          "summed over seeds.", "",
          cmp.md_row(["task", "method", "cost / oracle", "RMS |u - u*|", "episodes to 1.1x",
                      "falls"]), "|---|---|---|---|---|---|"]
    for t in tasks:
        iqm = rd.read_json(Path(compares[t].out) / "summary.json")["iqm"]
        for m in methods:
            cell = lambda k: stats.Estimate.fmt_stored(iqm.get(k, {}).get(m))  # noqa: E731
            L.append(cmp.md_row([t, m, cell("cost_ratio"), cell("rms_u_minus_oracle"),
                                 cell("episodes_to_threshold_censored"), falls[(t, m)]]))
    L += ["", "## Files", ""]
    L += [f"- `{Path(p).relative_to(cfg.out)}`" for p in figs]
    L += [f"- `{t}/report.md`: {ev.task_table()[t].description}" for t in tasks]
    L += ["- `scores.csv` (one row per task, method and seed), `summary.json`", "",
          f"Wall time of this call: {s['wall_time_s']['total']:.0f} s "
          f"({s['wall_time_s']['runs']:.0f} s of runs on {s['ran_on']}; {s['runs_reused']} of "
          f"{s['runs']} runs finished before it started and were reused). The runs' own "
          f"training loops took {s['run_wall_s_sum'] / 3600:.2f} h of worker time in all "
          "(metrics.csv's wall time summed over runs, whichever call made them).",
          ""]
    return "\n".join(L)


def main() -> None:
    import tyro  # noqa: PLC0415

    print(run_suite(tyro.cli(SuiteConfig)))


if __name__ == "__main__":
    main()
