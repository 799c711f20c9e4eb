"""Run directories (DESIGN 5): layout, atomic files, checkpoints, and the errors users see.

    RUN/
      config.json        TrainConfig (everything needed to rerun or resume)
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
"""
from __future__ import annotations

import csv
import io
import json
import os
import re
import tempfile
from datetime import datetime
from pathlib import Path
from typing import Any, Iterable

import torch

CONFIG = "config.json"
METRICS = "metrics.csv"
EVAL = "eval.csv"
SUMMARY = "summary.json"
REPORT = "report.md"
FIGURES = "figures"
ROLLOUTS = "rollouts"
CHECKPOINTS = "checkpoints"
_CKPT_RE = re.compile(r"^ep_(\d{6})\.pt$")


class RunDirError(ValueError):
    """A path that is not a usable run directory, or a checkpoint that cannot be used."""


# ---------------------------------------------------------------------------- atomic writes
def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder + fsync + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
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


def atomic_torch_save(path: Path, obj: Any) -> None:
    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


def _csv_value(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # round-trips exactly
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


def new_run_dir(out: Path, name: str) -> Path:
    """Create ``out/name``; refuses a non-empty existing folder (never mixes two runs)."""
    run = Path(out) / name
    if run.exists() and any(run.iterdir()):
        raise RunDirError(f"run directory {run} already exists and is not empty; choose another "
                          f"--name or --out, or continue it with `dacph train --resume {run}`")
    for sub in ("", FIGURES, ROLLOUTS, CHECKPOINTS):
        (run / sub).mkdir(parents=True, exist_ok=True)
    return run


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


def prune_checkpoints(run: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` checkpoints."""
    for _, p in list_checkpoints(run)[:-keep] if keep > 0 else []:
        p.unlink(missing_ok=True)


def config_diff(saved: dict[str, Any], current: dict[str, Any], prefix: str = "") -> list[str]:
    """Human-readable differences between two (nested) config dicts."""
    out = []
    for k in sorted(set(saved) | set(current)):
        a, b = saved.get(k, "<missing>"), current.get(k, "<missing>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_diff(a, b, prefix=f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}: checkpoint {a!r} vs run {b!r}")
    return out


# ---------------------------------------------------------------------------- figures, report
def write_learning_curve(run: Path, rows: list[dict[str, Any]], *, title: str,
                         threshold: float) -> Path:
    """figures/learning_curve.png: training cost and evaluation cost ratio per episode."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    ep = [r["episode"] for r in rows]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a1.plot(ep, [max(r["cost"], 1e-9) for r in rows], ".-", label="training episode cost")
    ev = [(r["episode"], r["eval_cost"], r["oracle_cost"]) for r in rows
          if r.get("eval_cost") is not None]
    if ev:
        a1.plot([e for e, _, _ in ev], [c for _, c, _ in ev], "o-", label="eval cost")
        a1.plot([e for e, _, _ in ev], [o for _, _, o in ev], "k--", label="oracle (eval states)")
        a2.plot([e for e, _, _ in ev], [c / o if o else float("nan") for _, c, o in ev], "o-")
    a2.axhline(threshold, color="g", ls=":", label=f"{threshold:g} x oracle")
    a2.axhline(1.0, color="k", ls="--", lw=0.8)
    a1.set_yscale("log")
    a2.set_yscale("log")
    a1.set_ylabel("cost = -return")
    a2.set_ylabel("eval cost / oracle cost")
    a2.set_xlabel("training episode")
    a1.legend(fontsize=8)
    a2.legend(fontsize=8)
    a1.set_title(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    path = Path(run) / FIGURES / "learning_curve.png"
    atomic_write_bytes(path, buf.getvalue())
    return path


def write_report(run: Path, summary: dict[str, Any]) -> None:
    """report.md: what was run and the headline numbers, in a few lines."""
    s = summary
    lines = [
        f"# {s['task']} / {s['method']} / seed {s['seed']}",
        "",
        f"- training: {s['episodes']} episodes, {s.get('env_steps', '?')} env steps, "
        f"{s.get('train_time_s', float('nan')):.1f} s training "
        f"({s.get('train_steps_per_s', float('nan')):.0f} steps/s incl. updates), "
        f"{s.get('eval_time_s', float('nan')):.1f} s learning-curve evaluation",
        f"- environment keywords: `{json.dumps(s.get('env_kwargs', {}))}` "
        f"(fall handling: `{s.get('env_kwargs', {}).get('fall', 'env default (terminate)')}`, "
        f"reward: `{s.get('env_kwargs', {}).get('reward', 'env default (state)')}`)",
        f"- evaluation: {s['eval_episodes']} fixed initial states (reset seeds "
        f"{s.get('eval_seeds', '?')}), deterministic policy",
        f"- **cost ratio {s['cost_ratio']:.3f}** (eval cost {s['eval_cost_mean']:.2f} vs "
        f"oracle {s['oracle_cost_mean']:.2f}); RMS |u - u*| {s.get('eval_rms_u_minus_oracle_mean', float('nan')):.3f} N.m",
        "- note: under the state reward the oracle u* is not optimal (it pays torque the reward "
        "penalizes), so a ratio below 1 is possible; under the port reward it is the optimum.",
    ]
    if s.get("episodes_to_threshold") is not None or "threshold" in s:
        lines.append(f"- first episode within {s.get('threshold', 1.1):g} x oracle: "
                     f"{s.get('episodes_to_threshold')}; relapses above "
                     f"{s.get('relapse_ratio', 1.5):g} x afterwards: {s.get('relapses')}")
    lines += ["", "Figures: `figures/learning_curve.png`. Per-episode numbers: `metrics.csv`, "
              "`eval.csv`."]
    atomic_write_text(Path(run) / REPORT, "\n".join(lines) + "\n")
