"""``dacph score``: an outside method (experiments/methods.py) under the suite's protocol, placed
beside the committed reference leaderboard (experiments/leaderboard.py).

The protocol is the suite's, unchanged: per task, a learner trains on the task's training
environment within its budget (the task's episodes, and as many env steps as that many
full-length episodes) on seeds 15.. (``--first-seed``, ``--seeds``; seeds 0-14 were used to
tune the suite), the reported policy is the one of its intermediate policies with the lowest
cost on the 10 validation states (or its final policy when it exposes none; the report says
which), and every policy is scored on the task's 50 evaluation states by the task's cost. A
controller takes no seed and no training: it runs once per task, and counts as one run in
the statistics.

Output (``--out``): ``TASK/runs/{task}__{name}__{seed}/`` per run (config.json,
provenance.json, eval.csv, summary.json, report.md, metrics.csv and figures/ for a learner),
``TASK/report.md``, ``TASK/summary.json``, ``TASK/results.csv`` and ``TASK/figures/``, and at the
top ``leaderboard.md``, ``summary.json``, ``scores.csv`` and ``figures/``. A finished run is
reused and an unfinished one is run again when the same command is started again (a run is
written whole at its end; a learner whose ``learn`` takes ``checkpoints`` resumes from its last
checkpoint, experiments.methods.Checkpoints, and any other starts over); a run made by another
version of the method's file or of the suite is refused unless ``--reuse-stale``. Runs go to the
process pool or to Ray (``--backend ray``), as compare's do.

The leaderboard (printed, and in ``leaderboard.md``) leads with the anchored score (0 at the
floor, 1 at the known-plant optimum; experiments/anchored.py) and the gap to the optimum of
the method and of every committed reference, IQM [95 % CI], on the tasks with committed
anchors (a task without says why in its row); the method's cost / oracle and RMS |u - u*|,
and the normalized score oracle cost / cost beside the references', follow.

An error of the method on one task (a factory or ``act`` that raises, an action of the wrong
shape or not finite, a learner past its budget) is one line naming the method, the task and
what was expected; that task's runs leave only config.json and failed.json, the other tasks
go on, and the command ends with exit status 1 after writing everything else.
"""
from __future__ import annotations

import dataclasses
import json
import math
import pickle
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from experiments import evaluate as ev
from experiments import anchored as anchored_mod
from experiments import leaderboard as lb
from experiments import methods as mt
from experiments import plots
from experiments import rundirs as rd
from experiments import stats
from experiments.checks import check_fields
from experiments.files import atomic_write_text, write_csv, write_json
from experiments.launch import launch
from experiments.pool import backend_description
from experiments.provenance import code_provenance
from experiments.report import md_row
from experiments.workers import RunsFailed, init_worker

FIRST_SEED = 15
SEEDS = 5
#: the validation states a learner's intermediate policies are selected on (train's default)
VALIDATION_EPISODES = 10
POLICY_FILE = "policy.pkl"
_NAME_OK = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-+")


@dataclass(frozen=True)
class ScoreConfig:
    """``dacph score``: an outside controller or learner on the suite's protocol, beside the
    committed reference leaderboard (docs/your-method.md)."""

    method: str
    """The method's factory: ``package.module:factory`` or ``path/to/file.py:factory``;
    ``factory(task)`` returns a Policy (a controller) or a learner (``learn(make_env, budget,
    seed)``)."""
    tasks: tuple[str, ...] = ("all",)
    """Tasks to score on: names (``pendulum``: the latest version), versioned ids
    (``pendulum-v1``), or ``all``."""
    out: Path = Path("runs/score")
    """Output folder: leaderboard.md, summary.json, scores.csv, figures/, one folder per task."""
    seeds: int = SEEDS
    """Seeds per task for a learner, first_seed..first_seed+N-1 (a controller runs once)."""
    first_seed: int = FIRST_SEED
    """The first seed (15: above every seed used to tune the suite's tasks and methods)."""
    name: str | None = None
    """The method's name in run folders and tables (default: from --method)."""
    workers: int | None = None
    """Parallel runs on this machine (None: os.cpu_count())."""
    backend: Literal["process", "ray"] = "process"
    """``process`` (a process pool on this machine) or ``ray`` (one Ray task per run)."""
    address: str | None = None
    """With --backend ray: HOST:PORT of a running Ray cluster's head."""
    bootstrap_reps: int = 2000
    """Bootstrap replications of the confidence intervals."""
    progress: bool = True
    """Show a progress bar over finished runs."""
    reuse_stale: bool = False
    """Reuse finished runs made by another version of the method or of the suite."""

    def resolved_name(self) -> str:
        name = self.name or mt.parse_spec(self.method).default_name
        if not name or set(name) - _NAME_OK or name in (".", ".."):
            raise ValueError(f"--name {name!r} must be a plain name of letters, digits and "
                             f"_ . - + (it names the run folders)")
        taken = set(ev.ALL_METHODS) | set(lb.methods_of(lb.rows()))
        if name in taken:
            raise ValueError(f"--name {name!r} is a reference method's name; give the method "
                             f"another (--name), the references are {', '.join(sorted(taken))}")
        return name

    def resolved_tasks(self) -> tuple[str, ...]:
        import envs  # noqa: PLC0415

        given = self.tasks or ("all",)
        if "all" in given:
            if len(given) > 1:
                raise ValueError(f"--tasks all names every task; give it alone, got {list(given)}")
            return tuple(envs.TASKS)
        tasks = tuple(envs.get_task(t).name for t in given)
        if len(set(tasks)) != len(tasks):
            raise ValueError(f"--tasks names a task twice: {list(given)}")
        return tasks


@dataclass(frozen=True)
class ScoreRun:
    """One run of ``dacph score``: one task and seed of an outside method (the pool's job's
    configuration, ``config.json``)."""

    task: str
    task_id: str
    method: str           # its name
    spec: str             # --method
    kind: str             # controller | learner
    seed: int
    episodes: int         # a learner's budget (episodes); 0 for a controller
    env_steps: int        # ... and env steps
    out: Path
    name: str
    eval_episodes: int = ev.EVAL_EPISODES
    validation_episodes: int = VALIDATION_EPISODES
    reuse_stale: bool = False
    progress: bool = False

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["out"] = str(self.out)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ScoreRun":
        return cls(**{**d, "out": Path(d["out"])})


def provenance(cfg: ScoreRun) -> dict[str, Any]:
    """What config.json does not pin: the suite's code and the method's source."""
    return {**code_provenance(), "method_source_hash": mt.source_hash(cfg.spec),
            "evaluation_env": ev.resolved_env_kwargs(cfg.task, "dac"),
            "training_env": ev.resolved_env_kwargs(cfg.task, "dac", training=True)}


def is_score_run(run: Path) -> bool:
    """Whether ``run`` is a run directory of ``dacph score`` (its config names a spec)."""
    try:
        return "spec" in rd.read_config(Path(run))
    except (OSError, ValueError, rd.RunDirError):
        return False


# ---------------------------------------------------------------------------- one run
def score_job(cfg_dict: dict[str, Any]) -> tuple[str, bool, float]:
    """The worker pool's job: (run directory, reused?, wall seconds) of one ScoreRun. A
    method's error leaves config.json and failed.json in the run directory and is returned as
    a finished job (the report names it); anything else raises."""
    from experiments.provenance import run_state  # noqa: PLC0415

    cfg = ScoreRun.from_dict(cfg_dict)
    t0 = time.perf_counter()
    run = Path(cfg.out) / cfg.name
    with rd.run_lock(run):
        if (run / rd.FAILED).is_file():  # a failed run runs again (from its checkpoint, if any)
            shutil.rmtree(run)
        state = run_state(cfg, provenance(cfg))
        if state == "finished":
            return str(run), True, time.perf_counter() - t0
        if run.exists():
            shutil.rmtree(run)  # an unfinished or failed run: run again from the start
        try:
            files = _run(cfg)
        except mt.MethodError as e:
            run.mkdir(parents=True)
            write_json(run / rd.CONFIG, cfg.to_dict())
            write_json(run / rd.FAILED, {"error": str(e), "config": cfg.to_dict()})
            return str(run), False, time.perf_counter() - t0
        tmp = run.with_name(f".tmp_{run.name}")
        if tmp.exists():
            shutil.rmtree(tmp)
        for rel, content in files.items():  # written whole, then moved into place
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, bytes):
                path.write_bytes(content)
            else:
                path.write_text(content)
        tmp.replace(run)
        checkpoint_path(cfg).unlink(missing_ok=True)  # the run is whole: its checkpoint is done
    return str(run), False, time.perf_counter() - t0


def checkpoint_path(cfg: ScoreRun) -> Path:
    """Where a learner's :class:`~experiments.methods.Checkpoints` keeps its last checkpoint:
    beside the run directory (which an unfinished run's restart removes), until the run ends."""
    return Path(cfg.out) / f".checkpoint_{cfg.name}.pkl"


def _takes_keyword(fn: Any, name: str) -> bool:
    import inspect  # noqa: PLC0415

    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return name in params  # by name: a **kwargs may pass keywords on to other code


def _evaluate(cfg: ScoreRun, policy: mt.CheckedPolicy, seeds: list[int]) -> list[ev.Rollout]:
    return ev.evaluate(ev.make_env(cfg.task, "dac"), policy, seeds)


def _run(cfg: ScoreRun) -> dict[str, Any]:
    """Everything of one run in memory: {relative path: text or bytes}; raises MethodError."""
    import torch  # noqa: PLC0415

    from agents import make_baseline  # noqa: PLC0415

    torch.set_num_threads(1)
    spec = mt.parse_spec(cfg.spec)
    kind, obj = mt.make_method(spec, cfg.task)
    if kind != cfg.kind:
        raise mt.MethodError(f"method {cfg.spec} on task {cfg.task}: the factory returned a "
                             f"{kind} where it returned a {cfg.kind} when the call was planned")
    space = ev.make_env(cfg.task, "dac").action_space
    check = lambda p: mt.CheckedPolicy(p, method=cfg.method, task=cfg.task,  # noqa: E731
                                       action_space=space)
    t0 = time.perf_counter()
    curve: list[dict[str, Any]] = []
    counter: dict[str, Any] = {"episodes": 0, "env_steps": 0, "rows": []}
    selection: dict[str, Any] = {"select": "controller"}
    last_rolls = None
    if kind == "controller":
        policy = obj
    else:
        budget = mt.Budget(cfg.episodes, cfg.env_steps)
        make_env = mt.training_env_factory(cfg.task, cfg.seed, budget, method=cfg.method,
                                           counter=counter)
        kwargs = {}
        if _takes_keyword(obj.learn, "checkpoints"):
            kwargs["checkpoints"] = checkpoints = mt.Checkpoints(
                checkpoint_path(cfg), make_env, provenance(cfg))
        try:
            result = obj.learn(make_env, budget, cfg.seed, **kwargs)
        except mt.MethodError:
            raise
        except Exception as e:  # noqa: BLE001 - the method's own error, named
            raise mt.MethodError(f"method {cfg.spec} on task {cfg.task}: learn raised "
                                 f"{type(e).__name__}: {' '.join(str(e).split())}") from None
        if counter.get("overrun"):
            raise mt.BudgetExceeded(counter["overrun"])
        learned = result if isinstance(result, mt.Learned) else mt.Learned(result)
        for p in [learned.policy] + [q for _, q in learned.intermediate]:
            if not callable(getattr(p, "act", None)):
                raise mt.MethodError(f"method {cfg.spec} on task {cfg.task}: learn returned a "
                                     f"{type(p).__name__}; expected a Policy (act(obs, info)) "
                                     f"or a methods.Learned of them")
        policy = learned.policy
        if learned.intermediate:
            vseeds = ev.validation_seeds(cfg.validation_episodes)
            o_cost = ev.mean_cost(ev.evaluate(ev.make_env(cfg.task, "oracle"),
                                              make_baseline("oracle"), vseeds))
            cands = sorted(learned.intermediate, key=lambda c: c[0]) + [
                (counter["episodes"], learned.policy)]
            best = None
            for episode, p in cands:
                c = ev.mean_cost(_evaluate(cfg, check(p), vseeds))
                curve.append({"episode": int(episode), "eval_cost": c, "oracle_cost": o_cost,
                              "eval_cost_ratio": ev.cost_ratio(c, o_cost)})
                if best is None or c <= best[1]:
                    best = (int(episode), c, p)
            last_rolls = _evaluate(cfg, check(learned.policy), ev.eval_seeds(cfg.eval_episodes))
            policy = best[2]
            selection = {"select": "best", "selected_episode": best[0],
                         "selected_validation_cost": best[1], "candidates": len(cands)}
        else:
            selection = {"select": "last", "selected_episode": counter["episodes"]}
        if kwargs:
            selection["checkpoints"] = {"saved": checkpoints.saves,
                                        "resumed_from": checkpoints.resumed_from}
    train_s = time.perf_counter() - t0
    checked = check(policy)
    t1 = time.perf_counter()
    rolls, oracle, _ = ev.evaluate_policy(cfg.task, "dac", checked, episodes=cfg.eval_episodes)
    eval_s = time.perf_counter() - t1
    summary: dict[str, Any] = {
        "task": cfg.task, "task_id": cfg.task_id, "method": cfg.method, "spec": cfg.spec,
        "kind": kind, "seed": cfg.seed if kind == "learner" else None,
        **ev.eval_summary(rolls, oracle), **selection,
        "actions_clipped": {"rows": checked.clipped, "of": checked.steps,
                            "rule": "clipped to the action space (the actuators saturate "
                                    "there for every method); wrong shapes and non-finite "
                                    "values are refused"},
        "eval_seeds": ev.eval_seeds(cfg.eval_episodes),
        "validation_seeds": ev.validation_seeds(cfg.validation_episodes) if curve else [],
        "budget": {"episodes": cfg.episodes, "env_steps": cfg.env_steps} if kind == "learner"
        else None,
        "episodes": counter["episodes"], "env_steps": counter["env_steps"],
        "train_time_s": train_s, "eval_time_s": eval_s,
    }
    if last_rolls is not None:
        last = ev.eval_summary(last_rolls, oracle)
        summary["last_policy"] = {k: last[k] for k in ("eval_cost_mean", "cost_ratio")}
    files: dict[str, Any] = {
        rd.CONFIG: json.dumps(cfg.to_dict(), indent=2) + "\n",
        rd.PROVENANCE: json.dumps(provenance(cfg), indent=2, default=str) + "\n",
        rd.EVAL: _csv_text(ev.eval_rows(cfg.method, rolls, oracle)),
    }
    if kind == "learner":
        rows = counter["rows"]
        by_ep = {r["episode"]: r for r in curve}
        metrics = [{**r, **{k: v for k, v in by_ep.get(r["episode"], {}).items()
                            if k != "episode"}} for r in rows]
        files[rd.METRICS] = _csv_text(metrics)
        if metrics:
            fig = Path(cfg.out) / f".fig_{cfg.name}.png"
            plots.learning_curve_figure(metrics, fig, title=f"{cfg.task} / {cfg.method} / seed "
                                        f"{cfg.seed}", threshold=ev.SUCCESS_RATIO,
                                        selected=selection.get("selected_episode"))
            files[f"{rd.FIGURES}/learning_curve.png"] = fig.read_bytes()
            fig.unlink()
        try:  # the reported policy, for `dacph eval RUN` (when it pickles)
            files[POLICY_FILE] = pickle.dumps(policy)
        except Exception as e:  # noqa: BLE001
            summary["policy_file_note"] = f"the policy does not pickle ({type(e).__name__}: {e})"
    fig = Path(cfg.out) / f".fig_{cfg.name}_rollout.png"
    _rollout_figure(cfg.task, cfg.method, checked, fig)
    files[f"{rd.FIGURES}/final_rollouts.png"] = fig.read_bytes()
    fig.unlink()
    files[rd.REPORT] = _run_report(summary)
    files[rd.SUMMARY] = json.dumps(summary, indent=2, default=_jsonable) + "\n"  # summary last
    return dict(sorted(files.items(), key=lambda kv: kv[0] == rd.SUMMARY))


def _jsonable(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _csv_text(rows: list[dict[str, Any]]) -> str:
    import io  # noqa: PLC0415
    import csv  # noqa: PLC0415

    cols = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v)
                    for k, v in r.items()})
    return buf.getvalue()


def _selection_text(s: dict[str, Any]) -> str:
    if s["select"] == "controller":
        return "a controller: no training, no selection"
    if s["select"] == "best":
        return (f"the intermediate policy with the lowest cost on the {VALIDATION_EPISODES} "
                f"validation states ({s['candidates']} candidates; episode "
                f"{s['selected_episode']})")
    return "the learner's final policy (it exposed no intermediate ones)"


def _run_report(s: dict[str, Any]) -> str:
    lines = [f"# {s['task_id']} / {s['method']}" + (f" / seed {s['seed']}" if s["seed"]
                                                     is not None else ""), "",
             f"- method: `{s['spec']}` ({s['kind']})",
             f"- reported policy: {_selection_text(s)}",
             f"- evaluation: {s['eval_episodes']} evaluation states, cost "
             f"{s['eval_cost_mean']:.4g} against the oracle's {s['oracle_cost_mean']:.4g}: cost "
             f"ratio {s['cost_ratio']:.4g}, normalized score {1 / s['cost_ratio']:.4g}",
             f"- actions outside the action space: {s['actions_clipped']['rows']} of "
             f"{s['actions_clipped']['of']} (clipped)"]
    if s["budget"]:
        lines.append(f"- training: {s['episodes']} of {s['budget']['episodes']} episodes, "
                     f"{s['env_steps']} of {s['budget']['env_steps']} env steps, "
                     f"{s['train_time_s']:.0f} s")
    if "last_policy" in s:
        lines.append(f"- the final policy's cost ratio on the same states: "
                     f"{s['last_policy']['cost_ratio']:.4g}")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- the call
def plan(cfg: ScoreConfig) -> tuple[list[ScoreRun], dict[str, str]]:
    """The runs of ``cfg`` and the tasks refused before any run ({task: error}): the method is
    loaded here (an unimportable module or a missing factory refuses the whole call), and made
    once per task (a factory that raises on a task refuses that task)."""
    check_fields(cfg, {"seeds": 1, "first_seed": 0, "bootstrap_reps": 20, "workers": 1})
    spec = mt.parse_spec(cfg.method)
    name = cfg.resolved_name()
    tasks = cfg.resolved_tasks()
    mt.load_factory(spec)  # a MethodError (a ValueError: exit status 2) for the whole call
    runs, refused = [], {}
    table = ev.task_table()
    for t in tasks:
        try:
            kind, _ = mt.make_method(spec, t)
        except mt.MethodError as e:
            refused[t] = str(e)
            continue
        if kind == "controller" and (cfg.seeds, cfg.first_seed) != (SEEDS, FIRST_SEED):
            raise ValueError(f"--seeds and --first-seed apply to a learner; {cfg.method} is a "
                             f"controller on {t} (it takes no seed and runs once per task)")
        steps = table[t].episodes * mt.task_info(t).episode_steps
        seeds = ([cfg.first_seed] if kind == "controller"
                 else range(cfg.first_seed, cfg.first_seed + cfg.seeds))
        for s in seeds:
            runs.append(ScoreRun(
                task=t, task_id=table[t].id, method=name, spec=cfg.method, kind=kind, seed=s,
                episodes=table[t].episodes if kind == "learner" else 0,
                env_steps=steps if kind == "learner" else 0, out=Path(cfg.out) / t / "runs",
                name=f"{t}__{name}" + (f"__{s}" if kind == "learner" else ""),
                reuse_stale=cfg.reuse_stale))
    return runs, refused


def run_score(cfg: ScoreConfig) -> Path:
    """Score ``cfg.method`` on its tasks; returns leaderboard.md. Raises RunsFailed (exit
    status 1) after writing every report when the method failed on some task."""
    init_worker()
    t0 = time.perf_counter()
    runs, refused = plan(cfg)
    tasks = cfg.resolved_tasks()
    board = launch("score", cfg.out, runs, score_job, provenance=provenance,
                   backend=cfg.backend, address=cfg.address, workers=cfg.workers,
                   progress=cfg.progress, what=f"runs of {cfg.resolved_name()} in "
                   f"{len(tasks)} task{'s' * (len(tasks) > 1)}",
                   report=lambda done: report(cfg, runs, done, refused, t0=t0))
    failed = dict(refused)
    for c in runs:
        f = Path(c.out) / c.name / rd.FAILED
        if f.is_file():
            failed.setdefault(c.task, rd.read_json(f)["error"])
    if failed:
        raise RunsFailed([f"{t}: {e}" for t, e in failed.items()], len(tasks))
    return board


def _results(runs: list[ScoreRun]) -> dict[str, list[dict[str, Any]]]:
    """task -> its finished runs' summaries."""
    out: dict[str, list[dict[str, Any]]] = {}
    for c in runs:
        run = Path(c.out) / c.name
        if rd.is_finished(run):
            out.setdefault(c.task, []).append(rd.read_json(run / rd.SUMMARY) | {"run": str(run)})
    return out


def report(cfg: ScoreConfig, runs: list[ScoreRun], done: list[dict[str, Any]],
           refused: dict[str, str], *, t0: float) -> Path:
    """Per-task reports and the leaderboard beside the committed references."""
    out = Path(cfg.out)
    name = cfg.resolved_name()
    tasks = cfg.resolved_tasks()
    results = _results(runs)
    errors = dict(refused)
    for c in runs:
        f = Path(c.out) / c.name / rd.FAILED
        if f.is_file():
            errors.setdefault(c.task, rd.read_json(f)["error"])
    ref_rows = lb.rows()
    ref_methods = lb.methods_of(ref_rows)
    table = ev.task_table()
    scored = [t for t in tasks if t in results and t not in errors]
    ids = [table[t].id for t in scored]
    missing = [t for t in scored if table[t].id not in {r["task_id"] for r in ref_rows}]
    mine = {t: np.array([1.0 / r["cost_ratio"] for r in results[t]]) for t in scored}
    n_runs = max((len(v) for v in mine.values()), default=0)
    mat = np.array([[mine[t][i] if i < len(mine[t]) else math.nan for t in scored]
                    for i in range(n_runs)]) if scored else np.zeros((0, 0))
    refs = {m: lb.score_matrix(ref_rows, m, ids) for m in ref_methods}
    reps = cfg.bootstrap_reps
    per_task, p_better = {}, {}
    for j, t in enumerate(scored):
        col = {m: refs[m][:, j][np.isfinite(refs[m][:, j])] for m in ref_methods
               if refs[m].size}
        col = {m: v for m, v in col.items() if v.size}
        per_task[t] = stats.interval_estimates({name: mine[t], **col}, reps=reps)
        p_better[t] = {m: _p_point(mine[t], v) for m, v in col.items()}
    anchored = _anchored(name, tasks, scored, results, errors, ref_rows, ref_methods, reps)
    cols = aggregate_columns(mat, refs)
    agg_tasks = [scored[j] for j in cols]
    full = {m: v[:, cols] for m, v in refs.items() if v.size and np.isfinite(v[:, cols]).all()}
    agg = stats.interval_estimates({name: mat[:, cols], **full}, reps=reps) if scored else {}
    p_agg = ({m: stats.probability_of_improvement(mat[:, cols], v, reps=reps)
              for m, v in full.items()} if scored and np.isfinite(mat[:, cols]).all() else {})

    for t in tasks:  # the per-task folders
        _task_report(cfg, t, name, results.get(t, []), errors.get(t), per_task.get(t),
                     p_better.get(t, {}), anchored[t])
    (out / rd.FIGURES).mkdir(parents=True, exist_ok=True)
    figs = []
    if scored:
        figs.append(plots.suite_scores_figure(
            per_task, agg, out / rd.FIGURES / "scores_by_task.png",
            title=f"{name} beside the reference leaderboard: normalized score, IQM and 95 % CI",
            aggregate_label=(f"aggregate ({len(agg_tasks)} of {len(scored)})"
                             if len(agg_tasks) < len(scored) else "aggregate")))
    score_rows = anchored_mod.score_rows([
        {"task": t, "task_id": table[t].id, "method": name, "seed": r["seed"],
         "eval_cost": r["eval_cost_mean"], "oracle_cost": r["oracle_cost_mean"],
         "cost_ratio": r["cost_ratio"], "score": 1.0 / r["cost_ratio"],
         "rms_u_minus_oracle": r.get("eval_rms_u_minus_oracle_mean", math.nan),
         "select": r["select"], "selected_episode": r.get("selected_episode")}
        for t in scored for r in results[t]])
    write_csv(out / "scores.csv", score_rows)
    kinds = sorted({c.kind for c in runs})
    summary = {
        "method": name, "spec": cfg.method, "kind": kinds, "tasks": list(tasks),
        "task_ids": {t: table[t].id for t in tasks}, "scored": scored, "errors": errors,
        "seeds": cfg.seeds, "first_seed": cfg.first_seed,
        "select": {t: sorted({r["select"] for r in results[t]}) for t in scored},
        "score": "oracle cost / cost (the task's evaluation cost, its 50 evaluation states)",
        "anchored_score": "(floor - cost) / (floor - optimum); gap_to_optimum = cost / optimum "
                          "- 1 (experiments/anchored.py)",
        "anchors": {t: vars(e["anchors"]) if e["anchors"] else e["why"]
                    for t, e in anchored.items() if t != "aggregate"},
        "per_task_anchored": {t: {m: vars(x) for m, x in e["score"].items()}
                              for t, e in anchored.items()},
        "per_task_gap": {t: {m: vars(x) for m, x in e["gap"].items()}
                         for t, e in anchored.items()},
        "anchored_tasks": anchored["aggregate"]["tasks"],
        "per_task_iqm": {t: {m: vars(e) for m, e in v.items()} for t, v in per_task.items()},
        "p_better": {t: {m: vars(e) for m, e in v.items()} for t, v in p_better.items()},
        "aggregate_tasks": agg_tasks,
        "aggregate_iqm": {m: vars(e) for m, e in agg.items()},
        "aggregate_p_better": {m: vars(e) for m, e in p_agg.items()},
        "references": {"methods": ref_methods, "provenance": lb.provenance(),
                       "tasks_without_references": missing},
        "bootstrap": stats.bootstrap_backend(),
        "ran_on": backend_description(cfg.backend, cfg.address, cfg.workers, max(len(runs), 1)),
        "runs": len(runs), "runs_reused": int(sum(d["reused"] for d in done)),
        "wall_time_s": time.perf_counter() - t0,
        "code": code_provenance(), "method_source_hash": mt.source_hash(cfg.method),
        "files": {"figures": [str(p) for p in figs]},
    }
    write_json(out / "summary.json", _plain(summary))
    path = out / "leaderboard.md"
    atomic_write_text(path, _leaderboard_md(cfg, name, summary, per_task, p_better, agg, p_agg,
                                            ref_methods, results, anchored))
    if cfg.progress:
        print("\n".join(_anchored_table(name, tasks, anchored, ref_methods)), flush=True)
    return path


def _anchored(name: str, tasks, scored, results, errors, ref_rows, ref_methods, reps
              ) -> dict[str, dict[str, Any]]:
    """``leaderboard.anchored_estimates`` of this method's runs beside the committed rows, by
    task name: per task its anchors (or why none: no committed optimum or floor, the method
    failed or did not run), the anchored score's and the gap's IQM [95 % CI] of every method,
    and their aggregate over the scored tasks with anchors."""
    table = ev.task_table()
    mine = []
    for t in scored:
        rows = anchored_mod.score_rows([{"task": t, "eval_cost": r["eval_cost_mean"],
                                         "oracle_cost": r["oracle_cost_mean"]}
                                        for r in results[t]])
        # the run's place stands for its seed (a controller has none); ``resolved_name``
        # keeps the name apart from every committed method's
        mine += [{"task_id": table[t].id, "method": name, "seed": i,
                  "anchored_score": r["anchored_score"], "gap_to_optimum": r["gap_to_optimum"]}
                 for i, r in enumerate(rows)]
    est = lb.anchored_estimates(ref_rows + mine, [table[t].id for t in scored],
                                [name, *ref_methods], reps=reps)
    out: dict[str, dict[str, Any]] = {}
    for t in tasks:
        why = f"failed: {errors[t]}" if t in errors else "not run" if t not in scored else None
        out[t] = est[table[t].id] if why is None else {"anchors": None, "why": why,
                                                        "score": {}, "gap": {}}
    out["aggregate"] = est["aggregate"]
    return out


def _anchored_table(name: str, tasks, anchored, ref_methods) -> list[str]:
    table = ev.task_table()
    return lb.anchored_lines(anchored, list(tasks), [name, *ref_methods],
                             label=lambda t: table[t].id)


def _p_point(x: np.ndarray, y: np.ndarray) -> stats.Estimate:
    """P(X > Y) on one task without its bootstrap interval (rliable's Mann-Whitney statistic):
    at 1-5 runs a task's interval says little; the aggregate's has one."""
    stats._load_rliable()
    p = float(stats.rl_metrics.probability_of_improvement(
        np.asarray(x, float)[:, None], np.asarray(y, float)[:, None]))
    return stats.Estimate(p, math.nan, math.nan)


def _plain(o: Any) -> Any:
    """JSON-ready: nan as None."""
    if isinstance(o, dict):
        return {k: _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_plain(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def _task_report(cfg: ScoreConfig, task: str, name: str, results: list[dict[str, Any]],
                 error: str | None, est: dict | None, p_better: dict,
                 anchored: dict[str, Any]) -> None:
    folder = Path(cfg.out) / task
    (folder / rd.FIGURES).mkdir(parents=True, exist_ok=True)
    spec = ev.task_table()[task]
    figs = []
    first = Path(results[0]["run"]) / rd.FIGURES / "final_rollouts.png" if results else None
    if first is not None and first.is_file():
        figs.append(folder / rd.FIGURES / "final_rollouts.png")
        shutil.copyfile(first, figs[-1])
    write_csv(folder / "results.csv", [
        {"method": name, "seed": r["seed"], "eval_cost": r["eval_cost_mean"],
         "oracle_cost": r["oracle_cost_mean"], "cost_ratio": r["cost_ratio"],
         "score": 1.0 / r["cost_ratio"], "falls": r["eval_hard_violation_mean"] * r["eval_episodes"],
         "select": r["select"], "selected_episode": r.get("selected_episode"),
         "actions_clipped": r["actions_clipped"]["rows"], "run": r["run"]} for r in results])
    write_json(folder / "summary.json", _plain({
        "task": task, "task_id": spec.id, "method": name, "spec": cfg.method, "error": error,
        "runs": [r["run"] for r in results],
        "iqm": {m: vars(e) for m, e in (est or {}).items()},
        "p_better": {m: vars(e) for m, e in p_better.items()},
        "files": {"figures": [str(p) for p in figs if p]}}))
    L = [f"# dacph score: {name} on {spec.id}", "",
         f"- Method: `{cfg.method}`; task: {spec.description}.",
         f"- Protocol: the suite's. Training (a learner): the task's training environment, "
         f"{spec.episodes} episodes; evaluation on the task's {ev.EVAL_EPISODES} evaluation "
         f"states, the task's cost; score = oracle cost / cost."]
    if error:
        L += ["", f"**Failed**: {error}", ""]
    if results:
        sel = sorted({_selection_text(r) if r["select"] != "best" else
                      f"the intermediate policy with the lowest cost on the "
                      f"{VALIDATION_EPISODES} validation states" for r in results})
        L += [f"- Reported policy: {'; '.join(sel)}.", "",
              md_row(["seed", "cost", "oracle cost", "cost / oracle", "score", "falls",
                      "actions clipped", "policy of episode"]),
              "|---|---|---|---|---|---|---|---|"]
        for r in results:
            L.append(md_row([r["seed"] if r["seed"] is not None else "-",
                             f"{r['eval_cost_mean']:.4g}", f"{r['oracle_cost_mean']:.4g}",
                             f"{r['cost_ratio']:.4g}", f"{1 / r['cost_ratio']:.4g}",
                             f"{r['eval_hard_violation_mean'] * r['eval_episodes']:.0f}",
                             f"{r['actions_clipped']['rows']} of {r['actions_clipped']['of']}",
                             r.get("selected_episode", "-")]))
        a = anchored["anchors"]
        if a is not None:
            L += ["", f"Anchored score (0: the floor, {a.floor_method} {a.floor:.4g}; 1: the "
                  f"known-plant optimum {a.optimum:.4g}) and gap to the optimum (cost / optimum "
                  "- 1), IQM [95 % CI], beside the committed references:", "",
                  md_row(["method", "anchored score", "gap to the optimum"]), "|---|---|---|"]
            for m, e in anchored["score"].items():
                L.append(md_row([m, e.fmt(".3g"), anchored["gap"][m].fmt(".3g")]))
        elif not error:
            L += ["", f"Anchored score: none ({anchored['why']})."]
        if est:
            L += ["", "Normalized score IQM [95 % CI] beside the committed references "
                  "(leaderboard/), and P(this method better):", "",
                  md_row(["method", "score IQM [95 % CI]", f"P({name} better)"]),
                  "|---|---|---|"]
            for m, e in est.items():
                p = p_better.get(m)
                L.append(md_row([m, e.fmt(".3g"), f"{p.point:.2f}" if p is not None else "-"]))
    L += ["", "## Files", ""] + [f"- `{Path(p).relative_to(folder)}`" for p in figs if p] + [
        "- `results.csv` (one row per run), `summary.json`, `runs/*/` (each run's config, "
        "eval.csv, summary.json, report.md)", ""]
    atomic_write_text(folder / rd.REPORT, "\n".join(L))


def _rollout_figure(task: str, name: str, policy: Any, path: Path) -> Path:
    """The method's reported policy, lhs and the oracle from one evaluation state (joint 1)."""
    from agents import make_baseline  # noqa: PLC0415
    from experiments.protocols.compare import showcase_seeds  # noqa: PLC0415

    seed = showcase_seeds(task, {}, 1)
    traces = {}
    for m, p in ((name, policy), ("lhs", make_baseline("lhs")), ("oracle", make_baseline("oracle"))):
        r = ev.evaluate(ev.make_env(task, "dac"), p, seed, keep_traces=1)[0]
        traces[m] = plots.Trace.from_rollout(r)
    return plots.methods_rollout_figure(traces, path, title=f"{task}: {name}, lhs and oracle "
                                                            f"from evaluation state {seed[0]} "
                                                            f"(joint 1)")


def aggregate_columns(mine: np.ndarray, refs: dict[str, np.ndarray]) -> list[int]:
    """The task columns the normalized aggregate goes over: those where the method (``mine``,
    runs x tasks) and every committed method of ``refs`` with rows (each runs x tasks, nan
    where it has none) have a finite score on every run, so that every method is aggregated
    over the same tasks; every column where there is no such one."""
    n = mine.shape[1] if mine.ndim == 2 else 0
    on = [j for j in range(n) if np.isfinite(mine[:, j]).all()
          and all(np.isfinite(v[:, j]).all() for v in refs.values() if v.size)]
    return on or list(range(n))


def _leaderboard_md(cfg, name, s, per_task, p_better, agg, p_agg, ref_methods, results,
                    anchored) -> str:
    table = ev.task_table()
    over = lb.aggregate_over(s["aggregate_tasks"], s["scored"])  # the aggregate rows' label
    L = [f"# dacph score: {name}", "",
         f"Method `{cfg.method}` ({', '.join(s['kind']) or 'not run'}) on "
         f"{len(s['tasks'])} task{'s' * (len(s['tasks']) > 1)}, under the suite's protocol: "
         "the task's training design and budget for a learner (seeds "
         f"{cfg.first_seed}..{cfg.first_seed + cfg.seeds - 1}), its {ev.EVAL_EPISODES} "
         "evaluation states and its cost. First the anchored score (0 at the floor, 1 at the "
         "known-plant optimum) and the gap to the optimum; then cost / oracle and RMS "
         "|u - u*|, and the normalized score oracle cost / cost (1 = the oracle's, above 1 = "
         "cheaper). The reference rows are the committed leaderboard "
         "(leaderboard/, never retrained; seeds 15-19, lhs and oracle take no seed); IQM "
         f"[95 % CI] and P({name} better) from rliable ({s['bootstrap']}). A controller takes "
         "no seed and counts as one run.", ""]
    sel = {t: s["select"][t] for t in s["scored"]}
    if sel:
        L.append("Reported policy: " + "; ".join(
            f"{t}: " + ", ".join({"controller": "a controller", "best": "selected on the "
                                  "validation states", "last": "the final policy (no "
                                  "intermediate ones)"}[k] for k in v) for t, v in sel.items())
                 + ".")
        L.append("")
    head = [name, *ref_methods]
    L += ["## Anchored score and gap to the optimum", "", lb.ANCHORED_TEXT, "",
          *_anchored_table(name, s["tasks"], anchored, ref_methods), ""]
    L += [f"## {name}: cost / oracle and RMS |u - u*|", "",
          "How well the RHS map was learned, a different question from how well the task is "
          "done: the mean over runs of cost / oracle (below 1 = cheaper than the oracle) and of "
          "the RMS distance of the inputs to the oracle's on the same states.", "",
          md_row(["task", "cost / oracle", "RMS |u - u*|"]), "|---|---|---|"]
    for t in s["scored"]:
        rs = results[t]
        L.append(md_row([table[t].id, f"{np.mean([r['cost_ratio'] for r in rs]):.4g}",
                         f"{np.mean([r.get('eval_rms_u_minus_oracle_mean', math.nan) for r in rs]):.4g}"]))
    L += ["", "## Normalized score, IQM [95 % CI]", "",
          "oracle cost / cost (1 = the oracle's, above 1 = cheaper), beside the committed rows.",
          "", md_row(["task", *head]), "|---" * (len(head) + 1) + "|"]
    for t in s["tasks"]:
        tid = table[t].id
        if t in s["errors"]:
            L.append(md_row([tid, f"failed: {s['errors'][t]}", *["" for _ in ref_methods]]))
            continue
        if t not in per_task:
            L.append(md_row([tid, "not run", *["" for _ in ref_methods]]))
            continue
        L.append(md_row([tid, *[per_task[t][m].fmt(".3g") if m in per_task[t] else "-"
                                for m in head]]))
    if agg:
        L.append(md_row([f"aggregate ({over})",
                         *[agg[m].fmt(".3g") if m in agg else "-" for m in head]]))
    L += ["", f"## P({name} better than the reference method)", "",
          "The chance that a run of this method scores above a run of the reference "
          "(Mann-Whitney over runs; over tasks, their average, with its 95 % stratified-"
          "bootstrap CI); above 0.5 favours this method. On a task it is the same for the "
          "anchored and the normalized score (both order runs by cost).", "", md_row(["task", *ref_methods]),
          "|---" * (len(ref_methods) + 1) + "|"]
    for t in s["scored"]:
        L.append(md_row([table[t].id, *[f"{p_better[t][m].point:.2f}" if m in p_better[t]
                                        else "-" for m in ref_methods]]))
    if p_agg:
        L.append(md_row([f"aggregate ({over})",
                         *[p_agg[m].fmt(".2f") if m in p_agg else "-" for m in ref_methods]]))
    if s["references"]["tasks_without_references"]:
        L += ["", "Tasks without committed reference rows (their reference cells are empty): "
              + ", ".join(s["references"]["tasks_without_references"])]
    L += ["", "## Files", "", "- `TASK/report.md` per task (its runs, a rollout figure), "
          "`scores.csv` (one row per run), `summary.json`"]
    L += [f"- `{Path(p).relative_to(cfg.out)}`" for p in s["files"]["figures"]]
    L += ["", f"Wall time of this call: {s['wall_time_s']:.0f} s on {s['ran_on']} "
          f"({s['runs_reused']} of {s['runs']} runs reused).", ""]
    return "\n".join(L)


# ---------------------------------------------------------------------------- dacph eval
def load_policy(run: Path) -> Any:
    """The reported policy of a finished score run: the controller made again by its factory,
    or a learner's pickled policy (policy.pkl)."""
    cfg = ScoreRun.from_dict(rd.read_config(Path(run)))
    if cfg.kind == "controller":
        kind, obj = mt.make_method(mt.parse_spec(cfg.spec), cfg.task)
        return obj
    path = Path(run) / POLICY_FILE
    if not path.is_file():
        note = rd.read_json(Path(run) / rd.SUMMARY).get("policy_file_note", "")
        raise rd.RunDirError(f"{run}: the learner's policy was not saved ({note or 'no '}"
                             f"{POLICY_FILE}); it cannot be evaluated again")
    with open(path, "rb") as f:
        return pickle.load(f)


def evaluate_score_run(run: Path, *, env_overrides: dict[str, Any], episodes: int | None,
                       out: Path | None, record: int) -> tuple[dict[str, Any], Path]:
    """``dacph eval RUN`` of a score run: its policy (``load_policy``) under the public
    contract on the evaluation states, as ``experiments.protocols.evaluate.evaluate_run``."""
    from experiments.protocols.evaluate import check_eval_overrides, eval_folder  # noqa: PLC0415

    run = rd.require_run_dir(Path(run))
    if not rd.is_finished(run):
        raise rd.RunDirError(f"{run} has not finished (no {rd.SUMMARY}); run `dacph score` "
                             f"again to finish it")
    cfg = ScoreRun.from_dict(rd.read_config(run))
    check_eval_overrides(env_overrides)
    n = cfg.eval_episodes if episodes is None else episodes
    env = ev.make_env(cfg.task, "dac", env_overrides)
    policy = mt.CheckedPolicy(load_policy(run), method=cfg.method, task=cfg.task,
                              action_space=env.action_space)
    rolls, oracle, env = ev.evaluate_policy(cfg.task, "dac", policy, episodes=n,
                                            env_kwargs=env_overrides, keep_traces=record)
    folder = eval_folder(run, out, env_overrides, None if episodes is None else n)
    write_csv(folder / rd.EVAL, ev.eval_rows(cfg.method, rolls, oracle))
    summary = {"task": cfg.task, "task_id": cfg.task_id, "method": cfg.method,
               "seed": cfg.seed, "spec": cfg.spec, "checkpoint_episode": None,
               "run": str(run), "overrides": env_overrides, **ev.eval_summary(rolls, oracle),
               "eval_seeds": ev.eval_seeds(n)}
    if record:
        written, why = ev.save_recordings(folder / rd.ROLLOUTS, env, rolls, prefix=cfg.method)
        summary["rollouts"] = [str(Path(p).relative_to(folder)) for p in written]
        if why:
            summary["rollouts_note"] = why
    write_json(folder / rd.SUMMARY, summary)
    return summary, folder


def main() -> None:
    import tyro  # noqa: PLC0415

    print(run_score(tyro.cli(ScoreConfig)))


if __name__ == "__main__":
    main()
