"""Deterministic evaluation on fixed initial states, and the DESIGN 7 metrics per episode.

Evaluation steps the raw Gymnasium environment (so every ``info`` key is at hand) with a policy
``act(obs, info) -> action``. The evaluation states are ``reset(seed=EVAL_SEED_BASE + i)``,
i = 0..n-1: the same for every method, run and seed, and disjoint from the training resets
(drawn from [2**20, 2**31)). Baselines (``lhs``, ``oracle``) run on the ``method="dac"`` env.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from agents.policy import Policy

EVAL_SEED_BASE = 10_000
LEARNED_METHODS = ("dac", "e2e", "residual")
BASELINE_METHODS = ("lhs", "oracle")
ALL_METHODS = LEARNED_METHODS + BASELINE_METHODS
#: the threshold of "reached the oracle's cost": eval cost <= SUCCESS_RATIO * oracle cost
SUCCESS_RATIO = 1.10


def eval_seeds(n: int) -> list[int]:
    """Reset seeds of the ``n`` fixed evaluation states."""
    return [EVAL_SEED_BASE + i for i in range(n)]


# ---------------------------------------------------------------------------- environments
def task_table() -> dict[str, Any]:
    """``envs.TASKS``: task name -> ``envs.TaskSpec``."""
    import envs  # registers the ids

    return envs.TASKS


def env_method(method: str) -> str:
    """The environment semantics a method runs on (baselines drive the ``dac`` env)."""
    check_method(method)
    return "dac" if method in BASELINE_METHODS else method


def check_method(method: str) -> None:
    if method not in ALL_METHODS:
        raise ValueError(f"unknown method {method!r}; known methods: {', '.join(ALL_METHODS)}")


def check_task(task: str) -> None:
    tasks = task_table()
    if task not in tasks:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(tasks)}")


def make_env(task: str, method: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """``gymnasium.make`` of ``task`` with the method's semantics and extra keywords."""
    check_task(task)
    spec = task_table()[task]
    return gym.make(spec.env_id, **spec.env_kwargs({**(env_kwargs or {}), "method": env_method(method)}))


# ---------------------------------------------------------------------------- metrics
def episode_metrics(rewards: list[float], infos: list[dict[str, Any]], *, terminated: bool,
                    control_period: float) -> dict[str, Any]:
    """DESIGN 7 metrics of one episode from its per-step rewards and post-step infos.

    cost: the task's evaluation cost (the sum of ``info["cost"]``: the task's own state cost and
    boundary charges, whatever reward the policy was trained on); return: the training reward's.
    rmse_eq: sqrt(mean_t |e_q|^2) (rad); steady_state_error: mean |e_q| over the last 10 % of
    steps (rad); rms_e_pi: sqrt(mean_t |Pi - Pi_c|^2) (N.m); rms_u_minus_oracle:
    sqrt(mean_t |u - u*|^2) (N.m); control_energy: sum_t |u|^2 Ts (N^2.m^2.s);
    soft_zone_fraction: share of steps in the soft-constraint zone; hard_violation: the episode
    ended by a fall past the hard limit; diverged: the simulation diverged.
    """
    T = len(rewards)
    ret = float(np.sum(rewards))
    sq = lambda key: np.array([float(np.sum(np.square(i[key]))) for i in infos])  # noqa: E731
    e_q2 = sq("e_q")
    tail = max(1, math.ceil(0.1 * T))
    diverged = bool(infos[-1].get("diverged", False)) if infos else False
    u_err = [float(np.sum(np.square(np.asarray(i["u"]) - np.asarray(i["u_oracle"])))) for i in infos]
    return {
        "return": ret,
        "cost": float(sum(float(i["cost"]) for i in infos)),
        "length": T,
        "rmse_eq": float(np.sqrt(e_q2.mean())),
        "steady_state_error": float(np.sqrt(e_q2[-tail:]).mean()),
        "rms_e_pi": float(np.sqrt(sq("e_pi").mean())),
        "rms_u_minus_oracle": float(np.sqrt(np.mean(u_err))),
        "control_energy": float(sq("u").sum() * control_period),
        "soft_zone_fraction": float(np.mean([bool(i["soft_violation"]) for i in infos])),
        "hard_violation": bool(terminated and not diverged),
        "terminated": bool(terminated),
        "diverged": diverged,
    }


@dataclass
class Rollout:
    """One evaluation episode: metrics plus what a recording needs."""

    seed: int
    metrics: dict[str, Any]
    qpos: np.ndarray | None = None      # [T+1, nq]
    times: np.ndarray | None = None     # [T+1] s
    infos: list[dict[str, Any]] = field(default_factory=list)
    reset_info: dict[str, Any] | None = None


def run_episode(env: gym.Env, policy: Policy, *, seed: int, keep_trace: bool = False) -> Rollout:
    """One deterministic episode of ``policy`` from ``reset(seed=seed)``."""
    obs, info = env.reset(seed=seed)
    reset_info = info
    rewards, infos, qpos, times = [], [], [info["qpos"]], [info["time"]]
    terminated = truncated = False
    while not (terminated or truncated):
        obs, r, terminated, truncated, info = env.step(policy.act(obs, info))
        rewards.append(float(r))
        infos.append(info)
        if keep_trace:
            qpos.append(info["qpos"])
            times.append(info["time"])
    metrics = episode_metrics(rewards, infos, terminated=terminated,
                              control_period=float(env.unwrapped.control_period))
    if not keep_trace:
        return Rollout(seed, metrics)
    return Rollout(seed, metrics, np.asarray(qpos, float), np.asarray(times, float), infos,
                   reset_info)


def evaluate(env: gym.Env, policy: Policy, seeds: list[int], *, keep_traces: int = 0,
             on_episode: Callable[[int], None] | None = None) -> list[Rollout]:
    """``run_episode`` on each seed; the first ``keep_traces`` keep their trajectories."""
    out = []
    for i, s in enumerate(seeds):
        out.append(run_episode(env, policy, seed=s, keep_trace=i < keep_traces))
        if on_episode is not None:
            on_episode(i)
    return out


def mean_cost(rollouts: list[Rollout]) -> float:
    return float(np.mean([r.metrics["cost"] for r in rollouts]))


def summarize(rollouts: list[Rollout], prefix: str = "") -> dict[str, float]:
    """Mean of every numeric metric, as ``{prefix}{metric}_mean``, plus the cost's std."""
    keys = [k for k, v in rollouts[0].metrics.items() if isinstance(v, (int, float, bool))]
    out = {f"{prefix}{k}_mean": float(np.mean([float(r.metrics[k]) for r in rollouts])) for k in keys}
    out[f"{prefix}cost_std"] = float(np.std([r.metrics["cost"] for r in rollouts]))
    return out


def cost_ratio(cost: float, oracle_cost: float) -> float:
    """cost / oracle cost. Both are the task's evaluation cost, a sum of positive state costs
    over episodes that start away from the target, so the oracle's is never about zero; a
    ratio over a cost below 1e-9 is refused (nan) rather than printed as a huge number."""
    if not oracle_cost > 1e-9:
        return math.nan
    return cost / oracle_cost


# ---------------------------------------------------------------------------- learning curves
def learning_stats(curve: list[tuple[int, float]], *, threshold: float = SUCCESS_RATIO,
                   relapse_ratio: float = 1.5) -> dict[str, Any]:
    """From (episode, eval cost ratio) pairs of a learning curve:

    - ``episodes_to_threshold``: first episode evaluated within ``threshold`` x the oracle;
    - ``relapses``: later evaluations above ``relapse_ratio`` x the oracle (falling back);
    - ``settled_episode``: first episode within ``threshold`` after which no evaluation relapses
      (the "reached and stayed" episode; None if the curve never settles);
    - ``final_cost_ratio``, ``max_ratio_after_threshold``, ``evals_above_threshold_after``.
    """
    first = next((ep for ep, r in curve if r <= threshold), None)
    after = [r for ep, r in curve if first is not None and ep > first]
    settled = None
    for i, (ep, r) in enumerate(curve):
        if r <= threshold and all(later <= relapse_ratio for _, later in curve[i + 1:]):
            settled = ep
            break
    return {
        "episodes_to_threshold": first,
        "settled_episode": settled,
        "threshold": threshold,
        "final_cost_ratio": curve[-1][1] if curve else None,
        "max_ratio_after_threshold": max(after) if after else None,
        "evals_above_threshold_after": sum(r > threshold for r in after),
        "relapses": sum(r > relapse_ratio for r in after),
        "relapse_ratio": relapse_ratio,
    }


# ---------------------------------------------------------------------------- a run's evaluation
def evaluate_policy(task: str, method: str, policy: Policy, *, episodes: int,
                    env_kwargs: dict[str, Any] | None = None, keep_traces: int = 0,
                    ) -> tuple[list[Rollout], list[Rollout], gym.Env]:
    """``policy`` and the oracle on the same ``episodes`` evaluation states.

    Returns (policy rollouts, oracle rollouts, the policy's env, for recordings)."""
    env = make_env(task, method, env_kwargs)
    oracle_env = make_env(task, "oracle", env_kwargs)
    seeds = eval_seeds(episodes)
    from agents import make_baseline  # noqa: PLC0415

    rolls = evaluate(env, policy, seeds, keep_traces=keep_traces)
    oracle = rolls if method == "oracle" else evaluate(oracle_env, make_baseline("oracle"), seeds)
    return rolls, oracle, env


def eval_rows(method: str, rolls: list[Rollout], oracle: list[Rollout]) -> list[dict[str, Any]]:
    """eval.csv rows: the policy's episodes, then the oracle's on the same states."""
    rows = []
    for name, rs in ((method, rolls), ("oracle", oracle)):
        for i, r in enumerate(rs):
            rows.append({"policy": name, "index": i, "seed": r.seed, **r.metrics})
    return rows


def eval_summary(rolls: list[Rollout], oracle: list[Rollout]) -> dict[str, Any]:
    """The headline numbers: eval_cost_mean, oracle_cost_mean, cost_ratio, and metric means."""
    cost, oracle_cost = mean_cost(rolls), mean_cost(oracle)
    return {"eval_episodes": len(rolls), "eval_cost_mean": cost, "oracle_cost_mean": oracle_cost,
            "cost_ratio": cost_ratio(cost, oracle_cost), **summarize(rolls, "eval_"),
            **summarize(oracle, "oracle_")}


def save_recordings(folder, env: gym.Env, rolls: list[Rollout], *, prefix: str
                    ) -> tuple[list[str], str | None]:
    """Save the traced rollouts as Rerun ``.rrd`` files if ``experiments.recording`` exists.

    Returns (paths written, why nothing or not everything was written). A failing recording is
    reported, never raised: it must not cost a finished training run.
    """
    traced = [r for r in rolls if r.qpos is not None]
    if not traced:
        return [], None
    try:
        from experiments.recording import save_rollout  # noqa: PLC0415
    except ImportError as e:
        return [], f"experiments.recording unavailable ({e})"
    from pathlib import Path  # noqa: PLC0415

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    try:
        for i, r in enumerate(traced):
            path = folder / f"{prefix}_eval{i:02d}_seed{r.seed}.rrd"
            tmp = path.with_name(f".tmp_{path.name}")
            save_rollout(tmp, env.unwrapped.mj_model, qpos=r.qpos, times=r.times, infos=r.infos,
                         episode=i, reset_info=r.reset_info)
            tmp.replace(path)
            written.append(str(path))
    except Exception as e:  # noqa: BLE001
        return written, f"save_rollout failed: {type(e).__name__}: {e}"
    return written, None


def learning_table(summaries: list[dict[str, Any]], *, by_episode: int = 15) -> str:
    """A plain-text table, one row per run summary, and how many runs settled within
    ``SUCCESS_RATIO`` x the oracle by ``by_episode`` (see ``learning_stats``)."""
    head = (f"{'task':<9} {'method':<8} {'seed':>4} {'first<=1.1x':>11} {'settled':>7} "
            f"{'relapses':>8} {'max after':>9} {'final':>6} {'steps/s':>7} {'train s':>7}")
    lines = [head, "-" * len(head)]
    ok = 0

    def fmt(v: Any, d: int = 2) -> str:
        return "-" if v is None else f"{v:.{d}f}" if isinstance(v, float) else str(v)

    for s in summaries:
        settled = s.get("settled_episode")
        ok += settled is not None and settled <= by_episode
        lines.append(f"{s['task']:<9} {s['method']:<8} {s['seed']:>4} "
                     f"{fmt(s.get('episodes_to_threshold')):>11} {fmt(settled):>7} "
                     f"{fmt(s.get('relapses')):>8} {fmt(s.get('max_ratio_after_threshold')):>9} "
                     f"{fmt(s.get('cost_ratio')):>6} {fmt(s.get('train_steps_per_s'), 0):>7} "
                     f"{fmt(s.get('train_time_s'), 0):>7}")
    lines.append(f"{ok}/{len(summaries)} runs settled within {SUCCESS_RATIO:g}x of the oracle's "
                 f"evaluation cost by episode {by_episode} (settled: reached it and never above "
                 f"1.5x afterwards). 'final': cost ratio of the final evaluation on "
                 f"{summaries[0].get('eval_episodes', '?') if summaries else '?'} states.")
    return "\n".join(lines)
