"""Where a training run's time goes, by task, against the update's compute limit.

    dacph bench-profile                      (every task; dac, seed 0, 4 episodes each)
    dacph bench-profile --tasks pendulum arm2-reach --episodes 6 --method e2e

Each task trains one run of the full protocol's shape (the task's SAC, validation curve, final
evaluation on the 50 states, checkpoints, reports) with fewer episodes (the first ones are
short: a policy that has not learned yet falls early), and its summary.json's
``profile_s`` says how the wall time divides: setup, action selection, env steps, updates (the
replay buffer and the SAC updates), validation, the oracle's reference, checkpoints, episode
ends, the final evaluation and reports. Process start is a fresh interpreter importing the
suite's libraries, timed once.

The update-FLOP limit is the run's gradient updates times the matmul FLOPs of one update
(experiments.bench_sac.update_flops) over the GFLOP/s that one thread reaches on the update's
largest product, measured in the same call. A full-budget run repeats the per-episode phases
over the task's own episodes and pays the fixed ones once: the table extrapolates to it from
the last profiled episode (metrics.csv's cumulative ``time_*_s`` and ``updates`` columns), a
full-length one once the run is past its first falls.
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

#: the phases of profile_s that repeat every episode (the rest are paid once per run)
PER_EPISODE = ("action", "env_step", "update", "validation", "checkpoint", "episode_end")
FIXED = ("setup", "oracle_reference", "final_evaluation", "reports")


def process_start_s() -> float:
    """Seconds for a fresh interpreter to import what a training process imports."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import torch, torchrl, mujoco, pinocchio, envs, "
                    "experiments.protocols.train"], check=True)
    return time.perf_counter() - t0


def profile_run(task: str, method: str, episodes: int, out: Path) -> dict:
    """Train one shortened run of ``task`` with the full protocol's shape; its summary."""
    from experiments.files import read_csv  # noqa: PLC0415
    from experiments.rundirs import METRICS, SUMMARY, read_json  # noqa: PLC0415
    from experiments.protocols.compare import CompareConfig  # noqa: PLC0415
    from experiments.protocols.train import train  # noqa: PLC0415

    cfg = CompareConfig(task=task, methods=(method,), seeds=1, episodes=episodes,
                        out=out / task).train_configs()[0]
    t0 = time.perf_counter()
    run = train(cfg)
    summary = read_json(run / SUMMARY)
    summary["wall_s"] = time.perf_counter() - t0
    summary["rows"] = read_csv(run / METRICS)
    summary["sac_config"] = cfg.sac
    return summary


def main(tasks: tuple[str, ...] = (), method: str = "dac", episodes: int = 8) -> None:
    import torch  # noqa: PLC0415

    from experiments import evaluate as ev  # noqa: PLC0415
    from experiments.bench_sac import matmul_gflops, update_flops  # noqa: PLC0415

    ev.check_method(method)
    if method not in ev.LEARNED_METHODS:
        raise ValueError(f"bench-profile profiles a learned method, got {method!r}; accepted: "
                         f"{ev.LEARNED_METHODS}")
    tasks = tuple(tasks) or tuple(ev.task_table())
    for t in tasks:
        ev.check_task(t)
    torch.set_num_threads(1)
    start = process_start_s()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in tasks:
            s = profile_run(task, method, episodes, Path(tmp))
            sac = s["sac_config"]
            env = ev.make_env(task, method)
            flop = update_flops(env.observation_space.shape[0], env.action_space.shape[0],
                                sac.hidden_sizes[0], sac.batch_size)
            gflops = matmul_gflops(sac.hidden_sizes[0], sac.batch_size, seconds=0.5)
            rows.append((task, s, flop, gflops))
    _print(rows, start, episodes, ev.task_table())


def _print(rows, start: float, episodes: int, table) -> None:
    from experiments.protocols.train import TIME_COLUMNS  # noqa: PLC0415

    t = Table(title=f"where a run's time goes ({episodes} episodes, full-protocol shape; process "
                    f"start {start:.1f} s)")
    cols = ("task", "wall s", *PER_EPISODE, *FIXED, "updates", "limit s", "run / limit",
            "full run / limit")
    for c in cols:
        t.add_column(c, justify="left" if c == "task" else "right")
    total_wall = total_limit = 0.0
    for task, s, flop, gflops in rows:
        prof, wall = s["profile_s"], s["wall_s"] + start
        updates = s["updates"]
        limit = updates * flop / (gflops * 1e9)
        fixed = sum(prof.get(k, 0.0) for k in FIXED) + start
        last, prev = s["rows"][-1], (s["rows"][-2] if len(s["rows"]) > 1 else {})
        step = lambda k: float(last[k]) - float(prev.get(k, 0.0))  # noqa: E731  (the last episode)
        per_ep = sum(step(k) for k in TIME_COLUMNS)
        more = max(table[task].episodes - s["episodes"], 0)
        full_wall = wall + more * per_ep
        full_limit = (updates + more * step("updates")) * flop / (gflops * 1e9)
        total_wall, total_limit = total_wall + full_wall, total_limit + full_limit
        t.add_row(task, f"{wall:.1f}", *(f"{100 * prof.get(k, 0.0) / wall:.0f}%" for k in PER_EPISODE),
                  *(f"{100 * prof.get(k, 0.0) / wall:.0f}%" for k in FIXED), str(updates),
                  f"{limit:.1f}", f"{wall / limit:.1f}x" if limit else "-",
                  f"{full_wall / full_limit:.1f}x" if full_limit else "-")
    c = Console(width=200)
    c.print(t)
    if total_limit:
        c.print(f"A suite of one run per task at each task's budget: about {total_wall / 60:.1f} "
                f"min of worker time against {total_limit / 60:.1f} min of update arithmetic "
                f"(the update-FLOP limit): {total_wall / total_limit:.1f}x.")

