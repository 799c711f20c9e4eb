"""Run directories (DESIGN 5): layout, atomic files, checkpoints, reuse, and the worker pool.

    RUN/
      config.json        TrainConfig (everything needed to rerun or resume)
      provenance.json    what config.json does not pin: the resolved environment keywords
                         (the task design included), the package version and a source hash
      metrics.csv        one row per training episode (``episode`` = 1, 2, ...)
      eval.csv           one row per evaluation episode of the final policy (and the oracle's)
      summary.json       headline numbers: eval_cost_mean, oracle_cost_mean, cost_ratio, ...
      report.md          a short human summary
      figures/*.png      learning curve
      rollouts/*.rrd     Rerun recordings of the first evaluation episodes (if recording is available)
      checkpoints/ep_000010.pt ...   the last few checkpoints (the newest one is the resume point)

Every file is written to a temporary name in the same folder, flushed, fsync'ed and renamed, so a
run killed at any instant (SIGKILL included) leaves each file either complete or absent.
A run is *finished* when ``summary.json`` exists.

Reuse: :func:`run_state` says whether a run's place holds nothing, a finished run or an
interrupted one of the same configuration, made by the same code (its provenance); a run made
by other code or under another task design is refused unless the caller forces it. The worker
pool :func:`run_all` runs the job function it is handed on each configuration, on a process
pool here or on Ray
(``backend="ray"``, :mod:`experiments.ray_backend`); it knows nothing of training (the
protocols pass their own job, e.g. ``protocols.train.train_job``).
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import dataclasses
import fcntl
import functools
import hashlib
import importlib.metadata
import io
import json
import math
import multiprocessing as mp
import os
import re
import shutil
import socket
import statistics
import tempfile
import warnings
from datetime import datetime
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence


CONFIG = "config.json"
PROVENANCE = "provenance.json"
METRICS = "metrics.csv"
EVAL = "eval.csv"
SUMMARY = "summary.json"
REPORT = "report.md"
FIGURES = "figures"
ROLLOUTS = "rollouts"
CHECKPOINTS = "checkpoints"
#: written when a training session raised (the error, the last checkpoint): see run_state
FAILED = "failed.json"
_CKPT_RE = re.compile(r"^ep_(\d{6})\.pt$")


class RunDirError(ValueError):
    """A path that is not a usable run directory, or a checkpoint that cannot be used."""


# ---------------------------------------------------------------------------- atomic writes
def _umask() -> int:
    mask = os.umask(0)  # reading the umask means setting it; put it straight back
    os.umask(mask)
    return mask


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a run's files follow the umask
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def write_csv(path: Path, rows: list[dict[str, Any]], columns: Iterable[str] | None = None) -> None:
    """Write ``rows`` (dicts) as CSV; columns = ``columns`` or the union in first-seen order."""
    if columns is None:
        columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_value(row.get(k)) for k in columns})
    atomic_write_text(path, buf.getvalue())


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def training_falls(rows: list[dict[str, Any]]) -> int:
    """Falls over a run's training episodes (metrics.csv rows): the ``falls`` column (a
    ``fall=restart`` episode may hold several), else one per terminated episode."""
    return int(sum(int(r["falls"]) if r.get("falls") not in (None, "")
                   else int(r.get("terminated") in ("True", True)) for r in rows))


def csv_float(v) -> float:
    """A CSV cell as a float; nan when it is empty or not a number."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def atomic_torch_save(path: Path, obj: Any) -> None:
    import torch  # noqa: PLC0415 - torch loads on first use, not with the CLI

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(float(v))  # round-trips exactly (numpy 2 spells np.float64 'np.float64(x)')
    return v


def _json_default(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


# ---------------------------------------------------------------------------- naming
def run_name(task: str, method: str, seed: int, *, now: datetime | None = None) -> str:
    """``{task}__{method}__{seed}__{YYYYmmdd-HHMMSS}`` (CleanRL's convention)."""
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    return f"{task}__{method}__{seed}__{stamp}"


def set_aside_failed(run: Path) -> Path:
    """Rename the failed run ``run`` to ``run.failed-TIMESTAMP`` (kept for its error, in
    ``failed.json``) and say so; returns the new path."""
    aside = run.with_name(f"{run.name}.failed-{datetime.now():%Y%m%d-%H%M%S-%f}")
    run.rename(aside)
    try:
        error = read_json(aside / FAILED).get("error", "?")
    except RunDirError:
        error = "failed.json unreadable"
    warnings.warn(f"{run} held a failed run ({error}); "
                  f"moved it to {aside}", RuntimeWarning, stacklevel=3)
    return aside


def new_run_dir(out: Path, name: str) -> Path:
    """Create ``out/name``; refuses a non-empty existing folder (never mixes two runs)."""
    run = Path(out) / name
    if (run / FAILED).is_file():  # a failed run never blocks a new one: kept aside
        set_aside_failed(run)
    if run.exists() and any(run.iterdir()):
        raise RunDirError(f"run directory {run} already exists and is not empty; choose another "
                          f"--name or --out, or continue it with `dacph train --resume {run}`")
    for sub in ("", FIGURES, ROLLOUTS, CHECKPOINTS):
        (run / sub).mkdir(parents=True, exist_ok=True)
    return run


# ---------------------------------------------------------------------------- one process a run
#: the locks this process holds (lock file paths): ``run_lock`` and ``folder_lock`` are
#: reentrant within a process
_HELD: set[str] = set()
LOCKS = ".locks"
#: the lock file of a whole output folder (``folder_lock``); no run is named so
FOLDER_LOCK = "_folder.lock"


@contextlib.contextmanager
def run_lock(run: Path) -> Iterator[None]:
    """Hold the run directory ``run`` for this process while it trains or resumes it.

    An exclusive ``fcntl.flock`` on ``run.parent/.locks/NAME.lock`` (beside the run, so it can
    be taken before the run exists), released by the operating system when the process ends,
    however it ends: a killed worker's run can be resumed at once. A second process (a
    ``dacph train --resume`` of a run a suite is training) gets a RunDirError naming the holder
    instead of writing into the same files. Reentrant within a process. On a network
    filesystem the lock is only as good as its flock."""
    run = Path(run)
    with _exclusive(run.parent / LOCKS / f"{run.name}.lock", what=str(run),
                    doing="is being trained by another process", owner=""):
        yield


@contextlib.contextmanager
def folder_lock(out: Path, verb: str) -> Iterator[None]:
    """Hold the output folder ``out`` of a protocol (``verb``: suite, compare, ...) for this
    process, as ``run_lock`` holds a run: a second ``dacph suite`` (or any protocol) writing
    into the same folder is refused at its start, naming the holder, instead of training the
    runs the first has not reached and rewriting its reports beside it."""
    out = Path(out)
    new = not out.exists()
    with _exclusive(out / LOCKS / FOLDER_LOCK, what=str(out),
                    doing="is being written by another process", owner=f": dacph {verb}"):
        try:
            yield
        finally:  # a protocol that failed before writing (an unreachable Ray cluster) leaves
            # no folder behind: only the lock was in it, and this process made it. Removed
            # while the lock is still held, so that a second process starting now is refused
            # rather than taking a lock file that is about to be deleted under it.
            if new and out.is_dir() and [p.name for p in out.iterdir()] == [LOCKS] and \
                    [p.name for p in (out / LOCKS).iterdir()] == [FOLDER_LOCK]:
                shutil.rmtree(out, ignore_errors=True)


@contextlib.contextmanager
def _exclusive(path: Path, *, what: str, doing: str, owner: str) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    key = str(path.resolve())
    if key in _HELD:
        yield
        return
    f = open(path, "a+")  # noqa: SIM115 - held open for the lock's lifetime
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "a process that did not say its pid"
        f.close()
        raise RunDirError(f"{what} {doing} ({holder}); wait for it to end or stop it (its "
                          "runs resume)") from None
    except OSError as e:  # a filesystem without locks (ENOLCK): go on unguarded, and say so
        f.close()
        f = None
        warnings.warn(f"cannot lock {path} ({e}); {what} is written without the guard against "
                      "a second process writing it", stacklevel=4)
    try:
        if f is not None:
            f.seek(0)
            f.truncate()
            f.write(f"pid {os.getpid()} on {socket.gethostname()}{owner}")
            f.flush()
        _HELD.add(key)
        yield
    finally:
        _HELD.discard(key)
        if f is not None:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()


# ---------------------------------------------------------------------------- reading runs
def require_run_dir(path: Path) -> Path:
    """``path`` as a run directory, or a RunDirError saying why it is not one."""
    path = Path(path)
    if not path.exists():
        raise RunDirError(f"run directory {path} does not exist")
    if not path.is_dir():
        raise RunDirError(f"{path} is a file, not a run directory")
    if not (path / CONFIG).is_file():
        raise RunDirError(f"{path} is not a run directory: it has no {CONFIG} "
                          f"(expected the output folder of `dacph train`)")
    return path


def read_config(run: Path) -> dict[str, Any]:
    try:
        return json.loads((Path(run) / CONFIG).read_text())
    except json.JSONDecodeError as e:
        raise RunDirError(f"{Path(run) / CONFIG} is not valid JSON: {e}") from e


def read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise RunDirError(f"cannot read {path}: {e}") from e


def is_finished(run: Path) -> bool:
    return (Path(run) / SUMMARY).is_file()


def checkpoint_path(run: Path, episode: int) -> Path:
    return Path(run) / CHECKPOINTS / f"ep_{episode:06d}.pt"


def list_checkpoints(run: Path) -> list[tuple[int, Path]]:
    """(episode, path) of every checkpoint, oldest first."""
    folder = Path(run) / CHECKPOINTS
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CKPT_RE.match(p.name))]
    return sorted(found)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Load a checkpoint file, or raise RunDirError naming the file and what is wrong."""
    import torch  # noqa: PLC0415

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise RunDirError(f"checkpoint {path} is corrupt or unreadable ({type(e).__name__}: {e})"
                          ) from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != 1 or "episode" not in ckpt:
        raise RunDirError(f"checkpoint {path} is not a dacph checkpoint (format 1 dict with "
                          f"'episode'); got {type(ckpt).__name__}")
    return ckpt


def latest_checkpoint(run: Path) -> tuple[int, Path] | None:
    found = list_checkpoints(run)
    return found[-1] if found else None


def load_latest_checkpoint(run: Path) -> tuple[int, Path, dict[str, Any]] | None:
    """(episode, path, contents) of the newest checkpoint that loads; None if there is none.

    A newest file that is corrupt (a session killed while the disk was full, say) is skipped
    for the previous good one, with a warning naming both; if none loads, the newest's
    RunDirError is raised."""
    found = list_checkpoints(run)
    first_error = None
    for episode, path in reversed(found):
        try:
            ckpt = load_checkpoint(path)
        except RunDirError as e:
            first_error = first_error or e
            continue
        if first_error is not None:
            warnings.warn(f"{first_error}; using the previous good checkpoint {path.name} "
                          f"(episode {episode}) instead", RuntimeWarning, stacklevel=2)
        return episode, path, ckpt
    if first_error is not None:
        raise first_error
    return None


def prune_checkpoints(run: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` checkpoints."""
    for _, p in list_checkpoints(run)[:-keep] if keep > 0 else []:
        p.unlink(missing_ok=True)


def config_diff(saved: dict[str, Any], current: dict[str, Any], prefix: str = "", *,
                labels: tuple[str, str] = ("checkpoint", "run")) -> list[str]:
    """Human-readable differences between two (nested) config dicts, each value named by its
    side's label (``saved``'s first)."""
    out = []
    for k in sorted(set(saved) | set(current)):
        a, b = saved.get(k, "<missing>"), current.get(k, "<missing>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_diff(a, b, prefix=f"{prefix}{k}.", labels=labels)
        elif a != b:
            out.append(f"{prefix}{k}: {labels[0]} {a!r} vs {labels[1]} {b!r}")
    return out


# ---------------------------------------------------------------------------- reuse
#: config keys that do not change a run's results (ignored when reusing a run)
#: (task_sac says whether the task's SAC settings were put on ``sac``; ``sac`` itself, which
#: is compared, is what the run used)
_NOT_RESULT_KEYS = ("out", "name", "progress", "reuse_stale", "task_sac")
#: the project's code: a change in any of these files makes earlier runs stale
_SOURCE_DIRS = ("dacph", "envs", "agents", "experiments", "assets")


@functools.lru_cache(maxsize=1)
def source_hash(root: Path | None = None) -> str:
    """sha256 (16 hex digits) of the project's source files (*.py and the MJCF *.xml) under
    ``root`` (default: this checkout)."""
    root = Path(__file__).resolve().parents[1] if root is None else Path(root)
    h = hashlib.sha256()
    for d in _SOURCE_DIRS:
        for p in sorted((root / d).rglob("*")):
            if p.suffix in (".py", ".xml") and p.is_file():
                h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def code_provenance() -> dict[str, str]:
    """The package version and the source hash a run is made by."""
    try:
        version = importlib.metadata.version("dacph")
    except importlib.metadata.PackageNotFoundError:
        version = "not installed"
    return {"package_version": version, "source_hash": source_hash()}


def result_config(d: dict[str, Any]) -> dict[str, Any]:
    """A config dict without the keys that do not change a run's results."""
    return {k: v for k, v in d.items() if k not in _NOT_RESULT_KEYS}


def finished_runs(folder: Path) -> list[Path]:
    """The finished run directories anywhere under ``folder``: a compare's ``runs/``, a suite's
    ``TASK/runs/``, a hypotheses' ``runs/`` (a run is a folder of ``runs/`` with a config)."""
    return [f.parent for f in sorted(Path(folder).rglob(CONFIG))
            if f.parent.parent.name == "runs" and is_finished(f.parent)]


def same_runs(cfgs: Sequence[Any], folders: Sequence[Path]) -> dict[str, Path]:
    """Config name -> a finished run under ``folders`` (searched in order) with exactly that
    config's result keys (task, method, seed, budget, environment, SAC, protocol: everything
    but where it is written), for the configs (TrainConfigs) that have one."""
    index: dict[tuple, list[tuple[Path, dict[str, Any]]]] = {}
    for folder in folders:
        for run in finished_runs(folder):
            d = result_config(read_config(run))
            index.setdefault((d.get("task"), d.get("method"), d.get("seed")), []).append((run, d))
    found = {}
    for c in cfgs:
        want = result_config(c.to_dict())
        for run, d in index.get((want["task"], want["method"], want["seed"]), []):
            if not config_diff(d, want):
                found[c.name] = run
                break
    return found


def run_state(cfg, provenance: dict[str, Any] | None = None) -> str:
    """What ``cfg.out / cfg.name`` holds (``cfg``: a TrainConfig): ``"new"`` (nothing usable),
    ``"finished"`` or ``"interrupted"``. Raises RunDirError when it holds something else or
    another configuration's run (never mixes two runs), and when ``provenance`` (what the run
    would be made by now) differs from the run's own, unless ``cfg.reuse_stale``."""
    run = Path(cfg.out) / cfg.name
    if not run.exists():
        return "new"
    if not (run / CONFIG).is_file():
        if any(p.is_file() for p in run.rglob("*")):
            raise RunDirError(f"{run} exists but is not a run directory (no {CONFIG}); "
                              "move it away or choose another --out")
        return "new"  # only empty folders: a run killed before it wrote its config
    diff = config_diff(result_config(read_config(run)), result_config(cfg.to_dict()))
    if diff and (run / FAILED).is_file():  # a failed run never blocks a corrected rerun
        set_aside_failed(run)
        return "new"
    if diff:
        raise RunDirError(f"{run} holds a run with another configuration ("
                          + "; ".join(diff[:4]) + "); choose another --out or delete it")
    if provenance is not None and not getattr(cfg, "reuse_stale", False):
        saved = read_json(run / PROVENANCE) if (run / PROVENANCE).is_file() else {}
        # the provenance as its JSON file would hold it (tuples as lists), against the file
        now = json.loads(json.dumps(provenance, default=_json_default))
        stale = config_diff(saved, now, labels=("run", "now"))
        if stale:
            raise RunDirError(f"{run} was made by other code or under another task design ("
                              + "; ".join(stale[:4]) + "); rerun into another --out, delete "
                              "it, or pass --reuse-stale to use it anyway")
    return "finished" if is_finished(run) else "interrupted"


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


# ---------------------------------------------------------------------------- worker pool
#: what every worker imports before its first job (torch, TorchRL, MuJoCo, Pinocchio: about 9 s
#: of CPU on the 2-core machine), once per driver process in the forkserver. The protocols
#: import torch only where a run starts (so that the CLI parses without it): the SAC agent is
#: named here for the workers to have it loaded.
WORKER_PRELOAD = ["experiments.protocols.train", "experiments.evaluate", "envs",
                  "agents.sac.agent"]


def worker_context():
    """The multiprocessing context of the process pools: ``forkserver`` where the platform has
    it, its server importing WORKER_PRELOAD once so that each pool's workers fork with those
    modules loaded instead of importing them again (a ``spawn`` worker pays the imports itself,
    at every pool); ``spawn`` elsewhere. Neither forks the driver, whose threads (progress bars,
    Ray, torch) a fork would copy mid-flight."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(WORKER_PRELOAD)  # no effect once this process's server runs
    return ctx


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """The process pool every protocol runs its jobs on: ``workers`` processes of
    ``worker_context``, each set up by ``init_worker``."""
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=worker_context(),
                                  initializer=init_worker)


def init_worker() -> None:
    """One torch thread per worker; TorchRL's info logging off (it would break the progress bar)."""
    import logging  # noqa: PLC0415

    import torch  # noqa: PLC0415

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # only settable before the first parallel work of the process
        pass
    logging.getLogger("torchrl").setLevel(logging.WARNING)


def check_fields(cfg: Any, minimums: dict[str, int]) -> None:
    """Refuse a protocol config's bad whole-number fields and a ``--out`` that is a file,
    before anything is written: each field in ``minimums`` must be an int (not a bool) >= its
    minimum, or None where the field allows it (its default is None)."""
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    for name, low in minimums.items():
        v = getattr(cfg, name)
        if v is None and defaults.get(name) is None:
            continue
        check_whole(f"--{name.replace('_', '-')}", v, low)
    check_out_folder(getattr(cfg, "out", None))


def check_whole(flag: str, value: Any, low: int) -> None:
    """``value`` must be an int (not a bool) >= ``low``; else a ValueError naming ``flag``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{flag} must be a whole number >= {low}, got {value!r}")


def check_out_folder(out: Path | str | None) -> None:
    """An output folder may be missing (it is created), not a file."""
    if out is not None and Path(out).exists() and not Path(out).is_dir():
        raise ValueError(f"--out {out} is a file; it must be a folder (created if missing)")


def worker_count(workers: int | None, runs: int) -> int:
    """Parallel runs on this machine: ``workers`` (None: the CPU count), at most one per run."""
    return max(1, min(workers or os.cpu_count() or 1, runs))


#: the worker backends of :func:`run_all` (``--backend``)
BACKENDS = ("process", "ray")


class BackendError(ValueError):
    """A backend that cannot run: unknown, misconfigured, not installed or not reachable."""


def check_backend(backend: str, address: str | None) -> None:
    """Refuse a bad ``--backend`` / ``--address`` before anything runs or is written: an unknown
    backend, ``--address`` without Ray, Ray not installed, or an address that is not HOST:PORT
    (whether it answers is checked when :func:`run_all` connects, also before any run)."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r}; known backends: {', '.join(BACKENDS)}")
    if backend == "process":
        if address is not None:
            raise BackendError(f"--address {address} joins a Ray cluster and needs --backend ray; "
                               "the process backend runs on this machine only")
        return
    from experiments import ray_backend  # noqa: PLC0415

    ray_backend.require_ray()
    if address is not None:
        ray_backend.parse_address(address)


def plan_workers(backend: str, address: str | None, workers: int | None, runs: int
                 ) -> int | None:
    """How many runs go at a time on this machine (None on a Ray cluster: its size is not
    known before it is reached)."""
    return None if backend == "ray" and address is not None else worker_count(workers, runs)


def backend_description(backend: str, address: str | None, workers: int | None,
                        runs: int) -> str:
    """Where the runs ran, for the reports."""
    if backend == "ray" and address is not None:
        return f"the Ray cluster at {address} (one CPU per run)"
    n = worker_count(workers, runs)
    return f"a local Ray, {n} CPUs" if backend == "ray" else f"{n} worker processes"


class RunTally:
    """Progress bar, results and failures of :func:`run_all`, the same for every backend."""

    def __init__(self, cfgs: Sequence[Any], *, progress: bool, desc: str,
                 on_done: Callable[[int, dict[str, Any]], None] | None = None) -> None:
        from tqdm.auto import tqdm  # noqa: PLC0415

        self.cfgs = cfgs
        self.on_done = on_done
        self.results: dict[int, dict[str, Any]] = {}
        self.failed: list[str] = []
        # the bar counts the runs this call trains: a finished run that is read back (seconds)
        # leaves the total, so that it skews neither the rate nor the time left
        self.reused = 0
        self.bar = tqdm(total=len(cfgs), unit="run", desc=desc, disable=not progress,
                        dynamic_ncols=True)

    def _postfix(self, i: int, what: str = "") -> None:
        c = self.cfgs[i]
        self.bar.set_postfix_str(f"{c.task}/{c.method}/s{c.seed}{what}"
                                 + (f"; {self.reused} reused" if self.reused else ""),
                                 refresh=False)

    def done(self, i: int, run: str | Path, reused: bool, wall: float) -> None:
        self.results[i] = {"run": Path(run), "reused": reused, "wall_s": wall}
        if reused:
            self.reused += 1
            self.bar.total -= 1
            self._postfix(i, " (reused)")
            self.bar.refresh()
        else:
            self._postfix(i)
            self.bar.update(1)
        if self.on_done is not None:
            self.on_done(i, self.results[i])

    def fail(self, i: int, e: BaseException) -> None:
        c = self.cfgs[i]
        self.failed.append(f"{c.name}: {type(e).__name__}: {e}")
        self._postfix(i, " FAILED")
        self.bar.update(1)

    def close(self) -> None:
        if self.bar.total == 0 and self.reused:  # every run was read back: a full bar of them
            # (tqdm draws a total of 0 as no total at all, "0run")
            self.bar.total = self.bar.n = self.reused
            self.bar.bar_format = "{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}, all reused]"
            self.bar.refresh()
        self.bar.close()

    def outcome(self) -> list[dict[str, Any]]:
        """One dict per run in ``cfgs`` order, or every failure raised together."""
        if self.failed:
            raise RuntimeError(f"{len(self.failed)} of {len(self.cfgs)} runs failed (the others "
                               "are finished and will be reused):\n  " + "\n  ".join(self.failed))
        return [self.results[i] for i in range(len(self.cfgs))]


def run_all(cfgs: Sequence[Any], job: Callable[[dict[str, Any]], tuple[str, bool, float]], *,
            workers: int | None, progress: bool, desc: str = "compare",
            backend: str = "process", address: str | None = None,
            on_done: Callable[[int, dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run ``job(cfg.to_dict())`` for every config (a TrainConfig: ``to_dict``, ``name``,
    ``task``, ``method``, ``seed``); one dict per run, in ``cfgs`` order. ``job`` is a
    module-level function (the workers import it by name) that returns (run directory, reused?,
    wall seconds). ``on_done(i, result)`` is called in this process as each run ends well,
    while the others go on (the suite reports a task as soon as its runs are in); what it
    raises ends the whole call, as an interruption does.

    ``backend="process"``: a process pool (``process_pool``) of ``workers`` processes (default
    ``os.cpu_count()``) on this machine. ``backend="ray"``: one Ray task per run (one CPU each,
    retried from its checkpoint when its worker dies), on a local Ray of ``workers`` CPUs or,
    with ``address``, on that cluster (:mod:`experiments.ray_backend`).

    A failing run does not stop the others; after all have ended, the failures are raised
    together (the finished runs stay on disk, so the next compare reuses them)."""
    check_backend(backend, address)
    if backend == "ray":
        from experiments import ray_backend  # noqa: PLC0415

        return ray_backend.run_all(cfgs, job, workers=workers, progress=progress, desc=desc,
                                   address=address, on_done=on_done)
    workers = worker_count(workers, len(cfgs))
    tally = RunTally(cfgs, progress=progress, desc=desc, on_done=on_done)
    pool = process_pool(workers)
    restore = _sigterm_raises()
    try:
        futures = {pool.submit(job, c.to_dict()): i for i, c in enumerate(cfgs)}
        for fut in cf.as_completed(futures):
            i = futures[fut]
            try:
                run, reused, wall = fut.result()
            except Exception as e:  # noqa: BLE001 - reported below with the run's name
                tally.fail(i, e)
            else:
                tally.done(i, run, reused, wall)
    except BaseException:
        # interrupted (Ctrl-C) or broken pool: stop the workers now; runs are atomic and resume
        # (the processes first: shutdown forgets them, ``_processes`` becomes None)
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        restore()
        tally.close()
    pool.shutdown(wait=True)
    return tally.outcome()


def _sigterm_raises() -> Callable[[], None]:
    """Make SIGTERM (``kill PID``, a batch scheduler's stop) raise SystemExit in the pool's
    parent, so that the workers are terminated with it (by default the parent dies at once and
    its workers go on training as orphans); returns the function that puts the old handler
    back. A no-op outside the main thread, where signal handlers cannot be set."""
    import signal  # noqa: PLC0415
    import threading  # noqa: PLC0415

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(signum, frame):  # noqa: ARG001
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, stop)
    return lambda: signal.signal(signal.SIGTERM, old)
