"""``dacph generalize``: trained policies under conditions they were not trained on.

Reads the finished runs of a compare or suite folder (``--runs DIR``; or, with ``--quick``, runs
a quick compare of ``--task`` first) and evaluates every learned run's final policy, and the
``lhs`` and ``oracle`` baselines, over a grid of conditions on the task's fixed evaluation
states. No policy is retrained: a condition is an environment keyword set at evaluation
(``dacph eval --env``). The grid (``conditions``):

- friction scale 0.25, 0.5, 2 and 4; Coulomb friction 0, 0.1 and 0.3 N.m; actuator lag of two
  control periods; gear error -20 % and +20 % (model inaccuracies);
- the LHS gains retuned to a design twice as fast and one half as fast (the paper's claim: the
  gains change without retraining the RHS map), and the integrator switched over;
- on the arms, targets outside the training range;
- measurement noise on q and qdot, torque noise, a delay of one control period and impulse
  pushes: the robustness conditions of RealAIGym's double-pendulum leaderboard.

A policy trained with ``randomize`` (Coulomb friction and gear error drawn per training episode,
the ranges of the grid's) is trained here beside the compare's ``dac`` runs, with their seeds,
budget and SAC, and evaluated on the same grid (``--randomized false`` leaves it out).

Metrics at each condition, for each run (the oracle rerun at that condition, from the same
states):
- cost / oracle cost, both the task's own evaluation cost at that condition;
- retuning fidelity: RMS over time of q(t) - q_oracle(t), the oracle being the closed loop of
  the LHS design in use (0 for the oracle itself);
- RMS |u - u*| and the fall rate;
- the pass rate: the fraction of episodes whose cost is at most ``threshold`` x the oracle's
  from the same state. The **robustness score** of a run is its pass rate over every condition
  but the nominal one (RealAIGym's score is such a fraction).

Across seeds: IQM with 95 % stratified-bootstrap CIs (``experiments.stats``). Writes
``report.md``, ``summary.json``, ``results.csv`` (one row per run and condition),
``figures/degradation.png``, ``figures/fidelity.png`` and ``figures/robustness.png`` into
``--out``; each run's grid is kept in ``evals/`` as it finishes, so an interrupted generalize
continues where it stopped (a grid is read again only for the same run, checkpoint, states,
conditions and source hash: after a change to the code every grid is evaluated again).

The randomized runs start as every protocol's do (:func:`experiments.launch.launch`); they and
the grids go to ``--backend``: this machine's processes, or one Ray task per run and per grid
(``--backend ray [--address HOST:PORT]``). Either way Ctrl-C ends the workers.
"""
from __future__ import annotations

import concurrent.futures as cf
import fnmatch
import json
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from envs.config import scaled_gains
from envs.registry import merge_overrides
from experiments import evaluate as ev
from experiments import plots
from experiments import rundirs as rd
from experiments import stats
from experiments.checkpoints import latest_checkpoint
from experiments.checks import check_fields
from experiments.files import atomic_write_text, write_csv, write_json
from experiments.launch import launch
from experiments.pool import check_backend, executor
from experiments.protocols import compare as cmp
from experiments.protocols.batch import training_jobs
from experiments.protocols.train import TrainConfig, provenance
from experiments.provenance import finished_runs, source_hash
from experiments.report import jsonable, md_row
from experiments.workers import init_worker, worker_count

#: the randomized policy's ranges, drawn per training episode: the grid's Coulomb and gear span
RANDOMIZE = {"coulomb": (0.0, 0.3), "gear_error": (-0.2, 0.2)}
RANDOMIZED = "dac+rand"
#: the groups whose retuning fidelity the report tabulates (with CIs)
FIDELITY_GROUPS = ("nominal", "retuned LHS")
#: the robustness score's threshold: episode cost <= THRESHOLD x the oracle's from that state
THRESHOLD = 1.2


@dataclass(frozen=True)
class Condition:
    """One evaluation condition: a name (``--conditions``), its group (a panel of the figure),
    a label and the environment keywords it sets."""

    name: str
    group: str
    label: str
    kwargs: dict[str, Any]


def conditions(task: str, env_kwargs: dict[str, Any] | None = None) -> list[Condition]:
    """The grid for ``task`` (the runs' extra keywords ``env_kwargs`` applied): nominal first.
    Levels that depend on the task are set from its environment: the lag and delay in control
    periods, the torque noise and pushes as fractions of the input's half range, the retuned
    gains from the design's own."""
    env = ev.make_env(task, "dac", env_kwargs).unwrapped
    Ts, half = env.control_period, float(np.min(env.plant.u_high))
    c = [Condition("nominal", "nominal", "nominal", {})]
    c += [Condition(f"friction_x{v:g}", "friction scale", f"x{v:g}", {"friction_scale": v})
          for v in (0.25, 0.5, 2.0, 4.0)]
    c += [Condition(f"coulomb_{v:g}", "Coulomb friction", f"{v:g}", {"friction": {"coulomb": v}})
          for v in (0.0, 0.1, 0.3)]
    c += [Condition("lag_2Ts", "actuator", f"lag {2 * Ts:g} s", {"friction": {"actuator_lag": 2 * Ts}}),
          Condition("gear_-20", "actuator", "gear -20 %", {"friction": {"gear_error": -0.2}}),
          Condition("gear_+20", "actuator", "gear +20 %", {"friction": {"gear_error": 0.2}})]
    for name, label, f in (("gains_fast", "2x faster", 2.0), ("gains_slow", "2x slower", 0.5)):
        c.append(Condition(name, "retuned LHS", label, {"gains": retuned_gains(env, f)}))
    if env.lhs_law in ("momentum", "lqr"):  # the laws with an integrator (the cart-pole's LQR
        on = env.integrating                 # integrates the cart's position error)
        c.append(Condition("integrator_off" if on else "integrator_on", "retuned LHS",
                           "integrator off" if on else "integrator on", {"integrator": not on}))
    if env.task.TARGET_VARIES and env.system in ("arm2", "chain") and not env.task.tracking:
        lo = float(np.max(np.abs(env.task.target_range)))
        c.append(Condition("targets_unseen", "targets", f"|q_d| in [{lo:.2f}, {1.5 * lo:.2f}]",
                           {"target_range": (lo, 1.5 * lo)}))
    c += [Condition("obs_noise_low", "noise", "meas. 0.005/0.05", {"obs_noise": (0.005, 0.05)}),
          Condition("obs_noise_high", "noise", "meas. 0.02/0.2", {"obs_noise": (0.02, 0.2)}),
          Condition("torque_noise_2", "noise", "torque 2 %", {"torque_noise": 0.02 * half}),
          Condition("torque_noise_10", "noise", "torque 10 %", {"torque_noise": 0.1 * half}),
          Condition("delay_1", "delay and pushes", f"delay {Ts:g} s", {"delay": 1}),
          Condition("impulse", "delay and pushes", "push 50 % / 2 s",
                    {"impulse": (0.5 * half, 2.0)})]
    return c


def retuned_gains(env, factor: float):
    """The env's LHS design made ``factor`` times as fast (``envs.config.scaled_gains``): for
    the momentum law and computed torque (K21, K22) -> (factor^2 K21, factor K22) (natural
    frequency x factor, same damping ratio); for the cart-pole's LQR (Q, R) -> (Q, R / factor^4)
    (a cheaper input, a faster loop). The energy-shaping law (lhs='energy') retunes its
    balancing law's gains the same way."""
    return scaled_gains(env.system, env.lhs_law, env.gains, factor)


def _merged(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra`` on top (``envs.registry.merge_overrides``: friction merged field
    by field); randomization off (a condition is one fixed plant)."""
    return merge_overrides({k: v for k, v in base.items() if k != "randomize"}, extra)


# ---------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class GeneralizeConfig:
    """``dacph generalize``: trained policies over a grid of unseen conditions, with CIs."""

    runs: Path | None = None
    """A compare or suite folder whose finished runs to evaluate (its ``runs/`` subfolders)."""
    quick: bool = False
    """Without --runs: run ``dacph compare --quick --task TASK`` into OUT/compare first."""
    task: str | None = None
    """With --quick: the task to train (default pendulum); with --runs: only this task's runs
    (default: every task found)."""
    only: tuple[str, ...] = ()
    """With --runs: only the runs whose folder name matches one of these shell patterns, e.g.
    ``'pendulum__dac__reward-port__*'`` of a hypotheses folder, whose runs of one task differ in
    their environment keywords (one generalize call takes one set; default: every run)."""
    out: Path = Path("runs/generalize")
    """Output folder: report.md, summary.json, results.csv, figures/, evals/ (and runs/ for the
    randomized policy, compare/ with --quick)."""
    conditions: tuple[str, ...] = ()
    """Conditions to evaluate (default: the whole grid; the names are in the report)."""
    episodes: int | None = None
    """Evaluation states per condition (default: each run's own final-evaluation count)."""
    threshold: float = THRESHOLD
    """Robustness: an episode passes when its cost is at most this x the oracle's."""
    randomized: bool = True
    """Also train a dac policy with randomized Coulomb friction and gear error (the compare's
    seeds, budget and SAC) and evaluate it on the grid."""
    workers: int | None = None
    """Parallel evaluation (and training) processes on this machine, or the CPUs of a local
    Ray (None: os.cpu_count())."""
    backend: Literal["process", "ray"] = "process"
    """Where the randomized runs (and, with --quick, the compare's) train and the grids are
    evaluated: ``process``, a process pool on this machine; ``ray``, one Ray task per run or
    grid (a local Ray, or the cluster at --address; the ray extra)."""
    address: str | None = None
    """With --backend ray: HOST:PORT of a running Ray cluster's head (``ray start --head``)
    to run on; --runs and --out must be on a filesystem every node sees (README)."""
    bootstrap_reps: int = 1000
    """Bootstrap replications of the confidence intervals (1000, not compare's 2000: the grid
    has about 100 of them, and rliable's IQM bootstrap takes 0.5 s each at 2000)."""
    progress: bool = True
    """Show progress bars."""
    reuse_stale: bool = False
    """Reuse the randomized runs (and, with --quick, the compare's) in --out even when other
    code or another task design made them (see dacph compare --reuse-stale)."""
    seed_batch: bool = True
    """Train the seeds of the randomized runs (and, with --quick, the compare's) in lockstep as
    seed batches (``dacph compare``'s default); --no-seed-batch: every seed in a process of its
    own, the reference path."""

    def validate(self) -> None:
        if self.runs is not None and self.quick:
            raise ValueError("--quick trains its own runs; give --runs DIR or --quick, not both")
        if self.only and self.runs is None:
            raise ValueError("--only picks runs of --runs DIR; --quick evaluates the runs it "
                             "trains, all of them")
        if self.runs is None and not self.quick:
            raise ValueError("give --runs DIR (a compare or suite folder) or --quick (a quick "
                             "compare of --task first)")
        if self.runs is not None and not Path(self.runs).is_dir():
            raise FileNotFoundError(f"--runs {self.runs}: no such folder")
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"--threshold must be a number > 0, got {self.threshold!r}")
        check_fields(self, {"workers": 1, "bootstrap_reps": 20, "episodes": 1})
        if self.task is not None:
            ev.check_task(self.task)
        check_backend(self.backend, self.address)
        if self.address is not None:  # refused now, not after --quick's compare has trained
            from experiments.ray_backend import check_reachable  # noqa: PLC0415

            check_reachable(self.address)


def find_runs(folder: Path, task: str | None = None, only: tuple[str, ...] = ()
              ) -> list[tuple[TrainConfig, Path]]:
    """The finished learned runs under ``folder`` (a compare's ``runs/``, a suite's
    ``TASK/runs/``), as (config, run directory), sorted by task, method and seed; with
    ``only``, those whose folder name matches one of its shell patterns."""
    found = []
    for run in finished_runs(folder):
        if only and not any(fnmatch.fnmatchcase(run.name, p) for p in only):
            continue
        cfg = TrainConfig.from_dict(rd.read_config(run))
        if cfg.method in ev.LEARNED_METHODS and (task is None or cfg.task == task):
            found.append((cfg, run))
    return sorted(found, key=lambda cr: (cr[0].task, _label(cr[0]), cr[0].seed))


def _label(cfg: TrainConfig) -> str:
    return RANDOMIZED if "randomize" in cfg.env_kwargs() else cfg.method


# ---------------------------------------------------------------------------- evaluation
def oracle_job(job: dict[str, Any]) -> list[ev.Rollout]:
    """The oracle's rollouts at one condition (a worker's job: ``task``, ``env_kwargs`` with
    the condition's, ``episodes``), the reference every run is scored against there (as one
    batch where the condition has a vector form)."""
    from agents import make_baseline  # noqa: PLC0415

    init_worker()
    env = ev.make_env(job["task"], "oracle", job["env_kwargs"])
    return ev.evaluate(env, make_baseline("oracle"), ev.eval_seeds(job["episodes"]))


def _row(label: str, seed: int, cond: Condition, rolls: list[ev.Rollout],
         oracle: list[ev.Rollout], threshold: float) -> dict[str, Any]:
    cost = ev.mean_cost(rolls)
    o_cost = ev.mean_cost(oracle)
    passed = [r.metrics["cost"] <= threshold * o.metrics["cost"] for r, o in zip(rolls, oracle)]
    return {
        "method": label, "seed": seed, "condition": cond.name, "group": cond.group,
        "label": cond.label, "eval_cost": cost, "oracle_cost": o_cost,
        "cost_ratio": ev.cost_ratio(cost, o_cost),
        "fidelity": float(np.mean([ev.tracking_fidelity(r, o) for r, o in zip(rolls, oracle)])),
        "rms_u_minus_oracle": float(np.mean([r.metrics["rms_u_minus_oracle"] for r in rolls])),
        "fall_rate": float(np.mean([r.metrics["hard_violation"] for r in rolls])),
        "pass_rate": float(np.mean(passed)),
    }


def eval_job(job: dict[str, Any]) -> list[dict[str, Any]]:
    """One run's grid, or a baseline's (``job['baseline']``), a worker's job: rows of
    ``_row``, cached in ``job['cache']``.

    A baseline (no seed) runs again here, one episode after another on the single env,
    against the reference rollouts that ``oracle_job`` ran as one batch: the oracle's fidelity
    and cost ratio come out 0 and 1 only if the two closed loops agree (a test checks it)."""
    from agents import make_baseline  # noqa: PLC0415
    from experiments.protocols.evaluate import load_run_policy  # noqa: PLC0415

    cached = _cached_rows(job)
    if cached is not None:
        return cached
    init_worker()
    if "baseline" in job:
        label, seed, method, batched = job["baseline"], -1, "oracle", False
        policy = make_baseline(label)
    else:
        label, seed, method, batched = job["label"], job["seed"], job["method"], True
        policy, _ = load_run_policy(Path(job["run"]))
    seeds, rows = ev.eval_seeds(job["episodes"]), []
    for cond in job["grid"]:
        env = ev.make_env(job["task"], method, _merged(job["env_kwargs"], cond.kwargs))
        rolls = ev.evaluate(env, policy, seeds, batched=batched)
        rows.append(_row(label, seed, cond, rolls, job["oracle"][cond.name], job["threshold"]))
    write_json(Path(job["cache"]), {"key": _cache_key(job), "rows": rows})
    return rows


def _cache_key(job: dict[str, Any]) -> Any:
    """What a cached grid was evaluated for: the run (its folder, resolved: the same run given
    as a relative or an absolute path is one run) and its checkpoint (a baseline: its name,
    the task and the runs' keywords), the states, the threshold, every condition (a changed
    condition is evaluated again) and the source hash of the code that evaluated it
    (``provenance.source_hash``: after a change to the environments, the agents or this
    protocol every grid is evaluated again, as runs are trained again)."""
    keys = ("baseline", "task", "env_kwargs") if "baseline" in job else ("run", "checkpoint")
    return _resolved(jsonable({**{k: job[k] for k in (*keys, "episodes", "threshold",
                                                      "source_hash")},
                               "conditions": [vars(c) for c in job["grid"]]}))


def _resolved(key: Any) -> Any:
    """A cache key with its run folder resolved (a baseline's key, or none, as it is)."""
    if isinstance(key, dict) and "run" in key:
        return {**key, "run": os.path.realpath(key["run"])}
    return key


def _cached_rows(job: dict[str, Any]) -> list[dict[str, Any]] | None:
    """The job's rows from ``OUT/evals/RUN.json`` when they were evaluated for this job (a
    cache written with the run's path as given, before keys were resolved, is resolved here)."""
    cache = Path(job["cache"])
    if cache.is_file():
        saved = rd.read_json(cache)
        if _resolved(saved.get("key")) == _cache_key(job):
            return saved["rows"]
    return None


def _randomized_configs(found: list[tuple[TrainConfig, Path]], out: Path, *,
                        reuse_stale: bool = False) -> list[TrainConfig]:
    """One dac run with ``randomize`` per dac run found: its seed, budget, SAC and protocol."""
    cfgs = []
    for cfg, _ in found:
        if cfg.method != "dac" or "randomize" in cfg.env_kwargs():
            continue
        env = tuple(e for e in cfg.env if not e.startswith("randomize="))
        rand = "randomize=" + json.dumps({k: list(v) for k, v in RANDOMIZE.items()})
        cfgs.append(replace(cfg, env=(*env, rand), out=out / "runs",
                            name=f"{cfg.task}__{RANDOMIZED}__{cfg.seed}", progress=False,
                            reuse_stale=reuse_stale))
    return cfgs


# ---------------------------------------------------------------------------- the command
def run_generalize(cfg: GeneralizeConfig) -> Path:
    """Evaluate the runs over the grid and write the report; returns the path of report.md."""
    cfg.validate()
    init_worker()
    t0 = time.perf_counter()
    out = Path(cfg.out)
    source = Path(cfg.runs) if cfg.runs is not None else out / "compare"
    task = cfg.task or "pendulum" if cfg.quick else cfg.task
    if cfg.quick:
        _pick(conditions(task), cfg.conditions, task)  # before training: a bad name fails now
        cmp.run_compare(cmp.CompareConfig(task=task, out=source, quick=True,
                                          workers=cfg.workers, backend=cfg.backend,
                                          address=cfg.address, record=1,
                                          reuse_stale=cfg.reuse_stale,
                                          seed_batch=cfg.seed_batch, progress=cfg.progress))
    found = find_runs(source, task, cfg.only)
    if not found:
        hint = ("--only matches the run folders' names (TASK__METHOD__...__SEED)" if cfg.only
                else "run dacph compare first, or use --quick")
        raise ValueError(f"no finished learned runs (dac, e2e, residual)"
                         f"{f' of task {task}' if task else ''}"
                         f"{f' named {list(cfg.only)}' if cfg.only else ''} under {source}; "
                         f"{hint}")
    grids = {t: _grid(cfg, t, [(c, r) for c, r in found if c.task == t])
             for t in dict.fromkeys(c.task for c, _ in found)}  # bad conditions fail here
    rcfgs = _randomized_configs(found, out, reuse_stale=cfg.reuse_stale) if cfg.randomized else []
    for c in rcfgs:
        c.validate()

    def evaluate(done: list[dict[str, Any]]) -> Path:
        """Every run's grid (the randomized runs' too), then the report."""
        runs = found + [(c, Path(d["run"])) for c, d in zip(rcfgs, done)]
        t_train = time.perf_counter() - t0
        sections = {}
        for task, (grid, base_kw) in grids.items():
            sections[task] = _task_grid(cfg, task, [(c, r) for c, r in runs if c.task == task],
                                        grid, base_kw, out)
        return _write(cfg, sections, out, t_train=t_train, t0=t0)

    jobs = training_jobs(rcfgs, seed_batch=cfg.seed_batch, backend=cfg.backend,
                         address=cfg.address, workers=cfg.workers)
    return launch("generalize", out, rcfgs,
                  provenance=provenance, backend=cfg.backend, address=cfg.address,
                  workers=cfg.workers, progress=cfg.progress, **jobs,
                  desc="randomized dac", what="randomized dac runs", report=evaluate)


def _grid(cfg: GeneralizeConfig, task: str, runs: list[tuple[TrainConfig, Path]]
          ) -> tuple[list[Condition], dict[str, Any]]:
    """The conditions to evaluate ``task``'s runs at, and the runs' shared keywords."""
    base_kw = _merged(runs[0][0].env_kwargs(), {})
    other = [r.name for c, r in runs if _merged(c.env_kwargs(), {}) != base_kw]
    if other:
        more = f" and {len(other) - 3} more" if len(other) > 3 else ""
        raise ValueError(f"the {task} runs under one folder must share their environment "
                         f"keywords (randomize aside): {', '.join(other[:3])}{more} differ "
                         f"from {runs[0][1].name} (under {runs[0][1].parent}); evaluate one "
                         "set at a time with --only PATTERN (their folder names)")
    seen: dict[tuple[str, int], str] = {}
    for c, r in runs:  # a method's seeds are its samples: two runs of one seed are two arms
        twin = seen.setdefault((_label(c), c.seed), r.name)
        if twin != r.name:
            raise ValueError(f"two {task} runs of {_label(c)} seed {c.seed}: {twin} and {r.name} "
                             "(under one folder each method has one run a seed: they differ "
                             "in their SAC or budget); evaluate one set at a time with --only "
                             "PATTERN (their folder names)")
    return _pick(conditions(task, base_kw), cfg.conditions, task), base_kw


def _pick(grid: list[Condition], names: tuple[str, ...], task: str) -> list[Condition]:
    """The nominal condition and those ``names`` (all when empty); an unknown name is refused
    with the grid listed."""
    if not names:
        return grid
    known = [c.name for c in grid]
    bad = [c for c in names if c not in known]
    if bad:
        raise ValueError(f"unknown condition(s) {bad} for {task}; accepted: {', '.join(known)}")
    return [c for c in grid if c.name == "nominal" or c.name in names]


def _task_grid(cfg: GeneralizeConfig, task: str, runs: list[tuple[TrainConfig, Path]],
               grid: list[Condition], base_kw: dict[str, Any], out: Path) -> dict[str, Any]:
    """Every run of ``task`` over ``grid``, and the baselines: results rows."""
    n = cfg.episodes or runs[0][0].eval_episodes
    jobs = []
    for c, run in runs:
        latest = latest_checkpoint(run)
        jobs.append({"run": str(run), "checkpoint": latest[0] if latest else None, "episodes": n,
                     "threshold": cfg.threshold, "source_hash": source_hash(),
                     "task": task, "method": c.method, "label": _label(c), "seed": c.seed,
                     "env_kwargs": c.env_kwargs(), "grid": grid,
                     "cache": str(out / "evals" / f"{run.name}.json")})
    jobs += [{"baseline": m, "task": task, "env_kwargs": base_kw, "episodes": n,
              "threshold": cfg.threshold, "source_hash": source_hash(), "grid": grid,
              "cache": str(out / "evals" / f"{task}__{m}.json")} for m in ev.BASELINE_METHODS]
    rows, evaluated = _pool(jobs, cfg, base_kw)
    return {"grid": grid, "rows": rows, "episodes": n, "seeds": sorted({c.seed for c, _ in runs}),
            "select": sorted({c.select for c, _ in runs}), "grids": len(jobs),
            "evaluated": evaluated}


def _pool(jobs: list[dict[str, Any]], cfg: GeneralizeConfig, base_kw: dict[str, Any]
          ) -> tuple[list[dict[str, Any]], int]:
    """The jobs' rows, in job order, and how many grids were evaluated (not read): the cached
    ones read, the others evaluated on the workers of ``--backend`` (:func:`experiments.pool.
    executor`: they end on Ctrl-C), after the oracle's reference rollouts at each condition
    under the runs' keywords ``base_kw`` (computed there too, and only when some job needs
    them)."""
    from tqdm.auto import tqdm  # noqa: PLC0415

    cached = [_cached_rows(j) for j in jobs]  # read once, here: cached grids go to no worker
    todo = [i for i, c in enumerate(cached) if c is None]
    task, grid, n = jobs[0]["task"], jobs[0]["grid"], jobs[0]["episodes"]
    if cfg.progress:
        runs = sum("baseline" not in j for j in jobs)
        print(f"{task}: {runs} runs' and {len(jobs) - runs} baselines' grids ({len(grid)} "
              f"conditions x {n} states): {len(jobs) - len(todo)} cached in "
              f"{Path(jobs[0]['cache']).parent} (read), {len(todo)} to evaluate", flush=True)
    if not todo:
        return [r for rows in cached for r in rows], 0
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="grid", desc="generalize",
               disable=not cfg.progress, dynamic_ncols=True)
    try:
        with executor(cfg.backend, cfg.address,
                      worker_count(cfg.workers, max(len(todo), len(grid)))) as submit:
            refs = [submit(oracle_job, {"task": task, "episodes": n,
                                        "env_kwargs": _merged(base_kw, c.kwargs)}) for c in grid]
            oracle = {c.name: f.result() for c, f in zip(grid, refs)}
            futures = {i: submit(eval_job, {**_absolute(jobs[i]), "oracle": oracle})
                       for i in todo}
            for _ in cf.as_completed(futures.values()):
                bar.update(1)
            for i in todo:  # a failed job raises here, its finished peers cached
                cached[i] = futures[i].result()
    finally:
        bar.close()
    return [r for rows in cached for r in rows], len(todo)


def _absolute(job: dict[str, Any]) -> dict[str, Any]:
    """``job`` with its files at absolute paths, which a worker whose working directory differs
    (a Ray node's) reads and writes as well (the cache key resolves the run's path anyway)."""
    return {**job, **{k: os.path.abspath(job[k]) for k in ("run", "cache") if k in job}}


# ---------------------------------------------------------------------------- report
def _values(rows, method: str, condition: str, key: str) -> np.ndarray:
    """``key`` of ``method``'s rows at ``condition``: one value a seed (a baseline: one)."""
    return np.array([r[key] for r in rows if r["method"] == method
                     and r["condition"] == condition], float)


def _estimates(rows, methods, grid, key, reps) -> dict[str, dict[str, stats.Estimate]]:
    """condition -> method -> IQM [95 % CI] over seeds of ``key``."""
    return {c.name: stats.interval_estimates(
        {m: _values(rows, m, c.name, key) for m in methods}, reps=reps) for c in grid}


def _pass_rates(rows, method: str) -> np.ndarray:
    """One value a seed: ``method``'s fraction of episodes within the threshold over every
    non-nominal condition (the robustness score's per-seed value)."""
    seeds = sorted({r["seed"] for r in rows if r["method"] == method})
    return np.array([np.mean([r["pass_rate"] for r in rows if r["method"] == method
                              and r["seed"] == s and r["condition"] != "nominal"])
                     for s in seeds])


def _robustness(rows, methods, reps) -> dict[str, stats.Estimate]:
    """method -> IQM over seeds of the pass rate over every non-nominal condition."""
    return stats.interval_estimates({m: _pass_rates(rows, m) for m in methods}, reps=reps)


def _verdicts(rows, methods, designs, reps) -> list[dict[str, Any]]:
    """The study's two A-against-B claims, each a probability of improvement over seeds with its
    95 % CI and verdict (``stats.verdict``): at every design of ``designs`` (the fidelity
    table's conditions: the training design and the retuned ones), each learned method
    follows the design more closely than lhs (a lower retuning fidelity: the learned RHS map
    carries over to gains it was not trained with, where lhs has no RHS map at all); and
    ``dac+rand``'s robustness score is higher than dac's (randomized training generalizes)."""
    learned = [m for m in methods if m not in ev.BASELINE_METHODS]
    out = []
    for c in designs if "lhs" in methods else []:
        for m in learned:
            p = stats.probability_of_improvement(-_values(rows, m, c.name, "fidelity"),
                                                 -_values(rows, "lhs", c.name, "fidelity"),
                                                 reps=reps)
            out.append({"claim": f"{m} follows the LHS design in use ({c.label}) more closely "
                                 "than lhs",
                        "better": m, "worse": "lhs", "condition": c.name,
                        "metric": "fidelity", "p_improvement": vars(p),
                        "verdict": stats.verdict(p)})
    if RANDOMIZED in methods and "dac" in methods:
        p = stats.probability_of_improvement(_pass_rates(rows, RANDOMIZED),
                                             _pass_rates(rows, "dac"), reps=reps)
        out.append({"claim": f"{RANDOMIZED} is more robust than dac (robustness score)",
                    "better": RANDOMIZED, "worse": "dac", "condition": "every non-nominal",
                    "metric": "robustness", "p_improvement": vars(p),
                    "verdict": stats.verdict(p)})
    return out


def _write(cfg: GeneralizeConfig, sections: dict[str, dict[str, Any]], out: Path, *,
           t_train: float, t0: float) -> Path:
    (out / rd.FIGURES).mkdir(parents=True, exist_ok=True)
    all_rows, summary, figs = [], {"tasks": {}, "threshold": cfg.threshold,
                                   "bootstrap": stats.bootstrap_backend()}, []
    L = ["# dacph generalize", ""]
    across: dict[str, dict[str, Any]] = {}  # task -> robustness and nominal cost / oracle
    for task, sec in sections.items():
        rows, grid = sec["rows"], sec["grid"]
        all_rows += [{"task": task, **r} for r in rows]
        methods = list(dict.fromkeys(r["method"] for r in rows))
        ratio = _estimates(rows, methods, grid, "cost_ratio", cfg.bootstrap_reps)
        retuned = [c for c in grid if c.group in FIDELITY_GROUPS]  # the fidelity table's rows
        fid = _estimates(rows, methods, retuned, "fidelity", cfg.bootstrap_reps)
        umiss = _estimates(rows, methods, grid, "rms_u_minus_oracle", cfg.bootstrap_reps)
        falls = {c.name: {m: float(np.mean(_values(rows, m, c.name, "fall_rate")))
                          for m in methods} for c in grid}
        robust = _robustness(rows, methods, cfg.bootstrap_reps)
        verdicts = _verdicts(rows, methods, retuned, cfg.bootstrap_reps)
        suffix = f"_{task}" if len(sections) > 1 else ""
        figs.append(plots.degradation_figure(
            grid, ratio, out / rd.FIGURES / f"degradation{suffix}.png",
            title=f"{task}: cost / oracle at each condition (IQM, 95 % CI over "
                  f"{len(sec['seeds'])} seeds)"))
        no_oracle = {c: {m: e for m, e in v.items() if m != "oracle"} for c, v in fid.items()}
        figs.append(plots.interval_figure(  # the oracle's is 0 by construction: left out
            no_oracle, [(c.name, f"{c.label}: RMS q - q_oracle (rad)") for c in retuned],
            out / rd.FIGURES / f"fidelity{suffix}.png", log={c.name for c in retuned},
            title=f"{task}: retuning fidelity, how closely each loop follows the LHS design in "
                  f"use (IQM, 95 % CI over {len(sec['seeds'])} seeds)"))
        figs.append(plots.interval_figure(
            {"robustness": robust}, [("robustness", f"robustness score (episodes within "
                                                    f"{cfg.threshold:g}x the oracle)")],
            out / rd.FIGURES / f"robustness{suffix}.png",
            title=f"{task}: robustness over {len(grid) - 1} conditions"))
        summary["tasks"][task] = {
            "conditions": [vars(c) for c in grid], "episodes": sec["episodes"],
            "seeds": sec["seeds"], "methods": methods,
            "cost_ratio": {c: {m: vars(e) for m, e in v.items()} for c, v in ratio.items()},
            "fidelity": {c: {m: vars(e) for m, e in v.items()} for c, v in fid.items()},
            "rms_u_minus_oracle": {c: {m: vars(e) for m, e in v.items()}
                                   for c, v in umiss.items()},
            "robustness": {m: vars(e) for m, e in robust.items()}, "verdicts": verdicts}
        L += _task_markdown(cfg, task, sec, methods, ratio, fid, umiss, falls, robust, verdicts)
        across[task] = {"robustness": robust, "nominal": ratio["nominal"]}
    if len(sections) > 1:
        L[2:2] = _across_markdown(cfg, across)
    write_csv(out / "results.csv", all_rows)
    grids = sum(sec["grids"] for sec in sections.values())
    grids_new = sum(sec["evaluated"] for sec in sections.values())
    wall = time.perf_counter() - t0
    summary["wall_time_s"] = {"training": t_train, "total": wall}
    summary["grids"] = {"total": grids, "evaluated": grids_new}
    summary["figures"] = [str(p) for p in figs]
    write_json(out / rd.SUMMARY, jsonable(summary))
    L += ["## Files", ""] + [f"- `{Path(p).relative_to(out)}`" for p in figs] + [
        "- `results.csv`: one row per run (or baseline) and condition; `summary.json`; "
        "`evals/`: each run's grid (reused when generalize runs again)", "",
        f"Wall time of this call: {wall:.0f} s ({t_train:.0f} s of training, the quick compare "
        f"and the randomized policy where they ran; {grids_new} of {grids} grids evaluated, the "
        "others read from `evals/`).", ""]
    report = out / rd.REPORT
    atomic_write_text(report, "\n".join(L))
    return report


#: how a run's reported policy was chosen (``TrainConfig.select``), as the report states it
SELECT_TEXT = {"best": "the learning-curve point with the lowest cost on the validation states "
                       "(`select=best`)",
               "last": "the policy at the end of the budget (`select=last`)"}


def _across_markdown(cfg: GeneralizeConfig, across: dict[str, dict[str, Any]]) -> list[str]:
    """Every task's robustness score and nominal cost / oracle, one row per task (the sections
    below hold each task's conditions)."""
    present = {m for a in across.values() for m in a["robustness"]}
    order = ("dac", "e2e", "residual", RANDOMIZED, *ev.BASELINE_METHODS)
    methods = [m for m in order if m in present] + sorted(present - set(order))
    head = [md_row(["task", *methods]), "|---" * (len(methods) + 1) + "|"]

    def cells(key: str) -> list[str]:  # "-": the method has no run of that task
        return [md_row([t, *(a[key][m].fmt(".3g") if m in a[key] else "-" for m in methods)])
                for t, a in across.items()]

    return (["## Across tasks", "",
             f"Robustness score: the fraction of episodes over every non-nominal condition whose "
             f"cost is at most {cfg.threshold:g}x the oracle's from the same state (IQM over "
             "seeds, 95 % CI; each task's conditions are in its section).", "", *head,
             *cells("robustness"), "",
             "Cost / oracle at the nominal condition (IQM over seeds, 95 % CI):", "", *head,
             *cells("nominal"), ""])


def _task_markdown(cfg, task, sec, methods, ratio, fid, umiss, falls, robust, verdicts
                   ) -> list[str]:
    grid, n = sec["grid"], sec["episodes"]
    L = [f"## {task}", "",
         f"- Runs: {', '.join(m for m in methods if m not in ev.BASELINE_METHODS)}, seeds "
         f"{sec['seeds']}; baselines lhs and oracle. {n} fixed evaluation states per condition, "
         "the same for every method; no policy retrained. The oracle is rerun at each condition "
         "(it knows that condition's friction, not its noise, delay or pushes).",
         "- Each run's reported policy: "
         + " and ".join(SELECT_TEXT[k] for k in sec["select"])
         + " (the run's `select`), the policy its own report scores.",
         "- Cost: the task's own evaluation cost; cost / oracle uses the oracle at the same "
         "condition. The oracle is a reference, not a bound: under a state reward a learned "
         "policy can cost less.",
         f"- Robustness score: the fraction of episodes over the {len(grid) - 1} non-nominal "
         f"conditions whose cost is at most {cfg.threshold:g}x the oracle's from the same state "
         "(IQM over seeds, 95 % CI).", ""]
    if RANDOMIZED in methods:
        L.insert(3, f"- `{RANDOMIZED}`: dac trained with randomize={RANDOMIZE} per episode, "
                    "the compare's seeds, budget and SAC otherwise.")
    L += ["### Robustness score", "", md_row(["method", "robustness [95 % CI]"]), "|---|---|"]
    L += [md_row([m, robust[m].fmt(".3g")]) for m in methods]
    if verdicts:
        L += ["", "### Verdicts", "",
              "P(A better than B): rliable's probability of improvement over seeds (Mann-Whitney), "
              "95 % stratified-bootstrap CI; **supported** when the CI lies above 0.5, "
              "**rejected** below, inconclusive otherwise. lhs has no RHS map: a learned RHS "
              "that carries over to a design follows it more closely than lhs does.", "",
              md_row(["claim", "A", "B", "P(A better) [95 % CI]", "verdict"]),
              "|---|---|---|---|---|"]
        L += [md_row([v["claim"], v["better"], v["worse"],
                      stats.Estimate(**v["p_improvement"]).fmt(".2g"), v["verdict"]])
              for v in verdicts]
    L += ["", "### Cost / oracle at each condition (IQM [95 % CI] over seeds)", "",
          md_row(["condition", "group", *methods]), "|---" * (len(methods) + 2) + "|"]
    for c in grid:
        L.append(md_row([f"`{c.name}` {c.label}", c.group,
                         *(ratio[c.name][m].fmt(".3g") for m in methods)]))
    L += ["", "### Retuning fidelity: RMS over time of q - q_oracle (rad), IQM over seeds", "",
          "How closely each closed loop follows the LHS design in use (the oracle's loop): 0 "
          "for the oracle. Under the retuned gains this is the paper's claim that the RHS map "
          "carries over to a new design.", "",
          md_row(["condition", *methods]), "|---" * (len(methods) + 1) + "|"]
    for c in grid:
        if c.group in FIDELITY_GROUPS:
            L.append(md_row([f"`{c.name}` {c.label}", *(fid[c.name][m].fmt(".3g") for m in methods)]))
    L += ["", "### RMS \\|u - u*\\| at each condition (IQM [95 % CI] over seeds)", "",
          "How far each input is from the oracle's u* = RHS^-1(Pi_c) at the same measured "
          "state: the direct measure of whether the RHS map was learned (0 for the oracle; "
          "for lhs, what the RHS it does not model asks for). u is the input applied: under "
          "actuator lag, torque noise or a delay it is not the command, and even the oracle's "
          "is not 0.",
          "",
          md_row(["condition", *methods]), "|---" * (len(methods) + 1) + "|"]
    L += [md_row([f"`{c.name}`", *(umiss[c.name][m].fmt(".3g") for m in methods)]) for c in grid]
    L += ["", "### Fall rate (fraction of evaluation episodes ended by a fall, mean over seeds)",
          "", md_row(["condition", *methods]), "|---" * (len(methods) + 1) + "|"]
    for c in grid:
        vals = [falls[c.name][m] for m in methods]
        if any(v > 0 for v in vals if math.isfinite(v)):
            L.append(md_row([f"`{c.name}`", *(f"{v:.2f}" for v in vals)]))
    L += ["", "(Conditions with no fall in any method are left out.)", ""]
    return L


def main() -> None:
    import tyro  # noqa: PLC0415

    print(run_generalize(tyro.cli(GeneralizeConfig)))


if __name__ == "__main__":
    main()
