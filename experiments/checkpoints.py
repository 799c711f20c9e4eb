"""Checkpoints of a run directory (``RUN/checkpoints/ep_000010.pt`` ...): the last few are kept,
the newest one that loads is the resume point."""
from __future__ import annotations

import io
import re
import warnings
from pathlib import Path
from typing import Any

from experiments.files import atomic_write_bytes
from experiments.rundirs import CHECKPOINTS, RunDirError

_CKPT_RE = re.compile(r"^ep_(\d{6})\.pt$")


def atomic_torch_save(path: Path, obj: Any) -> None:
    import torch  # noqa: PLC0415 - torch loads on first use, not with the CLI

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())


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
