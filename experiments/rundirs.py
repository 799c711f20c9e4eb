"""Run directories (docs/design.md#interfaces): their layout, names, locks and reading.

    RUN/
      config.json        TrainConfig (everything needed to rerun or resume)
      provenance.json    what config.json does not pin: the resolved environment keywords
                         (the task design included), the package version, a source hash
                         and the task's versioned id (``task_id``)
      metrics.csv        one row per training episode (``episode`` = 1, 2, ...)
      eval.csv           one row per evaluation episode of the final policy (and the oracle's)
      summary.json       headline numbers: eval_cost_mean, oracle_cost_mean, cost_ratio, ...
      report.md          a short human summary
      figures/*.png      learning curve
      rollouts/*.rrd     Rerun recordings of the first evaluation episodes (if recording is available)
      checkpoints/ep_000010.pt ...   the last few checkpoints (the newest one is the resume point)

Every file is written atomically (:mod:`experiments.files`); a run is *finished* when
``summary.json`` exists. One process at a time trains a run (:func:`run_lock`) and writes a
protocol's output folder (:func:`folder_lock`). The rest of the toolkit: checkpoints in
:mod:`experiments.checkpoints`, provenance and reuse in :mod:`experiments.provenance`, the worker
pool in :mod:`experiments.pool`, the launcher every protocol starts its runs with in
:mod:`experiments.launch`.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import socket
import warnings
from datetime import datetime
from pathlib import Path
from typing import Any, Iterator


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


class RunDirError(ValueError):
    """A path that is not a usable run directory, or a checkpoint that cannot be used."""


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


def training_falls(rows: list[dict[str, Any]]) -> int:
    """Falls over a run's training episodes (metrics.csv rows): the ``falls`` column (a
    ``fall=restart`` episode may hold several), else one per terminated episode."""
    return int(sum(int(r["falls"]) if r.get("falls") not in (None, "")
                   else int(r.get("terminated") in ("True", True)) for r in rows))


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
