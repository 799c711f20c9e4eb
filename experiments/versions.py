"""Fingerprints of the task definitions, against the committed table ``envs/task_versions.json``.

A task's fingerprint is a sha256 over the parts of its definition that move its published
numbers (docs/versions.md), each hashed on its own so a mismatch names what changed:

- ``design``: the Gymnasium id and the registry's keywords (design, training-only, per method);
- ``asset``: the bytes of the MJCF model the plant simulates (the generated chain's XML too);
- ``plant``: what the built environment resolves the keywords to: friction, input range,
  control period, episode length, fall handling and limits, training reward;
- ``cost``: the evaluation cost's weights and the boundary cost charged after a fall;
- ``states``: the evaluation and validation seeds and counts, and the training reset stream;
- ``budget``: the training budget (episodes);
- ``sac``: the SAC settings every learned method runs the task with (the defaults and the
  task's own).

``python -m experiments.versions`` prints the table as it is now; ``--write`` writes it (after a
version bump, docs/versions.md).
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from experiments.files import json_default

#: the committed table: task id (name-vN) -> {"fingerprint": ..., "parts": {part: hash}}
TABLE = Path(__file__).resolve().parents[1] / "envs" / "task_versions.json"
PARTS = ("design", "asset", "plant", "cost", "states", "budget", "sac")


def _hash(obj: Any) -> str:
    data = obj if isinstance(obj, bytes) else json.dumps(
        obj, sort_keys=True, default=json_default).encode()
    return hashlib.sha256(data).hexdigest()[:16]


def task_parts(name: str) -> dict[str, str]:
    """The hash of each part (``PARTS``) of the task ``name``'s definition."""
    import dataclasses  # noqa: PLC0415

    from agents import SACConfig  # noqa: PLC0415
    from experiments import evaluate as ev  # noqa: PLC0415
    from experiments.protocols.train import TRAIN_RESET_STREAM, TrainConfig  # noqa: PLC0415

    spec = ev.task_table()[name]
    env = ev.make_env(name, "dac").unwrapped
    train_env = ev.make_env(name, "dac", training=True).unwrapped
    task = env.task
    plant = {
        "friction": dataclasses.asdict(env.base_friction),
        "action": [env.action_space.low.tolist(), env.action_space.high.tolist()],
        "control_period": float(env.control_period), "max_steps": int(env.max_steps),
        "fall": [task.fall, train_env.task.fall], "reward": train_env.task.reward_mode,
        "observation": list(env.observation_space.shape),
    }
    states = {"eval_seed_base": ev.EVAL_SEED_BASE, "eval_episodes": ev.EVAL_EPISODES,
              "validation_seed_base": ev.VALIDATION_SEED_BASE,
              "validation_episodes": TrainConfig().curve_eval_episodes,
              "train_reset_stream": TRAIN_RESET_STREAM}
    cost = {"weights": task.W.as_list(), "boundary": float(task.boundary_cost())}
    out = {
        "design": _hash({"env_id": spec.env_id, "kwargs": spec.kwargs,
                         "training": spec.training, "methods": spec.methods}),
        "asset": _hash(Path(env.loop.cfg.model_path).read_bytes()),
        "plant": _hash(plant), "cost": _hash(cost), "states": _hash(states),
        "budget": _hash(spec.episodes),
        "sac": _hash(ev.task_sac(name, SACConfig()).to_dict()),
    }
    env.close()
    train_env.close()
    return out


def fingerprint(parts: dict[str, str]) -> str:
    """One hash of every part's."""
    return _hash([parts[p] for p in PARTS])


def current_table() -> dict[str, dict[str, Any]]:
    """Task id -> its fingerprint and parts, for every registered task, now."""
    from experiments import evaluate as ev  # noqa: PLC0415

    out = {}
    for name, spec in ev.task_table().items():
        parts = task_parts(name)
        out[spec.id] = {"fingerprint": fingerprint(parts), "parts": parts}
    return out


def committed_table(path: Path = TABLE) -> dict[str, dict[str, Any]]:
    return json.loads(Path(path).read_text()) if Path(path).is_file() else {}


def check(name: str, committed: dict[str, dict[str, Any]] | None = None) -> str | None:
    """None when the task ``name``'s fingerprint is the one committed for its version; else
    what changed and what the developer has to do."""
    from experiments import evaluate as ev  # noqa: PLC0415

    spec = ev.task_table()[name]
    committed = committed_table() if committed is None else committed
    parts = task_parts(name)
    todo = (f"bump its version in envs/registry.py (TaskSpec(..., version={spec.version + 1})), "
            f"list {spec.id} in envs/versions.py RETIRED with the commit that last produced "
            f"its results, regenerate its leaderboard files (make full, then `dacph "
            f"leaderboard --write`) and record the new fingerprint with `python -m "
            f"experiments.versions --write` (docs/versions.md)")
    if spec.id not in committed:
        return (f"task {spec.id} has no committed fingerprint in {TABLE.name}: a new task or "
                f"version; record it with `python -m experiments.versions --write` and commit "
                f"{TABLE.relative_to(TABLE.parents[1])}")
    want = committed[spec.id]
    if fingerprint(parts) == want["fingerprint"]:
        return None
    changed = [p for p in PARTS if parts[p] != want.get("parts", {}).get(p)]
    return (f"task {spec.id}'s definition changed without a version bump (changed: "
            f"{', '.join(changed)}; fingerprint {fingerprint(parts)}, committed "
            f"{want['fingerprint']}). Published numbers are versioned: {todo}. If the change "
            f"moves no result (a refactoring that keeps every number), record the fingerprint "
            f"alone with `python -m experiments.versions --write` and say why in the commit")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv not in ([], ["--write"]):
        print(f"usage: python -m experiments.versions [--write]; got {argv}", file=sys.stderr)
        return 2
    from envs.versions import RETIRED  # noqa: PLC0415

    # a retired version keeps the fingerprint committed for it; the registered ones are now's
    table = {**{k: v for k, v in committed_table().items() if k in RETIRED}, **current_table()}
    text = json.dumps(table, indent=1, sort_keys=True) + "\n"
    if argv == ["--write"]:
        from experiments.files import atomic_write_text  # noqa: PLC0415

        atomic_write_text(TABLE, text)
        print(f"wrote {TABLE} ({len(table)} task versions)")
    else:
        print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
