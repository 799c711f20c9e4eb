"""What made a run (its provenance: package version, source hash, resolved environment) and
whether a run's place can be reused: :func:`run_state` says whether it holds nothing, a finished
run or an interrupted one of the same configuration, made by the same code; a run made by other
code or under another task design is refused unless the caller forces it (``reuse_stale``)."""
from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
from pathlib import Path
from typing import Any, Sequence

from experiments.files import json_default
from experiments.rundirs import (CONFIG, FAILED, PROVENANCE, RunDirError, config_diff,
                                 is_finished, read_config, read_json, set_aside_failed)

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
    diff = config_diff(result_config(read_config(run)), result_config(cfg.to_dict()),
                       labels=("the run there", "this command"))
    if diff and (run / FAILED).is_file():  # a failed run never blocks a corrected rerun
        set_aside_failed(run)
        return "new"
    if diff:
        raise RunDirError(f"{run} holds a run with another configuration ("
                          + "; ".join(diff[:4]) + "); choose another --out or delete it")
    if provenance is not None and not getattr(cfg, "reuse_stale", False):
        saved = read_json(run / PROVENANCE) if (run / PROVENANCE).is_file() else {}
        # the provenance as its JSON file would hold it (tuples as lists), against the file
        now = json.loads(json.dumps(provenance, default=json_default))
        stale = config_diff(saved, now, labels=("run", "now"))
        if stale:
            raise RunDirError(f"{run} was made by other code or under another task design ("
                              + "; ".join(stale[:4]) + "); rerun into another --out, delete "
                              "it, or pass --reuse-stale to use it anyway")
    return "finished" if is_finished(run) else "interrupted"
