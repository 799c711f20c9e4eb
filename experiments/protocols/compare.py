"""``dacph compare``: every method on one task, equal budgets and seeds, IQM with 95 % CIs.

Methods (docs/design.md#methods): ``dac``, ``e2e``, ``residual`` (SAC, one shared
``SACConfig``), ``lhs`` and ``oracle``, and the tuned references ``pd`` and ``lqr`` (no
learning). Each (learned method, seed) is one training run in its own run directory
``out/runs/{task}__{method}__{seed}``; the seeds of a learned method train in lockstep as seed
batches, one process each, with ``--seed-batch`` (experiments/protocols/batch.py: the same runs
to float rounding; by default one process a run). A baseline or reference is deterministic and
learns nothing: one run, ``out/runs/{task}__{method}``, evaluated once, stands for every seed in
the tables. The runs start as every protocol's do
(:func:`experiments.launch.launch`: plan, lock, plan line, run) on the worker pool of
:func:`experiments.pool.run_all` (forkserver context, ``max_workers = os.cpu_count()``, one torch
thread per worker; or one Ray task per run with ``--backend ray``, locally or on the cluster at
``--address``) with the train protocol's job. A finished run already in ``out/runs`` is
reused and an interrupted one resumed, so an interrupted compare continues.

Across seeds: interquartile mean with 95 % stratified-bootstrap confidence intervals (rliable,
see :mod:`experiments.stats`) of the final evaluation cost, the cost ratio to the oracle,
RMS |u - u*|, the steady-state error and the episodes to within 10 % of the oracle's cost.

Writes ``report.md``, ``summary.json``, ``results.csv`` (one row per run), ``curves.csv``,
``figures/*.png`` and ``rollouts/*.rrd`` (each method's final policy, first seed, first evaluation
state) into ``out``.

The SAC and the quick protocol defined here (``DEFAULT_SAC``, ``quick_sac``, ``QUICK_TRAIN``,
``SAC_REASONS``) are also those of ``dacph paper`` and ``dacph suite``.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from agents import SACConfig
from experiments import evaluate as ev
from experiments import plots
from experiments import rundirs as rd
from experiments import stats
from experiments.checks import check_fields
from experiments.files import atomic_write_text, csv_float, read_csv, write_csv, write_json
from experiments.launch import launch
from experiments.pool import backend_description
from experiments.protocols.evaluate import load_run_policy
from experiments.protocols.batch import training_jobs
from experiments.protocols.train import TrainConfig, parse_env_kwargs, provenance
from experiments.report import (env_description, every, fall_text, fmt_range, jsonable, md_row,
                                sac_changes)
from experiments.workers import init_worker, worker_count

#: The SAC of compare and paper: ``SACConfig()``, the agent layer's defaults (tuned once for every
#: learned method, docs/design.md#methods).
DEFAULT_SAC = SACConfig()
#: --quick: 64x64 networks, batch 64 and half the updates (UTD 1, 200 per episode at least)
#: instead of the defaults, for wall time only (a 64x64 update takes 5.7 ms against 13.9 ms at
#: 256x256 / 256 on one core of this machine).
QUICK_SAC_CHANGES = dict(hidden_sizes=(64, 64), batch_size=64, utd_ratio=1.0,
                         min_updates_per_episode=200)
QUICK_SAC = replace(DEFAULT_SAC, **QUICK_SAC_CHANGES)


def quick_sac(sac: SACConfig) -> SACConfig:
    """``sac`` with the quick changes applied to the fields left at their DEFAULT_SAC values
    (so ``--quick --sac.hidden-sizes 128 128`` keeps 128x128)."""
    return replace(sac, **{k: v for k, v in QUICK_SAC_CHANGES.items()
                           if getattr(sac, k) == getattr(DEFAULT_SAC, k)})


#: why a setting differs from SACConfig() (for the reports)
SAC_REASONS = {k: "wall time (--quick)" for k in ("hidden_sizes", "batch_size", "utd_ratio",
                                                  "min_updates_per_episode")}
#: The quick evaluation protocol (TrainConfig overrides), identical for every method: a
#: learning-curve point every 3 episodes on 3 fixed states, final evaluation on 5 states.
QUICK_TRAIN = dict(eval_every=3, curve_eval_episodes=3, eval_episodes=5, record_episodes=0)
#: Full protocol: TrainConfig's defaults (a curve point every episode on 10 validation states,
#: final evaluation on ``experiments.evaluate.EVAL_EPISODES`` states, the registry's).
FULL_TRAIN: dict[str, Any] = dict(record_episodes=0)

@dataclass(frozen=True)
class CompareConfig:
    """``dacph compare``: all methods on one task, equal budgets and seeds, IQM with 95 % CIs."""

    task: str = "pendulum"
    """Task name (``dacph list``)."""
    out: Path = Path("runs/compare")
    """Output folder (report.md, summary.json, results.csv, curves.csv, figures/, rollouts/,
    runs/ with one run directory per method and seed)."""
    quick: bool = False
    """Quick protocol: 3 seeds, 64x64 SAC networks and batch 64 (unless --sac sets them), and a
    lighter evaluation (a learning-curve point every 3 episodes on 3 states, final evaluation
    on 5 states). The budget (episodes) stays the paper's 45."""
    methods: tuple[str, ...] = ev.ALL_METHODS
    """Methods to compare: dac, e2e, residual (SAC), lhs, oracle and the tuned references pd,
    lqr (no learning). By default pd and lqr run on the tasks they are tuned for
    (``dacph references --table``); named here, a task without tuned gains is refused."""
    seeds: int | None = None
    """Number of seeds per method, first_seed..first_seed+N-1 (None: 10; 3 with --quick)."""
    first_seed: int = 0
    """The first seed (``dacph suite`` reports on seeds from 10: never used to tune a task)."""
    episodes: int | None = None
    """Training budget in episodes, the same for every method (None: the task's own budget,
    ``dacph list``; the pendulum's is the paper's 45)."""
    env: tuple[str, ...] = ()
    """Extra environment keywords KEY=VALUE for every method, e.g. ``fall=none`` or
    ``reward=port`` (see ``dacph list``)."""
    sac: SACConfig = field(default_factory=lambda: DEFAULT_SAC)
    """SAC hyperparameters for every learned method (default: SACConfig(); --quick makes the
    networks 64x64 and the batch 64 unless set here)."""
    eval_episodes: int | None = None
    """Final-evaluation states per run (None: the registry's 50, ``dacph list``; 5 with
    --quick)."""
    select: Literal["best", "last"] = "best"
    """The policy each learned run reports, the same for every method: ``best``, the one with
    the lowest cost on the learning curve's validation states (disjoint from the evaluation
    states); ``last``, the one at the end of the budget (``dacph train --select``)."""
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
    """Final-policy rollouts per method saved as .rrd (the first seed, the first evaluation
    states)."""
    bootstrap_reps: int = 2000
    """Bootstrap replications of the confidence intervals of the final metrics."""
    progress: bool = True
    """Show a progress bar over finished runs."""
    reuse_stale: bool = False
    """Reuse finished runs (and resume interrupted ones) in --out even when they were made by
    other code or under another task design (their provenance.json differs); by default such a
    run is refused with the difference named."""
    seed_batch: bool = True
    """Train the seeds of a learned method in lockstep in one process, in batches balanced over
    the workers (experiments/protocols/batch.py; the same runs to float rounding over the first
    episodes, parting later; on the quick compare 0.57x the time of training every seed alone,
    docs/performance.md). --no-seed-batch: every seed in a process of its own, the reference
    path."""

    def resolved_seeds(self) -> int:
        return self.seeds if self.seeds is not None else (3 if self.quick else 10)

    def seed_list(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.resolved_seeds()))

    def resolved_sac(self) -> SACConfig:
        """The SAC of every learned run: --quick's small SAC, else ``sac`` with the task's own
        settings (``dacph list``) on the fields it leaves at their defaults."""
        return quick_sac(self.sac) if self.quick else ev.task_sac(self.task, self.sac)

    def resolved_episodes(self) -> int:
        ev.check_task(self.task)
        return self.episodes if self.episodes is not None else ev.task_table()[self.task].episodes

    def resolved_methods(self) -> tuple[str, ...]:
        """The methods run: ``methods``, less the tuned references that have no committed gains
        for this task when ``methods`` is left at its default (every method)."""
        if tuple(self.methods) != ev.ALL_METHODS:
            return tuple(self.methods)
        from experiments.references import baselines_path  # noqa: PLC0415
        return tuple(m for m in self.methods
                     if m not in ev.REFERENCE_METHODS or baselines_path(self.task).exists())

    def train_configs(self) -> list[TrainConfig]:
        """One TrainConfig per (learned method, seed), learned methods first (they take
        longest), then one per baseline (lhs, oracle: deterministic, evaluated once for every
        seed, in ``runs/{task}__{method}``)."""
        check_fields(self, {"workers": 1, "record": 0, "bootstrap_reps": 20, "seeds": 1,
                            "first_seed": 0, "episodes": 1, "eval_episodes": 1})
        for m in self.methods:
            ev.check_method(m)
        ev.check_task(self.task)
        parse_env_kwargs(self.env)
        proto = dict(QUICK_TRAIN if self.quick else FULL_TRAIN)
        if self.eval_episodes is not None:
            proto["eval_episodes"] = self.eval_episodes
        proto["select"] = self.select
        if self.resolved_episodes() < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.resolved_seeds() < 1:
            raise ValueError(f"seeds must be >= 1, got {self.seeds}")
        if self.first_seed < 0:
            raise ValueError(f"first_seed must be >= 0, got {self.first_seed}")
        order = sorted(self.resolved_methods(), key=lambda m: m not in ev.LEARNED_METHODS)
        cfgs = [TrainConfig(task=self.task, method=m, seed=s, episodes=self.resolved_episodes(),
                            out=Path(self.out) / "runs", name=f"{self.task}__{m}__{s}",
                            env=tuple(self.env), sac=self.resolved_sac(),
                            task_sac=False, progress=False,  # resolved_sac has applied them
                            reuse_stale=self.reuse_stale, **proto)
                for m in order for s in self.seed_list() if m in ev.LEARNED_METHODS]
        cfgs += [TrainConfig(task=self.task, method=m, seed=self.first_seed,
                             episodes=self.resolved_episodes(), out=Path(self.out) / "runs",
                             name=f"{self.task}__{m}", env=tuple(self.env),
                             sac=self.resolved_sac(), task_sac=False, progress=False,
                             reuse_stale=self.reuse_stale, **proto)
                 for m in order if m in ev.FIXED_METHODS]
        for c in {c.method: c for c in cfgs}.values():  # bad keywords fail here, once a method
            c.validate()
        return cfgs


# ---------------------------------------------------------------------------- reading runs
def run_result(run: Path, cfg: TrainConfig) -> dict[str, Any]:
    """Final metrics (from eval.csv) and learning statistics (from metrics.csv) of one run."""
    # the run's own rows and its oracle reference's (an oracle run's are both labelled "oracle")
    mine, oracle = ev.split_eval_rows(cfg.method, read_csv(run / rd.EVAL))
    mean = lambda rows, k: float(np.mean([csv_float(r[k]) for r in rows]))  # noqa: E731
    cost, o_cost = mean(mine, "cost"), mean(oracle, "cost")
    rows = read_csv(run / rd.METRICS)
    curve = [(int(r["episode"]), csv_float(r["eval_cost_ratio"])) for r in rows
             if r.get("eval_cost_ratio") not in (None, "")]
    ls = ev.learning_stats(curve)
    reached = ls["episodes_to_threshold"]
    summ = rd.read_json(run / rd.SUMMARY) if (run / rd.SUMMARY).exists() else {}
    last = summ.get("last_policy", {})
    return {
        "method": cfg.method, "seed": cfg.seed, "run": str(run),
        "eval_cost": cost, "oracle_cost": o_cost, "cost_ratio": ev.cost_ratio(cost, o_cost),
        "rms_u_minus_oracle": mean(mine, "rms_u_minus_oracle"),
        "steady_state_error": mean(mine, "steady_state_error"),
        "falls": int(sum(r["hard_violation"] == "True" for r in mine)),
        "episodes_to_threshold": reached,
        # never reached: censored at budget + 1 so the IQM does not silently drop the run
        "episodes_to_threshold_censored": reached if reached is not None else cfg.episodes + 1,
        "relapses": ls["relapses"], "final_curve_ratio": ls["final_cost_ratio"],
        "curve_geomean_ratio": (math.nan if ls["curve_geomean_ratio"] is None
                                else ls["curve_geomean_ratio"]),
        "train_wall_s": csv_float(rows[-1].get("wall_time_s")) if rows else math.nan,
        "env_steps": int(rows[-1]["env_steps"]) if rows else 0,
        "train_falls": rd.training_falls(rows),
        # the reported policy's episode (select="best": chosen on the validation states) and
        # the last policy's cost ratio on the same evaluation states (nan: it is the reported one)
        "selected_episode": summ.get("selected_episode"),
        "last_cost_ratio": float(last.get("cost_ratio", math.nan)),
    }


def _curves(runs: list[tuple[TrainConfig, Path]], key: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """method -> (episodes, values [seeds, episodes]) of a metrics.csv column (nan when absent)."""
    out: dict[str, tuple[np.ndarray, list]] = {}
    for cfg, run in runs:
        rows = [r for r in read_csv(run / rd.METRICS) if r.get(key) not in (None, "")]
        eps = np.array([int(r["episode"]) for r in rows])
        vals = np.array([csv_float(r[key]) for r in rows])
        prev = out.setdefault(cfg.method, (eps, []))
        full = np.full(prev[0].size, np.nan)
        idx = {e: i for i, e in enumerate(prev[0])}
        for e, v in zip(eps, vals):
            if e in idx:
                full[idx[e]] = v
        prev[1].append(full)
    return {m: (e, np.array(v)) for m, (e, v) in out.items()}


def showcase_seeds(task: str, env_kwargs: dict[str, Any], n: int, *, among: int = 5) -> list[int]:
    """``n`` evaluation reset seeds, the one with the largest initial |q - q_d| among the first
    ``among`` first (a rollout that shows something), then the others in order."""
    env = ev.make_env(task, "dac", env_kwargs)
    pool = ev.eval_seeds(max(among, n))
    dist = [float(np.abs(env.reset(seed=s)[1]["e_q"]).max()) for s in pool[:among]]
    first = pool[int(np.argmax(dist))]
    return [first] + [s for s in pool if s != first][: n - 1]


# ---------------------------------------------------------------------------- the command
FINAL_METRICS = (
    ("eval_cost", "final eval cost (task cost)"),
    ("cost_ratio", "cost / oracle cost"),
    ("rms_u_minus_oracle", "RMS |u - u*| [N.m]"),
    ("steady_state_error", "steady-state error [rad]"),
    ("episodes_to_threshold_censored", "episodes to <= 1.1 x oracle"),
)


def final_metrics(env: dict[str, Any]) -> tuple[tuple[str, str], ...]:
    """FINAL_METRICS with the task's units (``env_description``'s): the cart-pole's input is a
    force in N and its state error mixes m and rad."""
    units = {"rms_u_minus_oracle": f"RMS |u - u*| [{env['input_unit']}]",
             "steady_state_error": f"steady-state error [{env['state_unit']}]"}
    return tuple((k, units.get(k, label)) for k, label in FINAL_METRICS)


def run_compare(cfg: CompareConfig) -> Path:
    """Train/evaluate every (method, seed) into ``cfg.out``; returns the path of ``report.md``."""
    init_worker()  # this process loads policies too: one torch thread, quiet TorchRL
    t0 = time.perf_counter()
    cfgs = cfg.train_configs()
    jobs = training_jobs(cfgs, seed_batch=cfg.seed_batch, backend=cfg.backend,
                         address=cfg.address, workers=cfg.workers)
    return launch("compare", cfg.out, cfgs,
                  provenance=provenance, backend=cfg.backend, address=cfg.address,
                  workers=cfg.workers, progress=cfg.progress, **jobs,
                  report=lambda done: report_compare(cfg, cfgs, done,
                                                     t_runs=time.perf_counter() - t0, t0=t0))


def seed_rows(cfg: CompareConfig, cfgs: list[TrainConfig], done: list[dict[str, Any]]
              ) -> tuple[list[tuple[TrainConfig, Path]], list[dict[str, Any]]]:
    """(config, run directory) and pool result per (method, seed) of the report: a learned
    run is its seed's; a baseline's one run stands for every seed (it is deterministic and
    learns nothing), under each seed's number."""
    runs, dones = [], []
    for c, d in zip(cfgs, done):
        if c.method in ev.FIXED_METHODS:
            for s in cfg.seed_list():
                runs.append((replace(c, seed=s), d["run"]))
                dones.append(d)
        else:
            runs.append((c, d["run"]))
            dones.append(d)
    return runs, dones


def report_compare(cfg: CompareConfig, cfgs: list[TrainConfig], done: list[dict[str, Any]], *,
                   t_runs: float, t0: float) -> Path:
    """The compare report of finished runs (``run_all``'s results for ``cfgs``) into
    ``cfg.out``: statistics, figures, recordings, summary.json and report.md."""
    out = Path(cfg.out)
    for sub in ("runs", rd.FIGURES, rd.ROLLOUTS):
        (out / sub).mkdir(parents=True, exist_ok=True)
    runs, per_seed = seed_rows(cfg, cfgs, done)
    results = [run_result(run, c) | {"reused": d["reused"], "wall_s": d["wall_s"]}
               for (c, run), d in zip(runs, per_seed)]
    methods = list(dict.fromkeys(c.method for c in cfgs))

    # --- statistics across seeds
    table: dict[str, dict[str, stats.Estimate]] = {}
    for key, _ in FINAL_METRICS:
        scores = {m: np.array([r[key] for r in results if r["method"] == m], float) for m in methods}
        table[key] = stats.interval_estimates(scores, reps=cfg.bootstrap_reps)
    reached = {m: sum(r["episodes_to_threshold"] is not None for r in results if r["method"] == m)
               for m in methods}

    curves_cost = _curves(runs, "eval_cost")
    curves_ret = _curves(runs, "return")
    band = lambda c: {m: (e, *stats.curve_band(v, reps=300)) for m, (e, v) in c.items()}  # noqa: E731
    band_cost = band({m: c for m, c in curves_cost.items() if m in ev.LEARNED_METHODS})
    band_ret = band({m: c for m, c in curves_ret.items() if c[0].size})  # baselines: none
    ref = {m: float(np.nanmean(curves_cost[m][1]))
           for m in ev.BASELINE_METHODS + ev.REFERENCE_METHODS if m in curves_cost}

    # --- final-policy rollouts of every method (first seed) from the same evaluation states: the
    # one farthest from the target among the first five first (the figure shows it), then others
    from experiments.recording import save_comparison, save_rollout  # noqa: PLC0415

    env_kw = cfgs[0].env_kwargs()
    env_desc = env_description(env_kw, cfg.task)
    show = showcase_seeds(cfg.task, env_kw, max(cfg.record, 1))
    traces, rrd, side_by_side = {}, [], {}
    for m in methods:
        c, run = next((c, r) for c, r in runs if c.method == m)
        policy, _ = load_run_policy(run)
        env = ev.make_env(cfg.task, m, env_kw)
        rolls = ev.evaluate(env, policy, show, keep_traces=len(show))
        r0 = rolls[0]
        side_by_side[m] = {"qpos": r0.qpos, "times": r0.times, "infos": r0.infos,
                           "reset_info": r0.reset_info}
        if env.unwrapped.n == 1:
            traces[m] = plots.Trace.from_rollout(rolls[0])
        for i, r in enumerate(rolls[: cfg.record]):
            rrd.append(save_rollout(out / rd.ROLLOUTS / f"{m}_seed{c.seed}_eval{i:02d}_seed{r.seed}.rrd",
                                    env.unwrapped.mj_model, qpos=r.qpos, times=r.times,
                                    infos=r.infos, episode=i, reset_info=r.reset_info))
    # every method's final policy (first seed) from the same initial state, side by side in one file
    rrd.insert(0, save_comparison(out / rd.ROLLOUTS / f"comparison_{cfg.task}_seed{show[0]}.rrd",
                                  env.unwrapped.mj_model, side_by_side,
                                  recording_name=f"{cfg.task}: every method from state {show[0]}"))

    # --- figures
    fdir, n_seeds = out / rd.FIGURES, cfg.resolved_seeds()
    figs = [
        plots.learning_curves_figure(band_cost, fdir / "learning_curves_eval_cost.png",
                                     ylabel="evaluation cost (the task's, fixed states)",
                                     title=f"{cfg.task}: learning curves", hlines=ref,
                                     n_seeds=n_seeds),
        plots.learning_curves_figure(band_ret, fdir / "learning_curves_train_return.png",
                                     ylabel="training episode return", log=False,
                                     title=f"{cfg.task}: training return", n_seeds=n_seeds),
        plots.interval_figure(table, final_metrics(env_desc),
                              fdir / "final_metrics_iqm.png",
                              log={"eval_cost", "cost_ratio"},
                              title=f"{cfg.task}: final policies, IQM and 95 % bootstrap CI over "
                                    f"{n_seeds} seeds"),
    ]
    if traces:
        figs.append(plots.methods_rollout_figure(
            traces, fdir / "final_rollouts.png",
            title=f"{cfg.task}: final policies (seed {cfg.first_seed}), evaluation state {show[0]} "
                  f"($q_0$ = {next(iter(traces.values())).q[0]:+.3f} rad)"))

    # --- files
    curve_rows = []
    for m, (e, v) in curves_cost.items():
        for s, row in enumerate(v):
            for ep, val in zip(e, row):
                curve_rows.append({"method": m, "seed": cfg.seed_list()[s], "episode": int(ep),
                                   "eval_cost": val})
    write_csv(out / "curves.csv", curve_rows)
    write_csv(out / "results.csv", results)
    wall = time.perf_counter() - t0
    summary = {
        "task": cfg.task, "methods": methods, "seeds": n_seeds, "seed_list": cfg.seed_list(),
        "episodes": cfg.resolved_episodes(),
        "quick": cfg.quick, "sac": cfg.resolved_sac().to_dict(),
        "protocol": {k: getattr(cfgs[0], k) for k in ("eval_every", "curve_eval_episodes",
                                                       "eval_episodes", "select")},
        "env": env_desc, "bootstrap": stats.bootstrap_backend(),
        "iqm": {k: {m: vars(e) for m, e in t.items()} for k, t in table.items()},
        "reached_threshold": reached,
        "runs_reused": int(sum(d["reused"] for d in done)), "runs": len(cfgs),
        # each run once (a baseline's stands for every seed)
        "run_wall_s_sum": float(np.nansum([r["train_wall_s"] for r in results if r["method"]
                                           in ev.LEARNED_METHODS or r["seed"] == cfg.first_seed])),
        "seed_batches": cfg.seed_batch,
        "workers": worker_count(cfg.workers, len(cfgs)),
        "backend": cfg.backend, "address": cfg.address,
        "ran_on": backend_description(cfg.backend, cfg.address, cfg.workers, len(cfgs)),
        "wall_time_s": {"runs": t_runs, "total": wall},
        "files": {"figures": [str(p) for p in figs], "rollouts": [str(p) for p in rrd]},
    }
    write_json(out / "summary.json", jsonable(summary))
    report = out / rd.REPORT
    atomic_write_text(report, _report(cfg, summary, table, results, figs))
    return report


# ---------------------------------------------------------------------------- report
def _report(cfg: CompareConfig, s: dict, table, results, figs) -> str:
    env = s["env"]
    learned = [m for m in s["methods"] if m in ev.LEARNED_METHODS]
    L = [f"# dacph compare: {cfg.task}", ""]
    L += ["## Protocol", "",
          f"- Methods: {', '.join(s['methods'])}; {s['seeds']} seeds ({s['seed_list'][0]}.."
          f"{s['seed_list'][-1]}) each, "
          f"{s['episodes']} training episodes each, the same training initial states per seed and "
          f"the same fixed evaluation states for every method.",
          f"- Task design ({cfg.task}): {env['design']}; keywords {env['task_kwargs'] or 'none'}"
          + "".join(f"; method `{m}`'s own: {kw}" for m, kw in env["task_methods"].items()
                    if m in s["methods"]) + ".",
          "- Training: " + ("each seed in a process of its own" if not cfg.seed_batch else
                            "the seeds of each learned method in lockstep, as seed batches (the "
                            "runs each seed makes alone, to float rounding)")
          + "; lhs and oracle are deterministic and learn nothing: one run each, evaluated "
          "once, stands for every seed.",
          f"- Evaluation cost (the task's own, the same for every method whatever its training "
          f"reward): sum over steps of W_q |e_q|^2 + W_p |e_p|^2 + W_u |u|^2 + W_c f(q), W = "
          f"{env['cost_weights']}, plus the boundary cost for every step after a fall.",
          f"- Training reward: `{env['reward']}` (weights w_q, w_p, w_u, w_constraint = {env['weights']}"
          + (f", 0.1 at a state cost of {env['tolerance_margin']:.4g} per step" if env["reward"].startswith("tolerance") else "")
          + f"), soft limits {env['soft_text']}.",
          f"- Fall handling: {fall_text(env, otherwise='episodes never end early.')}",
          f"- Plant: viscous {env['viscous']}, Coulomb {env['coulomb']}, Ts {env['control_period']} s, "
          f"episodes of {env['episode_seconds']} s, input range {fmt_range(env['u_low'], env['u_high'])}; "
          f"extra env keywords {env['kwargs'] or 'none'}.",
          f"- SAC (identical for {', '.join(learned) or 'no learned method'}): {s['sac']}."]
    # the reasons: --quick's for its changes, the task's own for its settings; a user's own
    # setting has none to state
    L += sac_changes(s["sac"], SAC_REASONS if cfg.quick else {
        k: "the task's own setting, `dacph list`" for k in ev.task_table()[cfg.task].sac})
    if cfg.quick:
        t = TrainConfig()
        L.append(f"- **Quick protocol**, identical for every method: a learning-curve point "
                 f"{every(s['protocol']['eval_every'])} on {s['protocol']['curve_eval_episodes']} "
                 f"states instead of {every(t.eval_every)} on {t.curve_eval_episodes}, final "
                 f"evaluation on {s['protocol']['eval_episodes']} states instead of "
                 f"{t.eval_episodes}, {s['seeds']} seeds: a smoke-level comparison, not the "
                 "benchmark's.")
    L += [f"- Evaluation: deterministic policy; learning-curve points "
          f"{every(s['protocol']['eval_every'])} on {s['protocol']['curve_eval_episodes']} fixed "
          f"validation states, final evaluation on {s['protocol']['eval_episodes']} other fixed "
          f"states (the test states).",
          ("- Reported policy, the same rule for every learned method: the learning-curve point "
           "with the lowest cost on the validation states (`select=best`); the last policy's "
           "cost ratio is in the Runs table beside it." if s['protocol'].get("select") == "best"
           else "- Reported policy: the last one of each run (`select=last`)."),
          f"- Statistics: interquartile mean (rliable `aggregate_iqm`) over seeds with 95 % "
          f"bootstrap CIs; bootstrap: {s['bootstrap']}.", ""]

    L += ["## Final policies: IQM [95 % CI] over seeds", "",
          md_row(["method", *(lbl for _, lbl in final_metrics(env)), "reached 1.1 x oracle"]),
          "|---" * (len(FINAL_METRICS) + 2) + "|"]
    for m in s["methods"]:
        cells = [table[k][m].fmt(".3g") for k, _ in FINAL_METRICS]
        L.append(md_row([m, *cells, f"{s['reached_threshold'][m]}/{s['seeds']}"]))
    L += ["", f"Episodes to <= 1.1 x oracle: first learning-curve point ("
              f"{every(s['protocol']['eval_every'])}) whose cost is within 10 % of the oracle's "
              f"on the same states; a run that never got there counts as {s['episodes'] + 1} "
              "(budget + 1).", ""]

    L += ["## Reading the numbers", "",
          "- The oracle u* = B^+(Pi_c - tau_f) knows the plant's true friction and follows the "
          "LHS design exactly. It is **not** optimal for the task's cost: it pays input effort "
          "the cost penalizes and regulates at the design's pace, so a learned policy can have a "
          "lower cost (cost ratio < 1). The oracle is a reference, not a lower bound"
          + (" (it is the optimum of the port reward these policies trained on, not of the "
             "cost they are scored on)" if env["reward"] in ("port", "both") else "")
          + "; RMS |u - u*| is the direct measure of how well the RHS map was learned.",
          "- `lhs` is u = B^+ Pi_c with friction ignored: the gap between it and the oracle is what "
          "there is for learning to recover.", ""]
    lm = [m for m in learned if np.isfinite(table["eval_cost"][m].point)]
    if lm:
        b = min(lm, key=lambda m: table["eval_cost"][m].point)
        overl = [m for m in lm if m != b and table["eval_cost"][m].lo <= table["eval_cost"][b].hi]
        L.append(f"- Lowest final cost among learned methods: `{b}` "
                 f"({table['eval_cost'][b].fmt('.3g')})" + (
                     f"; its CI overlaps {', '.join(f'`{m}`' for m in overl)}: no separation at "
                     f"{s['seeds']} seeds." if overl else "; its CI overlaps no other learned method."))
        near = min(lm, key=lambda m: table["rms_u_minus_oracle"][m].point)
        L.append(f"- Closest to u* among learned methods (RMS |u - u*|): `{near}` "
                 f"({table['rms_u_minus_oracle'][near].fmt('.3g')} {env['input_unit']}).")
    L.append("")

    L += ["## Runs", "", "| method | seed | eval cost | cost ratio | RMS u-u* | steady-state err | "
          "eval falls | episodes to 1.1x | policy of episode | last policy's ratio | "
          "train env steps | run wall [s] | reused |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        L.append(f"| {r['method']} | {r['seed']} | {r['eval_cost']:.3f} | {r['cost_ratio']:.3f} | "
                 f"{r['rms_u_minus_oracle']:.4f} | {r['steady_state_error']:.5f} | {r['falls']} | "
                 f"{r['episodes_to_threshold'] if r['episodes_to_threshold'] is not None else 'never'} | "
                 f"{_dash(r.get('selected_episode'))} | {_dash(r.get('last_cost_ratio'), '.3f')} | "
                 f"{r['env_steps']} | {r['train_wall_s']:.0f} | {'yes' if r['reused'] else 'no'} |")
    L += ["", "## Files", ""] + [f"- `{Path(p).relative_to(cfg.out)}`" for p in figs] + [
          "- `summary.json` (IQM table, protocol), `results.csv` (one row per run), `curves.csv` "
          "(learning curves), `runs/*/` (each run's config, metrics, eval, checkpoints)",
          f"- `rollouts/comparison_*.rrd`: every method's final policy (seed {cfg.first_seed}) "
          "from the same initial state, side by side; `rollouts/*.rrd`: one per method "
          "(`dacph view FILE`)", "",
          f"Wall time: {s['wall_time_s']['total']:.0f} s in all ({s['wall_time_s']['runs']:.0f} s "
          f"of runs on {s['ran_on']}; {s['runs_reused']} of {s['runs']} runs "
          f"finished before this command started and reused). Run wall = the training loop's "
          f"own wall time (metrics.csv), {s['run_wall_s_sum']:.0f} s summed over runs.", ""]
    return "\n".join(L)


def _dash(v: Any, spec: str = "") -> str:
    """``v`` formatted, or '-' for None / nan (a baseline has no selected episode)."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def main() -> None:
    """``python -m experiments.protocols.compare [--quick] --task pendulum --out DIR`` (also
    ``dacph compare``)."""
    import tyro  # noqa: PLC0415

    print(run_compare(tyro.cli(CompareConfig)))


if __name__ == "__main__":
    main()
