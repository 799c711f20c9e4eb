"""``dacph hypotheses``: the paper's claims, one experiment each, with a verdict either way.

Every experiment trains DAC (or DAC and E2E) under two or more settings on the same seeds,
budget and SAC, scores every run on the task's own evaluation cost, and states a verdict from
rliable's probability of improvement P(A better than B) with its 95 % stratified-bootstrap CI:

- **supported** when the CI lies above 0.5, **rejected** when it lies below 0.5 (the data say
  the opposite), **inconclusive** when it spans 0.5.

The experiments (``--experiments``):

- ``h1``: DAC needs fewer training episodes than E2E to come within 1.1x the oracle's cost, on
  every task of ``--tasks`` (a run that never gets there counts budget + 1).
- ``reward`` (paper finding 2): the port error in the reward speeds up learning: DAC trained on
  reward ``port`` and ``both`` against ``state`` (episodes to 1.1x the oracle), pendulum.
- ``integrator`` (finding 6): with the port reward, the LHS integrator treats e_Pi as a
  disturbance: DAC with the integrator on during training against off (steady-state error).
- ``gamma`` (finding 1): the discount should match the design's time scale: DAC at gamma 0.9,
  0.95, 0.98 and 0.99 under the paper's gains and its fast ones (-2, -5) (cost / oracle); the
  claim predicts that the best gamma moves with the design.
- ``observer`` (H2 Case III): DAC when only q is measured (``observe=q``: the momentum observer
  of ``dacph.observer`` feeds the LHS, the policy and the oracle) against the full state, on
  the pendulum and pendulum-hard, scored on the task's evaluation cost from the same states
  (not the ratio: each arm's oracle sees its own measurements). The claim tested is a loss:
  "the full state beats q only"; inconclusive means no loss was detected at this many seeds.
- ``excitation`` (H4): persistent excitation during training (``excitation``: a multisine of
  +-1.5 N.m over 0.1-2 Hz added to the input, training episodes only) against none, and the
  R^PE reward term on top of it (``pe_weight=0.01``: about 7 % of a step's bounded reward),
  on pendulum-hard, where learning the RHS matters: RMS |u - u*| (the RHS map learned) and
  episodes to 1.1x the oracle.
- ``adaptive`` (H2 Case II): the pendulum's plant 1.5x heavier than the model
  (``mass_scale=1.5``; the fixed LHS then falls from most states): DAC on the fixed LHS
  against DAC on the adaptive LHS (``adaptive=true``: the model's body scale follows the
  Lyapunov estimate), scored on the task's evaluation cost (the oracle keeps the nominal
  model, so the ratio is not a measure here).
- ``schedule`` (the paper's time-varying K_k, the paper's pi_K): DAC picking, every period, the
  paper's design (-0.5, -1.5) or its fast one (-2, -5) (``gain_schedule``, a 0.1 charge per
  switch) against DAC on the paper's design fixed, on the pendulum (evaluation cost).
- ``shield`` (H3): DAC trained and evaluated with the CBF shield (``shield=cbf`` at the
  pendulum's soft limit, 1 rad) against DAC without it, on the pendulum: the claim tested is
  a cost of shielding, "without the shield DAC costs less"; the shielded arm's hard
  violations are in its runs' eval.csv.
- ``designs`` (H5): DAC trained over randomized LHS designs (``randomize`` of
  ``DESIGN_DRAWS``: the design made s times as fast, s log-uniform in [0.4, 2.5], and the
  integrator on in half the episodes) against DAC trained on the task's one design, both under
  the port reward, on pendulum-hard and arm2-hard (``--design-tasks``): retuning fidelity (RMS
  over time of q - q_oracle, the oracle the closed loop of the design in use, as ``dacph
  generalize`` measures it) averaged over the designs neither arm trained on exactly, the
  generalize grid's retuned ones (2x faster, 2x slower, the integrator switched), on the
  task's evaluation states. Each run's evaluations are kept in ``OUT/evals/``.

Seeds start at 10 (the suite's fresh seeds: 0-4 tuned the defaults). Runs go to ``OUT/runs``
(one run directory per distinct setting and seed, shared between experiments and reused when
the command runs again); ``--runs-from DIR`` uses, instead, the finished runs of a suite or
compare folder that have exactly a planned run's configuration (a suite on the same seeds
holds every H1 run). The runs start as every protocol's do (:func:`experiments.launch.launch`),
on this machine's processes or, with ``--backend ray [--address HOST:PORT]``, on Ray. Writes
``report.md``, ``summary.json``, ``results.csv`` and ``figures/hypotheses.png``.
"""
from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from agents import SACConfig
from dacph import PAPER_GAINS, PAPER_GAINS_FAST
from experiments import evaluate as ev
from experiments import plots
from experiments import rundirs as rd
from experiments import stats
from experiments.checks import check_fields
from experiments.files import atomic_write_text, write_csv, write_json
from experiments.launch import launch
from experiments.protocols import compare as cmp
from experiments.protocols.batch import training_jobs
from experiments.protocols.train import TrainConfig, provenance
from experiments.provenance import same_runs
from experiments.report import every, jsonable, md_row
from experiments.workers import init_worker

EXPERIMENTS = ("h1", "reward", "integrator", "gamma", "observer", "excitation", "adaptive",
               "schedule", "shield", "designs")
#: the excitation experiment's delta_u (pendulum-hard's input range is +-15 N.m)
EXCITATION = 'excitation={"amplitude": 1.5, "band": [0.1, 2.0]}'
#: the observer experiment's tasks
OBSERVER_TASKS = ("pendulum", "pendulum-hard")
GAMMAS = (0.9, 0.95, 0.98, 0.99)
QUICK_SEEDS, FULL_SEEDS = 3, 5
#: H5's tasks (``--design-tasks``) and its randomized arm's draws per training episode: the
#: design's speed factor (log-uniform; the unseen designs' 0.5 and 2 lie inside) and the
#: probability of the integrator on
DESIGN_TASKS = ("pendulum-hard", "arm2-hard")
DESIGN_DRAWS = {"gain_speed": [0.4, 2.5], "integrator": 0.5}
RANDOMIZE_DESIGNS = "randomize=" + json.dumps(DESIGN_DRAWS)
#: --quick: H1 on these tasks (every registered task otherwise)
QUICK_H1_TASKS = ("pendulum", "pendulum-hard", "cartpole-hard")


@dataclass(frozen=True)
class Arm:
    """One setting of an experiment: a label, the task, the method, extra env keywords and
    SAC changes."""

    label: str
    task: str
    method: str = "dac"
    env: tuple[str, ...] = ()
    sac: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class Comparison:
    """Claim: ``better`` beats ``worse`` on ``metric`` (``lower``: lower is better), per task."""

    claim: str
    better: str
    worse: str
    metric: str
    lower: bool = True


#: H1's two measures of learning speed, DAC against E2E on each task (lower is better)
H1_METRICS = {
    "episodes_to_threshold_censored": "DAC reaches 1.1x the oracle in fewer episodes than E2E",
    "curve_geomean_ratio": "DAC's learning curve lies lower than E2E's (geometric mean of "
                           "validation cost / oracle over the curve)"}


def _design(experiment: str, tasks: tuple[str, ...], design_tasks: tuple[str, ...] = DESIGN_TASKS
            ) -> tuple[list[Arm], list[Comparison]]:
    """The arms and comparisons of one experiment (``tasks``: H1's; ``design_tasks``: H5's)."""
    if experiment == "h1":
        arms = [Arm(f"{m}@{t}", t, m) for t in tasks for m in ("dac", "e2e")]
        # episodes to 1.1x is censored at budget + 1 where neither gets there; the curve's
        # geometric mean cost / oracle orders any two curves, whether or not they reach it
        return arms, [Comparison(claim, f"dac@{t}", f"e2e@{t}", metric)
                      for metric, claim in H1_METRICS.items() for t in tasks]
    if experiment == "reward":
        arms = [Arm(f"reward={r}", "pendulum", env=() if r == "state" else (f"reward={r}",))
                for r in ("state", "port", "both")]
        return arms, [Comparison(f"the {r} reward learns in fewer episodes than the state reward",
                                 f"reward={r}", "reward=state", "episodes_to_threshold_censored")
                      for r in ("port", "both")]
    if experiment == "integrator":
        arms = [Arm("port, integrator off", "pendulum", env=("reward=port",)),
                Arm("port, integrator on", "pendulum", env=("reward=port", "integrator=true"))]
        return arms, [Comparison("with the port reward, training with the integrator leaves a "
                                 "smaller steady-state error", "port, integrator on",
                                 "port, integrator off", "steady_state_error")]
    if experiment == "gamma":
        arms = []
        for name, gains in (("paper", PAPER_GAINS), ("fast", PAPER_GAINS_FAST)):
            env = () if name == "paper" else (f"gains=[{gains[0]:g},{gains[1]:g}]",)
            arms += [Arm(f"gamma={g:g}, {name} gains", "pendulum", env=env,
                         sac=(("gamma", g),)) for g in GAMMAS]
        return arms, []  # the verdict compares the best gamma of each design (_gamma_verdict)
    if experiment == "observer":
        arms = [a for t in OBSERVER_TASKS for a in (Arm(f"full state@{t}", t),
                                                    Arm(f"q only@{t}", t, env=("observe=q",)))]
        return arms, [Comparison("measuring q only (the momentum observer) costs DAC more than "
                                 "the full state", f"full state@{t}", f"q only@{t}", "eval_cost")
                      for t in OBSERVER_TASKS]
    if experiment == "excitation":
        t = "pendulum-hard"
        arms = [Arm("no excitation", t), Arm("excitation", t, env=(EXCITATION,)),
                Arm("excitation + R^PE", t, env=(EXCITATION, "pe_weight=0.01"))]
        return arms, [
            Comparison("excitation during training lowers RMS |u - u*|", "excitation",
                       "no excitation", "rms_u_minus_oracle"),
            Comparison("excitation during training reaches 1.1x the oracle in fewer episodes",
                       "excitation", "no excitation", "episodes_to_threshold_censored"),
            Comparison("R^PE on top of the excitation lowers RMS |u - u*|", "excitation + R^PE",
                       "excitation", "rms_u_minus_oracle")]
    if experiment == "adaptive":
        arms = [Arm("fixed LHS, mass x1.5", "pendulum", env=("mass_scale=1.5",)),
                Arm("adaptive LHS, mass x1.5", "pendulum", env=("mass_scale=1.5", "adaptive=true"))]
        return arms, [Comparison("under a +50 % mass error the adaptive LHS lowers DAC's cost",
                                 "adaptive LHS, mass x1.5", "fixed LHS, mass x1.5", "eval_cost")]
    if experiment == "schedule":
        designs = f"gain_schedule=[[{PAPER_GAINS[0]:g},{PAPER_GAINS[1]:g}],"
        designs += f"[{PAPER_GAINS_FAST[0]:g},{PAPER_GAINS_FAST[1]:g}]]"
        arms = [Arm("fixed gains", "pendulum"), Arm("scheduled gains", "pendulum", env=(designs,))]
        return arms, [Comparison("picking the gains each period (pi_K) lowers DAC's cost",
                                 "scheduled gains", "fixed gains", "eval_cost")]
    if experiment == "shield":
        arms = [Arm("no shield", "pendulum"), Arm("trained with the shield", "pendulum",
                                                   env=("shield=cbf",))]
        return arms, [Comparison("training and running with the CBF shield costs DAC more",
                                 "no shield", "trained with the shield", "eval_cost")]
    if experiment == "designs":
        arms = [a for t in design_tasks for a in (
            Arm(f"one design@{t}", t, env=("reward=port",)),
            Arm(f"randomized designs@{t}", t, env=("reward=port", RANDOMIZE_DESIGNS)))]
        return arms, [Comparison("DAC trained over randomized LHS designs follows unseen designs "
                                 "more closely (retuning fidelity) than DAC trained on one design",
                                 f"randomized designs@{t}", f"one design@{t}", "retuning_fidelity")
                      for t in design_tasks]
    raise ValueError(f"unknown experiment {experiment!r}; accepted: {', '.join(EXPERIMENTS)}")


def _tag(arm: Arm, sac: SACConfig) -> str:
    """A run-name part for the arm's settings (plain characters only); a SAC setting equal to
    ``sac``'s is left out, so the same run is shared (gamma 0.99 is the default's)."""
    items = [e.replace("=", "-").replace("[", "").replace("]", "").replace(",", "_")
             for e in arm.env] + [f"{k}-{v:g}" for k, v in arm.sac if getattr(sac, k) != v]
    tag = "_".join(items) or "default"
    return re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9._+-]", "_", tag)).strip("_")


@dataclass(frozen=True)
class HypothesesConfig:
    """``dacph hypotheses``: the paper's claims H1 and findings 1, 2, 6, each with a verdict."""

    out: Path = Path("runs/hypotheses")
    """Output folder: report.md, summary.json, results.csv, figures/, runs/."""
    quick: bool = False
    """Quick protocol: 3 seeds, compare --quick's 64x64 SAC and lighter evaluation, and H1 on
    pendulum, pendulum-hard and cartpole-hard only (a smoke-level verdict)."""
    experiments: tuple[str, ...] = EXPERIMENTS
    """Which experiments: h1, reward, integrator, gamma, observer, excitation, adaptive,
    schedule, shield, designs."""
    tasks: tuple[str, ...] = ()
    """H1's tasks (default: every registered task; with --quick pendulum, pendulum-hard,
    cartpole-hard)."""
    design_tasks: tuple[str, ...] = DESIGN_TASKS
    """H5's (designs') tasks: pendulum-hard and arm2-hard."""
    seeds: int | None = None
    """Seeds per setting, first_seed.. (None: 5; 3 with --quick)."""
    first_seed: int = 10
    """The first seed (10: none of them tuned a task or the SAC defaults)."""
    episodes: int | None = None
    """Training budget of every run (None: each task's own)."""
    sac: SACConfig = field(default_factory=lambda: cmp.DEFAULT_SAC)
    """SAC of every run (--quick makes it compare --quick's); gamma's experiment varies gamma."""
    workers: int | None = None
    """Parallel runs on this machine: worker processes, or the CPUs of a local Ray (None:
    os.cpu_count())."""
    backend: Literal["process", "ray"] = "process"
    """Where the runs go: ``process``, a process pool on this machine; ``ray``, one Ray task
    per run (a local Ray, or the cluster at --address; the ray extra)."""
    address: str | None = None
    """With --backend ray: HOST:PORT of a running Ray cluster's head (``ray start --head``)
    to run on; --out (and --runs-from) must be on a filesystem every node sees (README)."""
    bootstrap_reps: int = 2000
    """Bootstrap replications of the confidence intervals."""
    progress: bool = True
    """Show a progress bar over finished runs."""
    reuse_stale: bool = False
    """Reuse finished runs in --out even when other code or another task design made them
    (their provenance.json differs); by default such a run is refused with the difference."""
    seed_batch: bool = True
    """Train the seeds of one arm in lockstep as seed batches (``dacph compare``'s default);
    --no-seed-batch: every seed in a process of its own, the reference path."""
    runs_from: tuple[Path, ...] = ()
    """Folders (a suite's, a compare's, another hypotheses') whose finished runs are used, in
    place of training, wherever one has exactly a planned run's configuration (task, method,
    seed, budget, environment, SAC, protocol): a suite on the same seeds already holds H1's DAC
    and E2E runs and the default DAC run the other experiments compare against. Their
    provenance is checked as --out's runs are (--reuse-stale accepts other code's)."""

    def resolved_tasks(self) -> tuple[str, ...]:
        tasks = self.tasks or (QUICK_H1_TASKS if self.quick else tuple(ev.task_table()))
        for t in tasks:
            ev.check_task(t)
        return tuple(tasks)

    def seed_list(self) -> list[int]:
        n = self.seeds if self.seeds is not None else (QUICK_SEEDS if self.quick else FULL_SEEDS)
        if n < 2:
            raise ValueError(f"--seeds must be >= 2 (a verdict needs a spread), got {n}")
        if self.first_seed < 0:
            raise ValueError(f"--first-seed must be >= 0, got {self.first_seed}")
        return list(range(self.first_seed, self.first_seed + n))

    def plan(self) -> tuple[dict[str, tuple[list[Arm], list[Comparison]]], list[TrainConfig],
                            dict[tuple[str, int], str]]:
        """(experiment -> design, the distinct TrainConfigs, (arm label, seed) -> run name)."""
        bad = [e for e in self.experiments if e not in EXPERIMENTS]
        if bad or not self.experiments:
            raise ValueError(f"unknown experiment(s) {bad or '(none given)'}; accepted: "
                             f"{', '.join(EXPERIMENTS)}")
        if self.episodes is not None and self.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {self.episodes}")
        tasks = self.resolved_tasks() if "h1" in self.experiments else ()
        if "designs" in self.experiments:
            if not self.design_tasks:
                raise ValueError("--design-tasks needs at least one task")
            for t in self.design_tasks:
                ev.check_task(t)
        sac0 = cmp.quick_sac(self.sac) if self.quick else self.sac
        proto = dict(cmp.QUICK_TRAIN if self.quick else cmp.FULL_TRAIN)
        designs = {e: _design(e, tasks, tuple(self.design_tasks)) for e in self.experiments}
        cfgs: dict[str, TrainConfig] = {}
        names: dict[tuple[str, int], str] = {}
        for arms, _ in designs.values():
            for arm in arms:
                for s in self.seed_list():
                    name = f"{arm.task}__{arm.method}__{_tag(arm, sac0)}__{s}"
                    names[(arm.label, s)] = name
                    if name not in cfgs:
                        episodes = self.episodes or ev.task_table()[arm.task].episodes
                        cfgs[name] = TrainConfig(
                            task=arm.task, method=arm.method, seed=s, episodes=episodes,
                            out=Path(self.out) / "runs", name=name, env=arm.env,
                            sac=replace(sac0, **dict(arm.sac)), task_sac=not self.quick,
                            progress=False,
                            reuse_stale=self.reuse_stale, **proto)
        checked = set()
        for c in cfgs.values():  # bad settings fail here, before anything runs
            key = (c.task, c.method, c.env, c.sac.gamma)
            if key not in checked:
                c.validate()
                checked.add(key)
        return designs, list(cfgs.values()), names


# ---------------------------------------------------------------------------- the command
def run_hypotheses(cfg: HypothesesConfig) -> Path:
    init_worker()
    t0 = time.perf_counter()
    check_fields(cfg, {"workers": 1, "bootstrap_reps": 20, "seeds": 1, "first_seed": 0,
                       "episodes": 1})
    designs, cfgs, names = cfg.plan()
    for folder in cfg.runs_from:
        if not Path(folder).is_dir():
            raise FileNotFoundError(f"--runs-from {folder}: no such folder")
    found = same_runs(cfgs, cfg.runs_from)
    # a run found elsewhere is read (and its provenance checked) where it is
    actual = [replace(c, out=found[c.name].parent, name=found[c.name].name)
              if c.name in found else c for c in cfgs]
    jobs = training_jobs(actual, seed_batch=cfg.seed_batch, backend=cfg.backend,
                         address=cfg.address, workers=cfg.workers)
    return launch("hypotheses", cfg.out, actual,
                  provenance=provenance, backend=cfg.backend, address=cfg.address,
                  workers=cfg.workers, progress=cfg.progress, **jobs,
                  report=lambda done: _report(
                      cfg, designs, cfgs, names, found, done, t0))


def _report(cfg: HypothesesConfig, designs, cfgs, names, found, done, t0: float) -> Path:
    """The verdicts, figure, results and report of the runs ``done`` (the pool's results, in
    the order of ``cfgs``; a run found elsewhere read where it is) into ``cfg.out``."""
    t_runs = time.perf_counter() - t0
    # the run's own folder and name aside, a run found elsewhere has its planned config
    by_name = {c.name: cmp.run_result(d["run"], c) for c, d in zip(cfgs, done)}
    out = Path(cfg.out)
    unseen = {}
    if "designs" in designs:  # H5's metric: each run evaluated at the unseen designs
        unseen = _design_fidelity(cfg, designs["designs"][0], names, by_name,
                                  {c.name: c for c in cfgs}, out)
    (out / rd.FIGURES).mkdir(parents=True, exist_ok=True)
    seeds = cfg.seed_list()
    sections, rows, panels = {}, [], {}
    for exp, (arms, comps) in designs.items():
        res = {a.label: [by_name[names[(a.label, s)]] for s in seeds] for a in arms}
        for a in arms:
            rows += [{"experiment": exp, "arm": a.label, "task": a.task, "method": a.method,
                      **{k: r[k] for k in ("seed", "eval_cost", "oracle_cost", "cost_ratio",
                                           "rms_u_minus_oracle", "steady_state_error",
                                           "episodes_to_threshold_censored",
                                           "curve_geomean_ratio", "falls", "run")},
                      **{k: v for k, v in r.items()
                         if k == "retuning_fidelity" or k.startswith("fidelity_")}}
                     for r in res[a.label]]
        metric_keys = sorted({c.metric for c in comps} | {"cost_ratio"})
        iqm = {k: stats.interval_estimates({a.label: np.array([r[k] for r in res[a.label]], float)
                                            for a in arms}, reps=cfg.bootstrap_reps)
               for k in metric_keys}
        verdicts = []
        for c in comps:
            sign = -1.0 if c.lower else 1.0
            p = stats.probability_of_improvement(
                sign * np.array([r[c.metric] for r in res[c.better]], float),
                sign * np.array([r[c.metric] for r in res[c.worse]], float),
                reps=cfg.bootstrap_reps)
            verdicts.append({"claim": c.claim, "better": c.better, "worse": c.worse,
                             "metric": c.metric, "p_improvement": vars(p),
                             "verdict": stats.verdict(p),
                             "better_iqm": vars(iqm[c.metric][c.better]),
                             "worse_iqm": vars(iqm[c.metric][c.worse])})
        if exp == "h1" and len(_tasks(arms)) > 1:  # across tasks: P averaged over tasks
            for metric, claim in H1_METRICS.items():
                mat = lambda m: np.array([[r[metric] for r in res[f"{m}@{t}"]]  # noqa: E731
                                          for t in _tasks(arms)]).T  # runs x tasks
                p = stats.probability_of_improvement(-mat("dac"), -mat("e2e"),
                                                     reps=cfg.bootstrap_reps)
                verdicts.append({"claim": f"across the tasks, {claim}",
                                 "better": "dac", "worse": "e2e", "metric": metric,
                                 "p_improvement": vars(p), "verdict": stats.verdict(p)})
        if exp == "gamma":
            verdicts += _gamma_verdicts(res, cfg.bootstrap_reps, iqm["cost_ratio"])
        main_metric = comps[0].metric if comps else "cost_ratio"
        panels[exp] = (LABELS.get(main_metric, main_metric), iqm[main_metric])
        sections[exp] = {"arms": [a.label for a in arms], "verdicts": verdicts,
                         **({"unseen_designs": unseen, "design_draws": DESIGN_DRAWS}
                            if exp == "designs" else {}),
                         "iqm": {k: {a: vars(e) for a, e in v.items()} for k, v in iqm.items()},
                         "_iqm": iqm}
    fig = plots.hypotheses_figure(panels, out / rd.FIGURES / "hypotheses.png",
                                  title=f"dacph hypotheses: IQM and 95 % CI over {len(seeds)} "
                                        f"seeds ({seeds[0]}..{seeds[-1]})")
    write_csv(out / "results.csv", rows)
    wall = time.perf_counter() - t0
    summary = {"seeds": seeds, "quick": cfg.quick, "sac": (cmp.quick_sac(cfg.sac) if cfg.quick
                                                           else cfg.sac).to_dict(),
               "bootstrap": stats.bootstrap_backend(), "runs": len(cfgs),
               "budgets": {c.task: c.episodes for c in cfgs},
               "protocol": {k: getattr(cfgs[0], k) for k in ("eval_every", "curve_eval_episodes",
                                                              "eval_episodes", "select")},
               "runs_reused": int(sum(d["reused"] for d in done)),
               "runs_from": {str(f): sum(Path(r).is_relative_to(Path(f)) for r in found.values())
                             for f in cfg.runs_from},
               "experiments": {e: {k: v for k, v in s.items() if k != "_iqm"}
                               for e, s in sections.items()},
               "wall_time_s": {"runs": t_runs, "total": wall}, "figure": str(fig)}
    write_json(out / rd.SUMMARY, jsonable(summary))
    report = out / rd.REPORT
    atomic_write_text(report, _markdown(cfg, designs, sections, summary, fig))
    return report


def _design_fidelity(cfg: HypothesesConfig, arms: list[Arm], names, by_name, cfgs, out: Path
                     ) -> dict[str, list[str]]:
    """H5's metric into ``by_name``: each run's retuning fidelity (``dacph generalize``'s: RMS
    over time of q - q_oracle, the oracle the closed loop of the design in use, from the same
    evaluation states) at each of its task's unseen designs (``fidelity_CONDITION``) and its
    mean over them (``retuning_fidelity``). The designs are the generalize grid's retuned ones
    for the one-design arm's keywords; randomization is off at each (a condition is one
    design). Returns task -> the designs' labels."""
    from experiments.protocols import generalize as gen  # noqa: PLC0415
    from experiments.checkpoints import latest_checkpoint  # noqa: PLC0415
    from experiments.provenance import source_hash  # noqa: PLC0415

    seeds, labels = cfg.seed_list(), {}
    for task in _tasks(arms):
        mine = [a for a in arms if a.task == task]
        base_kw = gen._merged(cfgs[names[(mine[0].label, seeds[0])]].env_kwargs(), {})
        grid = [c for c in gen.conditions(task, base_kw) if c.group == "retuned LHS"]
        labels[task] = [c.label for c in grid]
        jobs = []
        for a in mine:
            for s in seeds:
                name = names[(a.label, s)]
                run = Path(by_name[name]["run"])
                latest = latest_checkpoint(run)
                jobs.append({"run": str(run), "checkpoint": latest[0] if latest else None,
                             "episodes": cfgs[name].eval_episodes, "threshold": gen.THRESHOLD,
                             "source_hash": source_hash(), "task": task, "method": a.method,
                             "label": a.label, "seed": s, "env_kwargs": cfgs[name].env_kwargs(),
                             "grid": grid, "cache": str(out / "evals" / f"{run.name}.json")})
        rows, _ = gen._pool(jobs, cfg, base_kw)
        for job in jobs:
            r = by_name[names[(job["label"], job["seed"])]]
            fid = {c["condition"]: c["fidelity"] for c in rows
                   if c["method"] == job["label"] and c["seed"] == job["seed"]}
            r.update({f"fidelity_{k}": v for k, v in fid.items()})
            r["retuning_fidelity"] = float(np.mean(list(fid.values())))
    return labels


def _tasks(arms: list[Arm]) -> list[str]:
    return list(dict.fromkeys(a.task for a in arms))


def _gamma_verdicts(res, reps: int, ratio: dict[str, stats.Estimate]) -> list[dict[str, Any]]:
    """Finding 1: the best gamma (lowest IQM cost / oracle) of each design, and whether the
    fast design's best beats, within the fast design, the paper design's best gamma."""
    best = {}
    for design in ("paper", "fast"):
        labels = [f"gamma={g:g}, {design} gains" for g in GAMMAS]
        best[design] = min(labels, key=lambda lab: ratio[lab].point
                           if math.isfinite(ratio[lab].point) else math.inf)
    g_paper = best["paper"].split(",")[0]
    other = f"{g_paper}, fast gains"
    if best["fast"] == other:
        return [{"claim": "the best gamma moves with the LHS design (finding 1)",
                 "better": best["fast"], "worse": other, "metric": "cost_ratio",
                 "best": best, "p_improvement": None,
                 "verdict": "rejected (the same gamma is best under both designs)"}]
    p = stats.probability_of_improvement(
        -np.array([r["cost_ratio"] for r in res[best["fast"]]], float),
        -np.array([r["cost_ratio"] for r in res[other]], float), reps=reps)
    return [{"claim": "the best gamma moves with the LHS design (finding 1): under the fast "
                      "gains their best gamma beats the paper design's best",
             "better": best["fast"], "worse": other, "metric": "cost_ratio", "best": best,
             "p_improvement": vars(p), "verdict": stats.verdict(p)}]


LABELS = {"episodes_to_threshold_censored": "episodes to 1.1x oracle",
          "curve_geomean_ratio": "curve's cost / oracle (geometric mean)",
          "rms_u_minus_oracle": "RMS |u - u*|",
          "eval_cost": "evaluation cost",
          "steady_state_error": "steady-state error", "cost_ratio": "cost / oracle",
          "retuning_fidelity": "retuning fidelity at unseen designs (RMS q - q_oracle, rad)"}


def _markdown(cfg, designs, sections, s, fig) -> str:
    seeds = s["seeds"]
    L = ["# dacph hypotheses", "",
         f"Seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} per setting; none used for tuning). "
         "Budget (training episodes): " + ", ".join(f"{t} {e}" for t, e in s["budgets"].items())
         + f". Evaluation: the task's own cost (whatever the training reward) on "
         f"{s['protocol']['eval_episodes']} fixed states at the end, a learning-curve point "
         f"{every(s['protocol']['eval_every'])} on {s['protocol']['curve_eval_episodes']} "
         "validation states (other states)"
         + ("; each run reports the policy of its lowest validation cost"
            if s['protocol'].get('select') == "best" else "; each run reports its last policy")
         + ". One SAC for every run"
         + (" (**--quick**: compare --quick's 64x64 SAC and evaluation, 3 seeds: a smoke-level "
            "verdict)" if cfg.quick else "") + f". SAC: {s['sac']}.", "",
         "Verdict from P(A better than B), rliable's probability of improvement (Mann-Whitney "
         f"over runs) with a 95 % stratified-bootstrap CI ({s['bootstrap']}): supported when the "
         "CI lies above 0.5, rejected when below (the data favour B), inconclusive otherwise. "
         "Episodes to 1.1x: the first learning-curve point within 10 % of the oracle's cost; a run "
         "that never got there counts budget + 1.", "",
         "## Verdicts", "", md_row(["experiment", "claim", "A", "B", "metric", "IQM A", "IQM B",
                                    "P(A better) [95 % CI]", "verdict"]), "|---" * 9 + "|"]
    for exp, sec in sections.items():
        for v in sec["verdicts"]:
            p = v["p_improvement"]
            L.append(md_row([exp, v["claim"], v["better"], v["worse"],
                             LABELS.get(v["metric"], v["metric"]), stats.Estimate.fmt_stored(v.get("better_iqm")),
                             stats.Estimate.fmt_stored(v.get("worse_iqm")), stats.Estimate.fmt_stored(p), f"**{v['verdict']}**"]))
    for exp, sec in sections.items():
        arms = sec["arms"]
        keys = list(sec["iqm"])
        L += ["", f"## {exp}", "", md_row(["setting", *(LABELS.get(k, k) for k in keys)]),
              "|---" * (len(keys) + 1) + "|"]
        for a in arms:
            L.append(md_row([a, *(stats.Estimate.fmt_stored(sec["iqm"][k][a]) for k in keys)]))
        if exp == "designs":
            L += ["", f"Randomized arm: randomize={sec['design_draws']} per training episode. "
                  "Unseen designs (the retuning fidelity averaged over them; each in "
                  "results.csv as fidelity_CONDITION): " + "; ".join(
                      f"{t}: {', '.join(d)}" for t, d in sec["unseen_designs"].items()) + "."]
        if exp == "gamma":
            best = next((v["best"] for v in sec["verdicts"] if "best" in v), {})
            L += ["", "Best gamma (lowest IQM cost / oracle): " + ", ".join(
                f"{d} gains: {b.split(',')[0]}" for d, b in best.items())
                + ". Horizon 1/(1 - gamma) control periods of 0.05 s: "
                + ", ".join(f"{g:g}: {0.05 / (1 - g):.1f} s" for g in GAMMAS) + "."]
    L += ["", "## Files", "", f"- `{Path(fig).relative_to(cfg.out)}`",
          "- `results.csv` (one row per experiment, setting and seed), `summary.json`, `runs/`", "",
          f"Wall time: {s['wall_time_s']['total']:.0f} s ({s['runs']} runs, {s['runs_reused']} "
          "reused" + "".join(f"; {k} of them the finished runs of `{f}`"
                             for f, k in s["runs_from"].items()) + ").", ""]
    return "\n".join(L)


def main() -> None:
    import tyro  # noqa: PLC0415

    print(run_hypotheses(tyro.cli(HypothesesConfig)))


if __name__ == "__main__":
    main()
