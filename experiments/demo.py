"""Closed-loop demo: every system under MuJoCo with the LHS law and (a) the oracle RHS,
(b) u = B^+ Pi_c (friction ignored). Prints final error, RMS |Pi - Pi_c| and settling time.

    python -m experiments.demo          (or: dacph demo)
"""
from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table
from tqdm import tqdm

import envs  # noqa: F401 - registers the ids

#: (label, Gymnasium id, keywords) of the demo systems: the plain ids with their state reward
#: (the registered tasks add designs for learning); Coulomb friction makes (b) visibly stall.
DEMO_SYSTEMS = (
    ("pendulum (paper)", "dacph/Pendulum-v1", {}),
    ("pendulum + Coulomb 0.5", "dacph/Pendulum-v1", {"friction": {"coulomb": 0.5}}),
    ("cart-pole (LQR)", "dacph/CartPole-v1", {}),
    ("arm2 reach", "dacph/Arm2-v1", {}),
    ("arm2 track", "dacph/Arm2-v1", {"task": "track"}),
    ("chain n=5", "dacph/ArmN-v1", {"n_links": 5}),
    ("chain n=10", "dacph/ArmN-v1", {"n_links": 10}),
)
BASELINES = {"oracle": "next_u_oracle", "lhs": "next_u_lhs"}


@dataclass
class DemoRow:
    system: str
    rhs: str
    final_error: float  # max |e_q| at the end, rad or m
    rms_e_pi: float  # RMS |Pi - Pi_c| over the episode, N.m or N
    settling_time: float  # s until max |e_q| stays below the band (nan if never)
    ret: float


def settling_time(errors: np.ndarray, dt: float, band: float) -> float:
    """First time after which errors stay below band; nan if they never do."""
    outside = np.flatnonzero(errors >= band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == errors.size - 1:
        return float("nan")
    return float((outside[-1] + 1) * dt)


def run_episode(env_id: str, kwargs: dict, rhs: str, seed: int = 0):
    """One episode; returns (initial |e_q|, |e_q| per step, |e_pi| per step, return, Ts)."""
    env = gym.make(env_id, **kwargs)
    _, info = env.reset(seed=seed)
    e0 = max(np.abs(info["e_q"]).max(), 1e-3)
    errs, e_pi, ret = [], [], 0.0
    while True:
        _, r, term, trunc, info = env.step(info[BASELINES[rhs]])
        ret += r
        errs.append(np.abs(info["e_q"]).max())
        e_pi.append(np.linalg.norm(info["e_pi"]))
        if term or trunc:
            break
    return e0, np.array(errs), np.array(e_pi), ret, env.unwrapped.control_period


def run_demo(seed: int = 0, *, systems=DEMO_SYSTEMS, progress: bool = True) -> list[DemoRow]:
    rows = []
    jobs = [(s, b) for s in systems for b in BASELINES]
    for (label, task, kwargs), rhs in tqdm(jobs, desc="closed-loop demo", disable=not progress):
        e0, errs, e_pi, ret, dt = run_episode(task, kwargs, rhs, seed)
        band = max(0.02 * e0, 1e-3)
        rows.append(DemoRow(label, rhs, float(errs[-1]), float(np.sqrt(np.mean(e_pi**2))),
                            settling_time(errs, dt, band), ret))
    return rows


def print_table(rows: list[DemoRow], console: Console | None = None) -> None:
    table = Table(title="LHS law under MuJoCo: oracle RHS vs u = B^+ Pi_c (friction ignored)")
    for col in ("system", "RHS", "final |e_q|", "RMS |Pi - Pi_c|", "settling (2 %)", "return"):
        table.add_column(col, justify="left" if col in ("system", "RHS") else "right")
    for r in rows:
        settle = "never" if np.isnan(r.settling_time) else f"{r.settling_time:.2f} s"
        table.add_row(r.system, r.rhs, f"{r.final_error:.2e}", f"{r.rms_e_pi:.3g}", settle, f"{r.ret:.1f}")
    (console or Console()).print(table)


def main() -> None:
    print_table(run_demo())


if __name__ == "__main__":
    main()
