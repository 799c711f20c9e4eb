"""SAC training throughput beside stable-baselines3's, in one run, with the same settings.

    dacph bench-sac [--steps 2000] [--sizes 64 256] [--compile]

For each network width h (batch size = h, as in the comparison people quote: 64x64 / batch 64
and 256x256 / batch 256), on one torch thread, UTD 1, no LayerNorm, on ``dacph/Pendulum-v1``
with the ``dac`` semantics, it trains for ``--steps`` environment steps (the first 100 with random
actions and no updates, for every library) and prints env steps/s of (``fall=none``, so that every episode runs its full length and
the step count is exact):

- this project's ``dacph train`` loop with the fast update (``sac.implementation=fast``, the
  default), and with TorchRL's SACLoss (``implementation=torchrl``, the reference);
- optionally the fast update under ``torch.compile`` (``--compile``);
- stable-baselines3's SAC (``pip install -e '.[bench]'``; skipped, and said so, without it).

It also prints the compute limit: the matmul FLOPs of one update over the GFLOP/s that
``torch.mm`` reaches on this machine's thread at the hidden layer's shape; and, with
``--seeds S`` (5 by default, 0: none), the total env steps/s of S runs one after another
against the same S seeds as one seed batch (experiments/protocols/batch.py), at 64x64 / batch
64 and 256x256 / batch 128.
"""
from __future__ import annotations

import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch
from rich.console import Console
from rich.table import Table

from agents import SACConfig
from experiments import evaluate as ev

TASK, METHOD, RANDOM_STEPS = "pendulum", "dac", 100
#: every episode runs its full length (no fall ends it), so the step count is exact
ENV = {"fall": "none"}


def _bench_config(hidden: int, steps: int, out: Path, *, seed: int = 0, batch: int | None = None,
                  implementation: str = "fast", compile: bool = False):
    from experiments.protocols.train import TrainConfig  # noqa: PLC0415

    batch = hidden if batch is None else batch
    sac = SACConfig(hidden_sizes=(hidden, hidden), batch_size=batch, utd_ratio=1.0,
                    critic_layer_norm=False, min_updates_per_episode=0,
                    init_random_frames=RANDOM_STEPS, buffer_size=max(steps, batch),
                    implementation=implementation, compile=compile)
    return TrainConfig(task=TASK, method=METHOD, seed=seed, episodes=steps // episode_steps(),
                       out=out, name=f"bench{seed}", sac=sac,
                       env=tuple(f"{k}={v}" for k, v in ENV.items()), eval_every=0,
                       eval_episodes=1, select="last", curve_eval_episodes=1,
                       checkpoint_every=0, record_episodes=0, progress=False)


def _trained(run: Path, steps: int) -> tuple[int, float]:
    """(env steps, training seconds) of a finished bench run."""
    from experiments import rundirs as rd  # noqa: PLC0415

    s = rd.read_json(run / rd.SUMMARY)
    if s["env_steps"] != steps:
        raise RuntimeError(f"the run took {s['env_steps']} env steps, not {steps}")
    return s["env_steps"], float(s["train_time_s"])


def project_steps_per_s(hidden: int, steps: int, *, implementation: str = "fast",
                        compile: bool = False) -> float:
    """Env steps/s of ``dacph train`` (training time only: no evaluation, no checkpoints)."""
    from experiments.protocols.train import train  # noqa: PLC0415

    with tempfile.TemporaryDirectory() as tmp:
        n, t = _trained(train(_bench_config(hidden, steps, Path(tmp), implementation=implementation,
                                            compile=compile)), steps)
    return n / t


def seed_batch_steps_per_s(hidden: int, batch: int, steps: int, seeds: int
                           ) -> tuple[float, float]:
    """Total env steps/s of ``seeds`` runs of ``steps`` env steps each: trained one after
    another (``dacph train``, the sequential path), and as one seed batch
    (experiments/protocols/batch.py); training time only."""
    from experiments.protocols.batch import train_batch  # noqa: PLC0415
    from experiments.protocols.train import train  # noqa: PLC0415

    with tempfile.TemporaryDirectory() as tmp:
        cfgs = [_bench_config(hidden, steps, Path(tmp) / "one", seed=s, batch=batch)
                for s in range(seeds)]
        alone = [_trained(train(c), steps) for c in cfgs]
        together = [_trained(r, steps) for r in train_batch(
            [replace(c, out=Path(tmp) / "batch") for c in cfgs])]
    rate = lambda runs: sum(n for n, _ in runs) / sum(t for _, t in runs)  # noqa: E731
    return rate(alone), rate(together)


def episode_steps() -> int:
    env = ev.make_env(TASK, METHOD, ENV)
    n = int(env.unwrapped.max_steps)
    env.close()
    return n


def sb3_steps_per_s(hidden: int, steps: int) -> float | None:
    """Env steps/s of stable-baselines3's SAC with the same settings (None: not installed)."""
    try:
        from stable_baselines3 import SAC  # noqa: PLC0415
    except ImportError:
        return None
    env = ev.make_env(TASK, METHOD, ENV)
    model = SAC("MlpPolicy", env, learning_starts=RANDOM_STEPS, batch_size=hidden, train_freq=1,
                gradient_steps=1, buffer_size=max(steps, hidden), device="cpu", seed=0,
                verbose=0, policy_kwargs={"net_arch": [hidden, hidden]})
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def update_flops(obs_dim: int, act_dim: int, hidden: int, batch: int) -> float:
    """Matmul FLOPs of one SAC update (2 B in out per linear layer and pass).

    Actor: forward on s' and on s, backward (input and weight gradients) on s: 4 F_actor.
    Critics, each of two: target forward on s'; forward and full backward on (s, a) for the
    critic loss; forward and input-gradient backward on (s, a~) for the actor loss: 6 F_critic.
    """
    def f(sizes):
        return sum(2 * batch * i * o for i, o in zip(sizes[:-1], sizes[1:]))
    f_actor = f([obs_dim, hidden, hidden, 2 * act_dim])
    f_critic = f([obs_dim + act_dim, hidden, hidden, 1])
    return 4 * f_actor + 2 * 6 * f_critic


def matmul_gflops(hidden: int, batch: int, *, seconds: float = 1.0) -> float:
    """GFLOP/s of [batch, hidden] @ [hidden, hidden] on this thread (best of 5 bursts)."""
    a, b = torch.randn(batch, hidden), torch.randn(hidden, hidden)
    flop = 2 * batch * hidden * hidden
    for _ in range(20):
        torch.mm(a, b)
    n = max(int(seconds * 1e9 / 5 / flop * 50), 10)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            torch.mm(a, b)
        best = min(best, (time.perf_counter() - t0) / n)
    return flop / best / 1e9


#: the seed-batch rows: (width, batch size) with the --quick protocols' 64x64 / 64 and the
#: default SAC's 256x256 / 128
BATCH_ROWS = ((64, 64), (256, 128))


def main(steps: int = 2000, sizes: tuple[int, ...] = (64, 256), compile: bool = False,
         seeds: int = 5) -> None:
    if steps <= RANDOM_STEPS:
        raise ValueError(f"steps must exceed the {RANDOM_STEPS} random steps, got {steps}")
    if not sizes or any(h < 1 for h in sizes):
        raise ValueError(f"sizes must be positive widths, got {sizes}")
    if seeds < 0 or seeds == 1:
        raise ValueError(f"seeds must be 0 (no seed-batch rows) or >= 2, got {seeds}")
    n_ep = episode_steps()
    steps = max(n_ep, steps // n_ep * n_ep)  # whole episodes
    torch.set_num_threads(1)
    console = Console()
    env = ev.make_env(TASK, METHOD)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    env.close()
    table = Table(title=f"SAC env steps/s on {TASK} ({METHOD}), 1 thread, UTD 1, batch = width, "
                        f"no LayerNorm, {steps} steps ({RANDOM_STEPS} random), fall=none")
    for col in ("network", "dacph fast", "dacph torchrl", *(["dacph compiled"] if compile else []),
                "SB3", "fast / SB3", "update GFLOP", "mm GFLOP/s", "limit steps/s", "fast / limit"):
        table.add_column(col, justify="right")
    notes = []
    for h in sizes:
        console.print(f"[dim]width {h}: dacph fast ...[/dim]")
        fast = project_steps_per_s(h, steps)
        console.print(f"[dim]width {h}: dacph torchrl ...[/dim]")
        ref = project_steps_per_s(h, steps, implementation="torchrl")
        comp = None
        if compile:
            console.print(f"[dim]width {h}: dacph compiled ...[/dim]")
            comp = project_steps_per_s(h, steps, compile=True)
        console.print(f"[dim]width {h}: stable-baselines3 ...[/dim]")
        sb3 = sb3_steps_per_s(h, steps)
        if sb3 is None:
            notes.append("stable-baselines3 is not installed: pip install -e '.[bench]'")
        flop = update_flops(obs_dim, act_dim, h, h)
        gflops = matmul_gflops(h, h)
        limit = gflops * 1e9 / flop
        table.add_row(f"{h}x{h} / {h}", f"{fast:.0f}", f"{ref:.0f}",
                      *([f"{comp:.0f}"] if compile else []),
                      "-" if sb3 is None else f"{sb3:.0f}",
                      "-" if sb3 is None else f"{fast / sb3:.2f}x", f"{flop / 1e9:.3f}",
                      f"{gflops:.0f}", f"{limit:.0f}", f"{fast / limit:.0%}")
    console.print(table)
    if seeds:
        batch_table = Table(title=f"{seeds} seeds: total env steps/s of {seeds} runs one after "
                                  f"another and of one seed batch, {steps} steps each, same "
                                  "settings otherwise")
        for col in ("network", f"{seeds} single runs", "seed batch", "batch / single"):
            batch_table.add_column(col, justify="right")
        for h, b in BATCH_ROWS:
            console.print(f"[dim]width {h}, batch {b}: {seeds} single runs and a seed "
                          "batch ...[/dim]")
            one, many = seed_batch_steps_per_s(h, b, steps, seeds)
            batch_table.add_row(f"{h}x{h} / {b}", f"{one:.0f}", f"{many:.0f}",
                                f"{many / one:.2f}x")
        console.print(batch_table)
    for n in dict.fromkeys(notes):
        console.print(n, markup=False)  # a note may hold brackets: .[bench]
    console.print("limit steps/s = mm GFLOP/s / update GFLOP: the update's matmuls alone at the "
                  "measured matmul speed (no env step, no elementwise work).")


if __name__ == "__main__":
    main()
