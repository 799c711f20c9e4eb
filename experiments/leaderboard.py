"""The committed reference leaderboard: the built-in methods' scores per task version, as data
files in ``leaderboard/`` (read by ``dacph score``, which never retrains them).

- ``leaderboard/learned.csv``: task_id, method, seed, cost_ratio: dac, e2e and residual on the
  full protocol (seeds 15-19, the task's budget and SAC, the policy selected on the validation
  states, the 50 evaluation states); cost_ratio = mean cost / the oracle's on the same states.
- ``leaderboard/references.csv``: task_id, eval_states, lhs_cost, oracle_cost: the two
  deterministic baselines' mean evaluation cost, recomputed by ``dacph leaderboard
  --references`` (and by a test).
- ``leaderboard/states/<task_id>.csv``: seed, lhs_cost, oracle_cost: the same two baselines'
  cost on each evaluation state (written with references.csv; a test recomputes a few states
  of every task against them, and their means against references.csv).
- ``leaderboard/provenance.json``: per file, where its numbers come from: the commits, the
  package versions and the command.
- ``leaderboard/baselines/<task>-<version>.json``: the tuned classical references ``pd`` and
  ``lqr`` (``experiments.references``): their per-state evaluation costs give their rows, and
  with lhs's and zero input's the anchored score's floor.
- ``leaderboard/optimum/<task>-<version>.csv``: the known-plant optimum's per-state costs, the
  anchored score's 1 (``experiments.anchored``); read when the table is made, so a task's
  file dropped there is in the next ``dacph leaderboard --write``.
- ``leaderboard/*/scores.csv`` (other folders): more methods in the columns task_id, method,
  seed, cost_ratio (or score), read where present.
- ``leaderboard/LEADERBOARD.md``: the table generated from them (``dacph leaderboard --write``).

Each row has its cost (cost_ratio x the oracle's cost in references.csv), the suite's
normalized score oracle cost / cost (1 = the oracle's cost, above 1 = cheaper), and where the
task has committed anchors the anchored score (floor - cost) / (floor - optimum) and the gap to
the optimum, cost / optimum - 1 (nan elsewhere). lhs, oracle, pd and lqr, which take no seed,
count once per reported seed.
"""
from __future__ import annotations

import csv
import importlib.metadata
import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1] / "leaderboard"
LEARNED = "learned.csv"
REFERENCES = "references.csv"
#: the folder of the per-state reference costs (one CSV per task version)
STATES = "states"
PROVENANCE = "provenance.json"
MARKDOWN = "LEADERBOARD.md"
#: the tuned classical references' folder, and the methods its files give rows of
BASELINES = "baselines"
TUNED = ("pd", "lqr")
#: the seeds the committed rows report (the suite's fresh seeds)
SEEDS = tuple(range(15, 20))
BUILT_IN = ("dac", "e2e", "residual", "lhs", "oracle")
#: the packages whose versions a provenance records
PACKAGES = ("dacph", "numpy", "mujoco", "pin", "gymnasium", "torch", "torchrl", "rliable")
#: within this many times the oracle's cost counts as "within target" (the suite's)
TARGET_RATIO = 1.2


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def references(root: Path = ROOT) -> dict[str, dict[str, float]]:
    """task_id -> {"lhs": cost, "oracle": cost, "eval_states": n}."""
    out = {}
    for r in _read_csv(Path(root) / REFERENCES):
        out[r["task_id"]] = {"lhs": float(r["lhs_cost"]), "oracle": float(r["oracle_cost"]),
                             "eval_states": int(r["eval_states"])}
    return out


def rows(root: Path = ROOT) -> list[dict[str, Any]]:
    """Every committed per-seed row: task_id, method, seed, cost_ratio, score, source (the file),
    the lhs and oracle rows made from references.csv (one per seed of ``SEEDS``)."""
    from experiments.anchored import score_rows  # noqa: PLC0415

    root = Path(root)
    out: list[dict[str, Any]] = []
    refs = references(root)

    def add(task_id, method, seed, ratio, source, cost=None):
        oracle = refs.get(task_id, {}).get("oracle", math.nan)
        out.append({"task_id": task_id, "method": method, "seed": int(seed),
                    "cost_ratio": ratio, "score": 1.0 / ratio if ratio > 0 else math.nan,
                    "cost": ratio * oracle if cost is None else cost, "oracle_cost": oracle,
                    "source": source})

    for r in _read_csv(root / LEARNED):
        add(r["task_id"], r["method"], r["seed"], float(r["cost_ratio"]), LEARNED)
    for task_id, ref in refs.items():
        for s in SEEDS:
            add(task_id, "lhs", s, ref["lhs"] / ref["oracle"], REFERENCES, ref["lhs"])
            add(task_id, "oracle", s, 1.0, REFERENCES, ref["oracle"])
    for path in sorted((root / BASELINES).glob("*.json")):
        base = json.loads(path.read_text())
        task_id = path.stem
        if task_id not in refs:
            continue
        for m in TUNED:
            if m in base["evaluation"]["mean"]:
                cost = float(base["evaluation"]["mean"][m])
                for s in SEEDS:
                    add(task_id, m, s, cost / refs[task_id]["oracle"],
                        str(path.relative_to(root)), cost)
    for path in sorted(root.glob("*/scores.csv")):
        extra = _read_csv(path)
        if not extra or not {"task_id", "method", "seed"} <= set(extra[0]):
            continue
        for r in extra:
            ratio = (float(r["cost_ratio"]) if r.get("cost_ratio") not in (None, "")
                     else 1.0 / float(r["score"]))
            add(r["task_id"], r["method"], r["seed"], ratio, str(path.relative_to(root)))
    current = _current_names()
    return [{k: v for k, v in r.items() if k != "task"}
            for r in score_rows([{**r, "task": current.get(r["task_id"], "")} for r in out],
                                cost_key="cost")]


def _current_names() -> dict[str, str]:
    """Current task id -> registry name (a retired id has no anchors)."""
    import envs  # noqa: PLC0415

    return {spec.id: name for name, spec in envs.TASKS.items()}


def methods_of(table: list[dict[str, Any]]) -> list[str]:
    """The methods of ``table`` in leaderboard order: the built-in ones, then the others."""
    seen = list(dict.fromkeys(r["method"] for r in table))
    return [m for m in BUILT_IN if m in seen] + [m for m in seen if m not in BUILT_IN]


def score_matrix(table: list[dict[str, Any]], method: str, task_ids: list[str],
                 key: str = "score") -> np.ndarray:
    """[runs, tasks] normalized scores (or ``key``: ``anchored_score``, ``gap_to_optimum``) of
    ``method`` (rliable's layout), runs by seed order; nan where a task has fewer runs."""
    cols = [[r[key] for r in sorted(table, key=lambda r: r["seed"])
             if r["method"] == method and r["task_id"] == t] for t in task_ids]
    n = max((len(c) for c in cols), default=0)
    return np.array([[c[i] if i < len(c) else math.nan for c in cols] for i in range(n)])


def provenance(root: Path = ROOT) -> dict[str, Any]:
    return json.loads((Path(root) / PROVENANCE).read_text())


def package_versions() -> dict[str, str]:
    out = {}
    for p in PACKAGES:
        try:
            out[p] = importlib.metadata.version(p)
        except importlib.metadata.PackageNotFoundError:
            out[p] = "not installed"
    return out


def git_commit() -> str:
    """This checkout's commit (with ``+dirty`` when files differ from it)."""
    here = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, check=True).stdout
        return head + ("+dirty" if dirty.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


# ---------------------------------------------------------------------------- references
def compute_references(tasks: list[str] | None = None, seeds: list[int] | None = None
                       ) -> dict[str, dict[str, Any]]:
    """task_id -> the lhs and oracle evaluation costs, computed now (each as one vector-env
    batch): their means ("lhs", "oracle"), "eval_states", and "states": {seed: {"lhs": cost,
    "oracle": cost}}. ``seeds``: these states instead of the task's evaluation states."""
    from agents import make_baseline  # noqa: PLC0415
    from experiments import evaluate as ev  # noqa: PLC0415

    table = ev.task_table()
    out = {}
    for t in tasks or list(table):
        states = list(seeds) if seeds is not None else ev.eval_seeds(ev.EVAL_EPISODES)
        per = {m: [r.metrics["cost"] for r in ev.evaluate(ev.make_env(t, m), make_baseline(m),
                                                           states)]
               for m in ("lhs", "oracle")}
        out[table[t].id] = {**{m: float(np.mean(c)) for m, c in per.items()},
                            "eval_states": len(states),
                            "states": {s: {m: float(per[m][i]) for m in per}
                                       for i, s in enumerate(states)}}
    return out


def reference_states(task_id: str, root: Path = ROOT) -> dict[int, dict[str, float]]:
    """The committed per-state lhs and oracle costs of ``task_id``: {seed: {"lhs", "oracle"}}."""
    path = Path(root) / STATES / f"{task_id}.csv"
    if not path.is_file():
        raise ValueError(f"{task_id} has no per-state reference costs ({path}): run `dacph "
                         f"leaderboard --references --write` and commit them")
    return {int(r["seed"]): {"lhs": float(r["lhs_cost"]), "oracle": float(r["oracle_cost"])}
            for r in _read_csv(path)}


def write_references(root: Path = ROOT) -> Path:
    """Recompute references.csv and states/ for every registered task and record their
    provenance."""
    from experiments.files import atomic_write_text  # noqa: PLC0415

    refs = compute_references()
    (Path(root) / STATES).mkdir(exist_ok=True)
    for t, r in refs.items():
        lines = ["seed,lhs_cost,oracle_cost"] + [
            f"{s},{c['lhs']!r},{c['oracle']!r}" for s, c in r["states"].items()]
        atomic_write_text(Path(root) / STATES / f"{t}.csv", "\n".join(lines) + "\n")
    lines = ["task_id,eval_states,lhs_cost,oracle_cost"]
    lines += [f"{t},{r['eval_states']},{r['lhs']!r},{r['oracle']!r}" for t, r in refs.items()]
    atomic_write_text(Path(root) / REFERENCES, "\n".join(lines) + "\n")
    prov = provenance(root) if (Path(root) / PROVENANCE).is_file() else {}
    what = ("lhs and oracle: evaluation cost on each task's evaluation states "
            "(experiments.evaluate.eval_seeds), as one vector-env batch; deterministic")
    for key, form in ((REFERENCES, "the mean over the states"),
                      (STATES + "/", "one file per task version, a row per state")):
        prov[key] = {"command": "dacph leaderboard --references",
                     "commit": git_commit(), "package_versions": package_versions(),
                     "what": f"{what}; {form}"}
    atomic_write_text(Path(root) / PROVENANCE, json.dumps(prov, indent=1) + "\n")
    return Path(root) / REFERENCES


def import_suite(folder: Path, root: Path = ROOT) -> Path:
    """learned.csv's rows of the tasks a finished ``dacph suite`` ran (its scores.csv: the
    learned methods' rows, by their versioned ids), with their provenance: this commit and
    package versions, and the suite's protocol (``make full`` runs it after the suite).

    A suite whose runs recorded another version of their task than the registry's (a suite
    run before a version bump) is refused. The suite's tasks replace their rows, and the rows
    of their retired versions (a task's numbers are the current version's; a retired
    version's stay reproducible at the commit ``envs.versions.RETIRED`` names); the other
    tasks' rows stay, with their provenance.
    Every ``learned.csv`` entry of provenance.json names the task ids it covers (``tasks``):
    a full suite's import leaves one entry, ``learned.csv``; a partial one adds
    ``learned.csv (ids)`` and takes its tasks out of the entries that had them (an entry
    ``learned.csv (ids)`` that keeps some is named by those)."""
    from envs.versions import split  # noqa: PLC0415
    from experiments import evaluate as ev  # noqa: PLC0415
    from experiments.files import atomic_write_text  # noqa: PLC0415

    folder = Path(folder)
    src = folder / "scores.csv"
    summary = folder / "summary.json"
    if not src.is_file() or not summary.is_file():
        raise ValueError(f"--from-suite {folder}: no finished dacph suite there (no scores.csv "
                         f"and summary.json)")
    s = json.loads(summary.read_text())
    if s.get("pending_tasks") or s.get("quick"):
        raise ValueError(f"--from-suite {folder}: the suite is partial or --quick "
                         f"(pending {s.get('pending_tasks')}, quick {s.get('quick')}); the "
                         f"leaderboard takes the full protocol only")
    table = ev.task_table()
    new = [f"{table[r['task']].id},{r['method']},{r['seed']},{float(r['cost_ratio'])!r}"
           for r in _read_csv(src) if r["method"] in ev.LEARNED_METHODS]
    ids = list(dict.fromkeys(line.split(",", 1)[0] for line in new))
    if not ids:
        raise ValueError(f"--from-suite {folder}: its scores.csv has no rows of "
                         f"{', '.join(ev.LEARNED_METHODS)}")
    # the code that made the runs, by the source hash each run recorded (the commit is the
    # checkout that imports them, which may be a later one), and the task version each ran
    runs = [json.loads(p.read_text()) for p in folder.glob("*/runs/*/provenance.json")]
    hashes = sorted({r.get("source_hash", "unknown") for r in runs})
    current = {t.name: t.id for t in table.values()}
    other = sorted({r["task_id"] for r in runs
                    if r.get("task_id") and r["task_id"] not in current.values()})
    if other:
        now = ", ".join(current.get(split(t)[0], "none") for t in other)
        raise ValueError(f"--from-suite {folder}: its runs ran {', '.join(other)}, not the "
                         f"registry's current version ({now}); train them again at the "
                         f"current version (docs/versions.md)")
    old = _read_csv(Path(root) / LEARNED) if (Path(root) / LEARNED).is_file() else []
    names = {split(t)[0] for t in ids}
    kept_rows = [r for r in old if split(r["task_id"])[0] not in names]
    kept = [f"{r['task_id']},{r['method']},{r['seed']},{r['cost_ratio']}" for r in kept_rows]
    kept_ids = {r["task_id"] for r in kept_rows}
    prov = provenance(root) if (Path(root) / PROVENANCE).is_file() else {}
    entry = {"source": f"dacph suite's scores.csv ({folder})",
             "command": "dacph leaderboard --from-suite DIR (make full)", "tasks": ids,
             "commit": git_commit(), "runs_source_hash": hashes,
             "package_versions": package_versions(),
             "seeds": s.get("seed_list"), "select": s.get("select")}
    for key in [k for k in prov if k == LEARNED or k.startswith(LEARNED + " (")]:
        entry_of = prov.pop(key)
        rest = [t for t in entry_of.get("tasks", []) if t in kept_ids]
        if rest:
            prov[key if key == LEARNED else f"{LEARNED} ({', '.join(rest)})"] = {
                **entry_of, "tasks": rest}
    prov[LEARNED if not kept else f"{LEARNED} ({', '.join(ids)})"] = entry
    # CSV's own line ends (RFC 4180, the csv module's), as the committed file has them
    atomic_write_text(Path(root) / LEARNED,
                      "\r\n".join(["task_id,method,seed,cost_ratio", *kept, *new]) + "\r\n")
    atomic_write_text(Path(root) / PROVENANCE, json.dumps(prov, indent=1) + "\n")
    return Path(root) / LEARNED


# ---------------------------------------------------------------------------- the table
def common_tasks(table: list[dict[str, Any]], task_ids: list[str], methods: list[str],
                 key: str = "score") -> list[str]:
    """The tasks of ``task_ids`` an aggregate over ``methods`` goes over: those on which every
    method has a finite ``key`` in ``table`` (so that every method is aggregated over the same
    tasks), or all of ``task_ids`` where there is no such task (a method without a row on
    every one is then left out of the aggregate)."""
    def has(m: str, t: str) -> bool:
        v = score_matrix(table, m, [t], key)
        return bool(v.size) and bool(np.isfinite(v).all())

    both = [t for t in task_ids if all(has(m, t) for m in methods)]
    return both or list(task_ids)


def anchored_estimates(table: list[dict[str, Any]], task_ids: list[str], methods: list[str], *,
                       reps: int = 2000) -> dict[str, dict[str, Any]]:
    """Per task id: ``anchors`` (experiments.anchored.Anchors, or None and ``why`` not), and
    per method the IQM [95 % CI] over its seeds of the anchored score (``score``) and of the
    gap to the optimum (``gap``); over the tasks with anchors, ``aggregate``: {"tasks",
    "score", "gap"} for the methods with a row on every one of them."""
    from experiments import stats  # noqa: PLC0415
    from experiments.anchored import anchors_or_why  # noqa: PLC0415

    current = _current_names()
    out: dict[str, dict[str, Any]] = {}
    for t in task_ids:
        a, why = anchors_or_why(current[t]) if t in current else (None, "a retired version")
        out[t] = {"anchors": a, "why": f"no anchored score: {why}", "score": {}, "gap": {}}
        if a is None:
            continue
        for key, name in (("anchored_score", "score"), ("gap_to_optimum", "gap")):
            cols = {m: score_matrix(table, m, [t], key) for m in methods}
            out[t][name] = stats.interval_estimates(
                {m: c for m, c in cols.items() if c.size and np.isfinite(c).any()}, reps=reps)
    done = common_tasks(table, [t for t in task_ids if out[t]["anchors"] is not None], methods,
                        "anchored_score")
    agg: dict[str, Any] = {"tasks": done, "score": {}, "gap": {}}
    for key, name in (("anchored_score", "score"), ("gap_to_optimum", "gap")):
        mats = {m: score_matrix(table, m, done, key) for m in methods} if done else {}
        agg[name] = stats.interval_estimates(
            {m: v for m, v in mats.items() if v.size and np.isfinite(v).all()}, reps=reps)
    out["aggregate"] = agg
    return out


def anchored_lines(est: dict[str, dict[str, Any]], task_ids: list[str], methods: list[str],
                   *, label=lambda t: t) -> list[str]:
    """The anchored-score table of ``anchored_estimates``: per task the floor, the optimum and
    per method ``score IQM [CI]<br>gap IQM [CI]``; a task without anchors says why in its
    row."""
    from experiments.report import md_row  # noqa: PLC0415

    L = [md_row(["task", "floor", "optimum", *methods]), "|---" * (len(methods) + 3) + "|"]
    for t in task_ids:
        e = est[t]
        a = e["anchors"]
        if a is None:
            L.append(md_row([label(t), e["why"], "-",
                             *["-" for _ in methods]]))
            continue
        L.append(md_row([label(t), f"{a.floor_method} {a.floor:.4g}", f"{a.optimum:.4g}",
                         *[f"{e['score'][m].fmt('.3g')}<br>gap {e['gap'][m].fmt('.3g')}"
                           if m in e["score"] else "-" for m in methods]]))
    agg = est["aggregate"]
    if agg["tasks"]:
        with_optimum = [t for t in task_ids if est[t]["anchors"] is not None]
        over = aggregate_over(agg["tasks"], with_optimum, "with an optimum")
        L.append(md_row([f"aggregate ({over})", "", "",
                         *[f"{agg['score'][m].fmt('.3g')}<br>gap {agg['gap'][m].fmt('.3g')}"
                           if m in agg["score"] else "-" for m in methods]]))
    return L


def aggregate_over(on: list[str], of: list[str], what: str = "") -> str:
    """An aggregate's label: "9 tasks" (with ``what``) when it goes over all of ``of``, else
    "9 of 13 tasks ..., those with a row of every method"."""
    tasks = f"task{'s' * (len(of) != 1)} {what}".strip()
    if len(on) == len(of):
        return f"{len(on)} {tasks}"
    return f"{len(on)} of {len(of)} {tasks}: those with a row of every method"


ANCHORED_TEXT = (
    "Anchored score = (floor - cost) / (floor - optimum), on the task's own evaluation cost: 0 "
    "at the floor (lhs, or zero input where lhs costs more), 1 at the known-plant optimum "
    "(trajectory optimization on the true plant, `leaderboard/optimum/`; docs/references.md); "
    "above 1 is cheaper than the optimum found. Cells: its IQM [95 % CI] over seeds, and "
    "below it the gap to the optimum, cost / optimum - 1 (0 = at the optimum), IQM [95 % CI].")


def markdown(root: Path = ROOT, *, reps: int = 2000) -> str:
    """LEADERBOARD.md: per task version and method, the anchored score and the gap to the
    optimum (IQM [95 % CI] over seeds) where the task has committed anchors, the task's reason
    where it has none; then the normalized score IQM [95 % CI] (and the seeds within 1.2x of
    the oracle's cost), each with its aggregate over tasks."""
    from experiments import stats  # noqa: PLC0415
    from experiments.report import md_row  # noqa: PLC0415

    table = rows(root)
    prov = provenance(root)
    task_ids = list(dict.fromkeys(r["task_id"] for r in table))
    methods = methods_of(table)
    mats = {m: score_matrix(table, m, task_ids) for m in methods}
    est = anchored_estimates(table, task_ids, methods, reps=reps)
    sources = sorted({r["source"] for r in table} - {LEARNED, REFERENCES})
    baselines = [x for x in sources if x.startswith(BASELINES + "/")]
    others = [x for x in sources if x not in baselines]
    L = ["# dacph reference leaderboard", "",
         "Generated by `dacph leaderboard --write` from the data files beside it "
         f"({LEARNED}, {REFERENCES}, {BASELINES}/<task>.json for pd and lqr, optimum/<task>.csv "
         "for the optimum" + "".join(f", {x}" for x in others) + f"; their provenance in "
         f"{PROVENANCE} and in each file). Seeds 15-19 (rliable's IQM and stratified "
         "bootstrap); lhs, oracle, pd and lqr take no seed. Score your own method beside "
         "these rows with `dacph score` (docs/your-method.md).", "",
         "## Anchored score and gap to the optimum", "", ANCHORED_TEXT, "",
         *anchored_lines(est, task_ids, methods), "",
         "## Normalized score (oracle cost / cost)", "",
         "How well the RHS map was learned rather than how well the task is done: 1 = the "
         "oracle's cost, above 1 = cheaper. IQM [95 % CI], and the seeds within "
         f"{TARGET_RATIO}x of the oracle's cost. RMS |u - u*| is not in these rows (learned.csv "
         "holds each run's cost / oracle only); `dacph score` and `dacph suite` report it per "
         "run.", "",
         md_row(["task", *methods]), "|---" * (len(methods) + 1) + "|"]
    for j, t in enumerate(task_ids):
        cells = []
        for m in methods:
            col = mats[m][:, j] if mats[m].size else np.array([])
            col = col[np.isfinite(col)]
            if not col.size:
                cells.append("-")
                continue
            e = stats.interval_estimates({m: col}, reps=reps)[m]
            k = int(np.sum(1.0 / col <= TARGET_RATIO))
            cells.append(f"{e.fmt('.3g')} ({k}/{col.size})")
        L.append(md_row([t, *cells]))
    on = common_tasks(table, task_ids, methods)
    cols = [task_ids.index(t) for t in on]
    full = [m for m in methods if mats[m].size and np.isfinite(mats[m][:, cols]).all()]
    agg = stats.interval_estimates({m: mats[m][:, cols] for m in full}, reps=reps)
    L.append(md_row([f"aggregate ({aggregate_over(on, task_ids)})",
                     *[agg[m].fmt(".3g") if m in agg else "-" for m in methods]]))
    L += ["", "## Provenance", ""]
    for name, p in prov.items():
        L.append(f"- `{name}`: " + "; ".join(
            f"{k}: {', '.join(map(str, v)) if isinstance(v, list) else v}" for k, v in p.items()
            if k not in ("package_versions", "check_iqm")))
        if p.get("package_versions"):
            L.append("  packages: " + ", ".join(f"{k} {v}" for k, v in
                                                p["package_versions"].items()))
    commits = _anchor_commits(est, task_ids)
    if commits:
        L.append("- the anchors (`baselines/`, `optimum/`): " + "; ".join(
            f"{t}: {c}" for t, c in commits.items()))
    return "\n".join(L) + "\n"


def _anchor_commits(est: dict[str, dict[str, Any]], task_ids: list[str]) -> dict[str, str]:
    """Per task with anchors, the commits its baselines and optimum files name."""
    from experiments.optimum import load_optimum  # noqa: PLC0415
    from experiments.references import load_baselines  # noqa: PLC0415

    out = {}
    for t in task_ids:
        a = est[t]["anchors"]
        if a is None:
            continue
        base = load_baselines(a.task)["provenance"].get("commit", "unknown")
        first = load_optimum(a.task)[0].get("provenance") or ""
        opt = next((p.split("=", 1)[1] for p in first.split("; ") if p.startswith("commit=")),
                   "unknown")
        out[t] = f"baselines {base[:12]}, optimum {opt[:12]}"
    return out


def main(write: bool = False, references_: bool = False, from_suite: Path | None = None) -> str:
    from experiments.files import atomic_write_text  # noqa: PLC0415

    if from_suite is not None:
        import_suite(from_suite)
    if references_:
        write_references()
    text = markdown()
    if write:
        atomic_write_text(ROOT / MARKDOWN, text)
    return text
