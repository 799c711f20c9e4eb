"""Checks of a protocol's whole-number fields and output folder, made before anything runs or is
written (a bad value is a ValueError naming the flag and what it accepts)."""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any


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
