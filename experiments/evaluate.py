"""Deterministic evaluation on fixed initial states, and the metrics per episode
(docs/design.md#metrics).

Evaluation steps the raw Gymnasium environment (so every ``info`` key is at hand) with a policy
``act(obs, info) -> action``. The evaluation states are ``reset(seed=EVAL_SEED_BASE + i)``,
i = 0..n-1: the same for every method, run and seed, and disjoint from the training resets
(drawn from [2**20, 2**31)). Baselines (``lhs``, ``oracle``) run on the ``method="dac"`` env.

By default the states run as one batch: a vector env (``envs.make_vec``) with one row per
state, each row reset with its own seed (the single env's initial state, friction draw and
target), the policy called once per step on the [N, obs_dim] batch (``agents.policy.act_batch``:
per row for a policy that takes no batch), and a row's episode over at its own fall or time
limit, exactly as one after another (``batched=False``). The numbers are the sequential ones
(tests/experiments/test_batched_eval.py): for the baselines and any policy called per row to
rounding (costs bit for bit; the vector env's batched Pinocchio calls move a few metrics by
1e-15 relative). A SAC network rounds a batch's float32 matmul differently from one row's (an
ulp of the action), and a rollout carries that on: costs agree to a few 1e-6 relative or
better. Episodes kept with their trajectories (``keep_traces``, for recordings and figures) run
on the single env one after another.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable

import gymnasium as gym
import numpy as np

from agents.policy import Policy, act_batch

if TYPE_CHECKING:
    from agents.sac import SACConfig
    from envs import DACVectorEnv

EVAL_SEED_BASE = 10_000
#: the number of evaluation states of a run's final evaluation and of the registry's reference
#: costs. 50, not 10: where a fall is possible one fall is about 8x on a 10-state mean, and the
#: first 10 states misstated the tasks (cartpole's oracle 1.67 on 10 states, 3.89 on 50;
#: chain5-reach's falls of learned policies came from states 2 and 8 alone, where the oracle
#: itself swings to 1.8 rad of the 2.36 rad limit). 50 states of the arms take about 15 s.
EVAL_EPISODES = 50
LEARNED_METHODS = ("dac", "e2e", "residual")
BASELINE_METHODS = ("lhs", "oracle")
#: the classical references, tuned once per task (agents/references.py, experiments/references.py)
REFERENCE_METHODS = ("pd", "lqr")
ALL_METHODS = LEARNED_METHODS + BASELINE_METHODS + REFERENCE_METHODS
#: the methods that learn nothing and are deterministic: one run per task stands for every seed
FIXED_METHODS = BASELINE_METHODS + REFERENCE_METHODS
#: the threshold of "reached the oracle's cost": eval cost <= SUCCESS_RATIO * oracle cost
SUCCESS_RATIO = 1.10


def eval_seeds(n: int) -> list[int]:
    """Reset seeds of the ``n`` fixed evaluation (test) states."""
    return [EVAL_SEED_BASE + i for i in range(n)]


#: the learning curve's states: validation states, disjoint from the evaluation (test) states
#: and the training resets, so that a policy selected on them is scored on states it was not
#: chosen on
VALIDATION_SEED_BASE = 20_000


def validation_seeds(n: int) -> list[int]:
    """Reset seeds of the ``n`` fixed validation states (learning curve, policy selection)."""
    return [VALIDATION_SEED_BASE + i for i in range(n)]


# ---------------------------------------------------------------------------- environments
def task_table() -> dict[str, Any]:
    """``envs.TASKS``: task name -> ``envs.TaskSpec``."""
    import envs  # registers the ids

    return envs.TASKS


def task_sac(task: str, sac: "SACConfig") -> "SACConfig":
    """``sac`` with the task's own SAC settings (``TaskSpec.sac``, ``dacph list``) on the fields
    it leaves at ``SACConfig()``'s defaults, so a setting a user gives explicitly wins. One
    SACConfig per task, the same for every learned method (docs/design.md#methods)."""
    from agents.sac import SACConfig  # noqa: PLC0415

    check_task(task)
    default = SACConfig()
    own = {k: v for k, v in task_table()[task].sac.items()
           if getattr(sac, k) == getattr(default, k)}
    return replace(sac, **own) if own else sac


def env_method(method: str) -> str:
    """The environment semantics a method runs on (baselines and references drive the ``dac``
    env)."""
    check_method(method)
    return "dac" if method in BASELINE_METHODS + REFERENCE_METHODS else method


def check_method(method: str) -> None:
    if method not in ALL_METHODS:
        raise ValueError(f"unknown method {method!r}; known methods: {', '.join(ALL_METHODS)}")


def check_task(task: str) -> None:
    tasks = task_table()
    if task not in tasks:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(tasks)}")


def make_env(task: str, method: str, env_kwargs: dict[str, Any] | None = None, *,
             training: bool = False) -> gym.Env:
    """``gymnasium.make`` of ``task`` with the method's semantics and extra keywords;
    ``training``: the task's training episodes (its training-only keywords too)."""
    kw = resolved_env_kwargs(task, method, env_kwargs, training=training)  # checks the task
    return gym.make(task_table()[task].env_id, **kw)


#: environment keywords that are training aids (H4's excitation and R^PE): training episodes
#: get them, evaluation episodes never do
TRAINING_AIDS = ("excitation", "pe_weight", "pe_window")


def resolved_env_kwargs(task: str, method: str, env_kwargs: dict[str, Any] | None = None, *,
                        training: bool = False) -> dict[str, Any]:
    """Every keyword ``make_env`` passes to ``gymnasium.make``: the task's design (with its
    training-only keywords if ``training``), the extra keywords and the method's semantics."""
    check_task(task)
    from envs import KEYWORDS  # noqa: PLC0415 (envs registers the Gymnasium ids on import)
    unknown = sorted(set(env_kwargs or {}) - set(KEYWORDS))
    if unknown:
        raise ValueError(f"unknown environment keyword{'s' if len(unknown) > 1 else ''} "
                         f"{', '.join(unknown)}; accepted: {', '.join(KEYWORDS)}")
    kw = {**(env_kwargs or {}), "method": env_method(method)}
    if not training:  # excitation and R^PE shape training only; every evaluation runs without
        for k in TRAINING_AIDS:
            kw.pop(k, None)
    if method in BASELINE_METHODS + REFERENCE_METHODS and "gain_schedule" in kw:  # the references run on the
        kw["gains"] = kw.pop("gain_schedule")[0]  # schedule's first design, fixed
        kw.pop("switch_penalty", None)
    if kw["method"] != "residual":  # the residual's own keyword: a residual run's oracle and
        kw.pop("residual_scale", None)  # lhs references run without it (train refuses it else)
    return task_table()[task].env_kwargs(kw, training=training)


# ---------------------------------------------------------------------------- metrics
def episode_metrics(rewards: list[float], infos: list[dict[str, Any]], *, terminated: bool,
                    control_period: float) -> dict[str, Any]:
    """The metrics of one episode (docs/design.md#metrics) from its per-step rewards and
    post-step infos.

    cost: the task's evaluation cost (the sum of ``info["cost"]``: the task's own state cost and
    boundary charges, whatever reward the policy was trained on); return: the training reward's.
    rmse_eq: sqrt(mean_t |e_q|^2) (rad); steady_state_error: mean |e_q| over the last 10 % of
    steps (rad); rms_e_pi: sqrt(mean_t |Pi - Pi_c|^2) (N.m); rms_u_minus_oracle:
    sqrt(mean_t |u - u*|^2) (N.m); control_energy: sum_t |u|^2 Ts (N^2.m^2.s);
    soft_zone_fraction: share of steps in the soft-constraint zone; hard_violation: the episode
    ended by a fall past the hard limit; diverged: the simulation diverged. With
    ``shield='cbf'`` also: shield_violation_steps (steps past shield_limit),
    shield_intervention_fraction, shield_infeasible_steps and shield_median_solve_ms.
    """
    col = lambda key: np.array([np.asarray(i[key], float).reshape(-1) for i in infos])  # noqa: E731
    out = metrics_from_arrays(
        rewards=np.asarray(rewards, float), costs=np.array([float(i["cost"]) for i in infos]),
        e_q=col("e_q"), e_pi=col("e_pi"), u=col("u"), u_oracle=col("u_oracle"),
        soft=np.array([bool(i["soft_violation"]) for i in infos]), terminated=terminated,
        diverged=bool(infos[-1].get("diverged", False)),  # an episode has at least one step
        control_period=control_period)
    if infos and "shield_intervened" in infos[0]:  # shield='cbf'
        out.update(shield_metrics(*(np.array([i[k] for i in infos]) for k in SHIELD_KEYS)))
    if infos and "dmc_reward" in infos[0]:  # the swing-up tasks
        out.update(swingup_metrics(np.array([i["dmc_reward"] for i in infos], float),
                                   col("e_q"), control_period))
    if infos and "energy" in infos[0]:  # energy=True
        out.update(energy_metrics({k: np.array([i["energy"][k] for i in infos], float)
                                   for k in infos[0]["energy"]}))
    if infos and "lyapunov_change" in infos[0]:  # certificate=True
        out.update(certificate_metrics(np.array([i["lyapunov_change"] for i in infos], float)))
    if infos and "lhs_design" in infos[0]:  # randomize's design fields: the episode's draw
        out.update({f"lhs_design_{k}": float(v) for k, v in infos[0]["lhs_design"].items()})
    return out


#: a period's Lyapunov change up to this counts as no increase (rounding at the equilibrium)
LYAPUNOV_TOLERANCE = 1e-9


def certificate_metrics(change: np.ndarray) -> dict:
    """An episode's stability certificate from its per-period change of the LHS design's
    Lyapunov function (info ``lyapunov_change``): lyapunov_decrease_share, the share of the
    periods in which it did not increase (by more than LYAPUNOV_TOLERANCE), and
    lyapunov_max_increase, its largest increase in one period (negative if it always fell)."""
    change = change[np.isfinite(change)]
    if not len(change):
        return {"lyapunov_decrease_share": math.nan, "lyapunov_max_increase": math.nan}
    return {"lyapunov_decrease_share": float(np.mean(change <= LYAPUNOV_TOLERANCE)),
            "lyapunov_max_increase": float(np.max(change))}


#: a swing-up episode is up once its pole stays within this of upright to the episode's end (rad)
UPRIGHT_BAND = 0.2


def swingup_metrics(dmc_reward: np.ndarray, e_q: np.ndarray, control_period: float) -> dict:
    """A swing-up episode's dm_control score (1000 x the mean of its per-step dm_control
    swing-up reward: dm_control's 0-1000 scale for episodes of any length), upright_s: the time
    from which the pole (the last dof) stays within UPRIGHT_BAND of upright (s; nan if it is
    not up at the end) and upright_end: whether it is."""
    inside = np.abs(e_q[:, -1]) < UPRIGHT_BAND
    outside = np.flatnonzero(~inside)
    up = bool(len(inside)) and bool(inside[-1])
    start = 0 if not len(outside) else outside[-1] + 1
    return {"dmc_score": float(1000.0 * np.mean(dmc_reward)),
            "upright_s": float((start + 1) * control_period) if up else math.nan,
            "upright_end": up}


def energy_metrics(energy: dict[str, np.ndarray]) -> dict:
    """An episode's energy ledger (info ``energy``, per step): the final supplied, dissipated
    and external energy and residual (J), the largest |residual| over the episode and the
    largest |H| (J), and their ratio energy_residual_rel."""
    H_max = float(np.max(np.abs(energy["H"])))
    res_max = float(np.max(np.abs(energy["residual"])))
    return {"energy_supplied": float(energy["supplied"][-1]),
            "energy_dissipated": float(energy["dissipated"][-1]),
            "energy_external": float(energy["external"][-1]),
            "energy_residual": float(energy["residual"][-1]),
            "energy_residual_max": res_max, "energy_H_max": H_max,
            "energy_residual_rel": res_max / H_max if H_max > 0 else math.nan}


#: the shield's info entries, in the order shield_metrics takes them
SHIELD_KEYS = ("shield_violation", "shield_intervened", "shield_infeasible", "shield_solve_time_s")


def shield_metrics(violation, intervened, infeasible, solve_s) -> dict:
    """An episode's shield metrics from its per-step info entries (``SHIELD_KEYS``)."""
    return dict(shield_violation_steps=int(np.sum(violation)),
                shield_intervention_fraction=float(np.mean(intervened)),
                shield_infeasible_steps=int(np.sum(infeasible)),
                shield_median_solve_ms=float(1e3 * np.median(solve_s)))


def metrics_from_arrays(*, rewards: np.ndarray, costs: np.ndarray, e_q: np.ndarray,
                        e_pi: np.ndarray, u: np.ndarray, u_oracle: np.ndarray, soft: np.ndarray,
                        terminated: bool, diverged: bool, control_period: float
                        ) -> dict[str, Any]:
    """``episode_metrics`` from one episode's per-step arrays: rewards, costs, soft [T];
    e_q, e_pi [T, n]; u, u_oracle [T, m] (post-step values); ``diverged``: the last step's."""
    T = len(rewards)
    sq = lambda a: np.sum(np.square(a), axis=1)  # noqa: E731
    e_q2 = sq(e_q)
    tail = max(1, math.ceil(0.1 * T))
    return {
        "return": float(np.sum(rewards)),
        "cost": float(np.sum(costs)),
        "length": T,
        "rmse_eq": float(np.sqrt(e_q2.mean())),
        "steady_state_error": float(np.sqrt(e_q2[-tail:]).mean()),
        "rms_e_pi": float(np.sqrt(sq(e_pi).mean())),
        "rms_u_minus_oracle": float(np.sqrt(np.mean(sq(u - u_oracle)))),
        "control_energy": float(sq(u).sum() * control_period),
        "soft_zone_fraction": float(np.mean(soft)),
        "hard_violation": bool(terminated and not diverged),
        "terminated": bool(terminated),
        "diverged": bool(diverged),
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
    #: the post-step tracking errors q - q_d [T, n] (every rollout keeps them: the retuning
    #: fidelity compares two closed loops from the same state, ``tracking_fidelity``)
    e_q: np.ndarray | None = None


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
    e_q = np.array([np.asarray(i["e_q"], float) for i in infos])
    if not keep_trace:
        return Rollout(seed, metrics, e_q=e_q)
    return Rollout(seed, metrics, np.asarray(qpos, float), np.asarray(times, float), infos,
                   reset_info, e_q=e_q)


def evaluate(env: gym.Env, policy: Policy, seeds: list[int], *, keep_traces: int = 0,
             on_episode: Callable[[int], None] | None = None, batched: bool = True,
             vec: DACVectorEnv | None = None) -> list[Rollout]:
    """``policy`` from each seed's state of ``env``; one Rollout per seed, in order.

    The first ``keep_traces`` keep their trajectories and run on ``env`` one after another
    (``run_episode``). The others run as one batch (``evaluate_batch``) on ``vec``, or on a
    vector env with ``env``'s id and keywords built here (``vector_like``); ``batched=False``
    runs them one after another on ``env`` too. ``on_episode(i)`` follows episode i's end.
    """
    seeds = list(seeds)
    k = min(max(int(keep_traces), 0), len(seeds))
    if batched and k < len(seeds) and vec is None:
        vec = vector_like(env, len(seeds) - k)
    out = []
    for i, s in enumerate(seeds[:k] if batched else seeds):
        out.append(run_episode(env, policy, seed=s, keep_trace=i < keep_traces))
        if on_episode is not None:
            on_episode(i)
    if batched and k < len(seeds):
        rest = seeds[k:]
        out += evaluate_batch(vec, policy, rest)
        if on_episode is not None:
            for i in range(k, len(seeds)):
                on_episode(i)
    return out


# ---------------------------------------------------------------------------- batched evaluation
def vector_like(env: gym.Env, num_envs: int) -> DACVectorEnv:
    """A vector env of ``num_envs`` rows with ``env``'s Gymnasium id and keywords (autoreset
    disabled: a row whose episode ended is left unsimulated until reset); every keyword has a
    vector form."""
    spec = env.spec if env.spec is not None else env.unwrapped.spec
    if spec is None:
        raise ValueError("vector_like needs an env made by gymnasium.make (it reads env.spec)")
    return gym.make_vec(spec.id, num_envs=num_envs, **spec.kwargs,
                        autoreset_mode=gym.vector.AutoresetMode.DISABLED)


def evaluate_batch(vec: DACVectorEnv, policy: Policy, seeds: list[int]) -> list[Rollout]:
    """``run_episode`` of every seed at once: rows of ``vec`` reset with one seed each, stepped
    together until every row's episode has ended; a row stops counting at its own end (its
    later steps are not read; with autoreset disabled they are not simulated). ``vec`` must
    have the id and keywords the sequential env would have (``vector_like``).
    More seeds than rows run in turns of ``vec.num_envs``; a short last turn repeats its last
    seed in the spare rows."""
    vec = vec.unwrapped
    N, seeds = vec.num_envs, list(seeds)
    out: list[Rollout] = []
    for start in range(0, len(seeds), N):
        turn = seeds[start:start + N]
        out += _batch_rollout(vec, policy, turn + [turn[-1]] * (N - len(turn)))[:len(turn)]
    return out


def live_steps(vec, policy: Policy, obs, info):
    """Step every row of the vector env ``vec`` (autoreset off) from ``obs``/``info`` until each
    has ended once, ``policy`` acting for the rows still running (the finished ones get the
    middle of the action space, which they ignore); yields ``(reward, terminated, truncated,
    info, live)`` after each step, ``live`` the rows that were running before it."""
    space = vec.single_action_space
    fill = ((space.low + space.high) / 2).astype(np.float32)  # actions of finished rows
    live = np.ones(vec.num_envs, bool)
    while live.any():
        before = live.copy()
        obs, reward, term, trunc, info = vec.step(
            act_batch(policy, obs, info, rows=np.flatnonzero(live), fill=fill))
        live &= ~(term | trunc)
        yield reward, term, trunc, info, before


def _batch_rollout(vec: DACVectorEnv, policy: Policy, seeds: list[int]) -> list[Rollout]:
    N = vec.num_envs
    obs, info = vec.reset(seed=seeds)
    length = np.zeros(N, np.int64)
    terminated = np.zeros(N, bool)
    keys = ("cost", "e_q", "e_pi", "u", "u_oracle", "soft_violation", "diverged")
    if vec.loop.step_info & set(SHIELD_KEYS):
        keys += SHIELD_KEYS
    if "dmc_reward" in vec.loop.step_info:
        keys += ("dmc_reward",)
    ledger = "energy" in info
    if "lyapunov_change" in info:
        keys += ("lyapunov_change",)
    trace: dict[str, list[np.ndarray]] = {k: [] for k in ("reward", *keys)}
    trace.update({f"energy.{k}": [] for k in (info["energy"] if ledger else ())})
    design = {k: np.array(v, float) for k, v in info.get("lhs_design", {}).items()}
    for reward, term, _, info, live in live_steps(vec, policy, obs, info):
        trace["reward"].append(np.array(reward, float))
        for k in keys:
            trace[k].append(np.array(info[k]))
        for k, v in (info["energy"].items() if ledger else ()):
            trace[f"energy.{k}"].append(np.array(v))
        length += live
        terminated |= live & term
    arr = {k: np.stack(v) for k, v in trace.items()}  # [T, N, ...]
    Ts = float(vec.Ts)
    rolls = []
    for i, seed in enumerate(seeds):
        L = int(length[i])
        row = {k: np.ascontiguousarray(a[:L, i]) for k, a in arr.items()}
        flat = lambda a: a.reshape(L, -1).astype(float)  # noqa: E731
        metrics = metrics_from_arrays(
            rewards=row["reward"], costs=row["cost"].astype(float), e_q=flat(row["e_q"]),
            e_pi=flat(row["e_pi"]), u=flat(row["u"]), u_oracle=flat(row["u_oracle"]),
            soft=row["soft_violation"].astype(bool), terminated=bool(terminated[i]),
            diverged=bool(row["diverged"][-1]), control_period=Ts)
        if SHIELD_KEYS[0] in row:
            metrics.update(shield_metrics(*(row[k] for k in SHIELD_KEYS)))
        if "dmc_reward" in row:
            metrics.update(swingup_metrics(row["dmc_reward"].astype(float), flat(row["e_q"]), Ts))
        if "lyapunov_change" in row:
            metrics.update(certificate_metrics(row["lyapunov_change"].astype(float)))
        if ledger:
            metrics.update(energy_metrics({k.split(".", 1)[1]: v.astype(float)
                                           for k, v in row.items() if k.startswith("energy.")}))
        metrics.update({f"lhs_design_{k}": float(v[i]) for k, v in design.items()})
        rolls.append(Rollout(int(seed), metrics, e_q=flat(row["e_q"])))
    return rolls


def tracking_fidelity(roll: Rollout, reference: Rollout) -> float:
    """RMS over time of q(t) - q_ref(t) between two rollouts from the same state with the same
    targets (the retuning fidelity: ``reference`` the oracle under the same LHS design), over
    the steps both ran (one may end at a fall); rad (m on the cart)."""
    if roll.e_q is None or reference.e_q is None:
        raise ValueError("tracking_fidelity needs rollouts that kept e_q (experiments.evaluate)")
    if roll.seed != reference.seed:
        raise ValueError(f"tracking_fidelity compares rollouts from one state, got seeds "
                         f"{roll.seed} and {reference.seed}")
    T = min(len(roll.e_q), len(reference.e_q))
    d = roll.e_q[:T] - reference.e_q[:T]  # q - q_ref: the targets are the same
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1)))) if T else math.nan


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
    - ``final_cost_ratio``, ``max_ratio_after_threshold``, ``evals_above_threshold_after``;
    - ``curve_geomean_ratio``: the geometric mean of the ratios over the whole curve, a
      learning-speed measure that is never censored (lower: the curve sits lower, the earlier
      and the further it falls); None for a curve with no finite positive ratio.
    """
    first = next((ep for ep, r in curve if r <= threshold), None)
    after = [r for ep, r in curve if first is not None and ep > first]
    settled = None
    for i, (ep, r) in enumerate(curve):
        if r <= threshold and all(later <= relapse_ratio for _, later in curve[i + 1:]):
            settled = ep
            break
    positive = [r for _, r in curve if math.isfinite(r) and r > 0]
    return {
        "episodes_to_threshold": first,
        "settled_episode": settled,
        "threshold": threshold,
        "final_cost_ratio": curve[-1][1] if curve else None,
        "max_ratio_after_threshold": max(after) if after else None,
        "evals_above_threshold_after": sum(r > threshold for r in after),
        "relapses": sum(r > relapse_ratio for r in after),
        "relapse_ratio": relapse_ratio,
        "curve_geomean_ratio": float(np.exp(np.mean(np.log(positive)))) if positive else None,
    }


# ---------------------------------------------------------------------------- a run's evaluation
def evaluate_policy(task: str, method: str, policy: Policy, *, episodes: int,
                    env_kwargs: dict[str, Any] | None = None, keep_traces: int = 0,
                    batched: bool = True) -> tuple[list[Rollout], list[Rollout], gym.Env]:
    """``policy`` and the oracle on the same ``episodes`` evaluation states (``evaluate``: as
    one batch, the ``keep_traces`` traced episodes one after another on the single env).

    Returns (policy rollouts, oracle rollouts, the policy's env, for recordings)."""
    # eval.csv carries the energy ledger and the stability certificate
    env_kwargs = {"energy": True, "certificate": True, **(env_kwargs or {})}
    env = make_env(task, method, env_kwargs)
    oracle_env = make_env(task, "oracle", env_kwargs)
    seeds = eval_seeds(episodes)
    from agents import make_baseline  # noqa: PLC0415

    rolls = evaluate(env, policy, seeds, keep_traces=keep_traces, batched=batched)
    # the reference is always a run of its own, also for an oracle run (episode by episode
    # then, against the run's batch): its cost ratio of 1 is a check that the two agree, not a
    # ratio of a number with itself
    oracle = evaluate(oracle_env, make_baseline("oracle"), seeds,
                      batched=batched and method != "oracle")
    return rolls, oracle, env


def eval_rows(method: str, rolls: list[Rollout], oracle: list[Rollout]) -> list[dict[str, Any]]:
    """eval.csv rows: the policy's episodes, then the oracle's on the same states."""
    rows = []
    for name, rs in ((method, rolls), ("oracle", oracle)):
        for i, r in enumerate(rs):
            rows.append({"policy": name, "index": i, "seed": r.seed, **r.metrics})
    return rows


def split_eval_rows(method: str, rows: list[dict[str, Any]]
                    ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """eval.csv's rows (``eval_rows``) as (the run's own episodes, the oracle reference's).

    The split is by place, not by label: an oracle run labels both halves "oracle", so its own
    episodes and its reference's are told apart only by their order. Raises ValueError when the
    rows are not the two halves ``eval_rows`` writes (the same states, in the same order)."""
    n = len(rows) // 2
    mine, ref = rows[:n], rows[n:]
    if (len(rows) != 2 * n or any(r["policy"] != method for r in mine)
            or any(r["policy"] != "oracle" for r in ref)
            or [r["seed"] for r in mine] != [r["seed"] for r in ref]):
        raise ValueError(f"eval.csv is not {method}'s episodes followed by the oracle's on the "
                         f"same states: {[(r['policy'], r['seed']) for r in rows]}")
    return mine, ref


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
    written = []
    try:
        folder.mkdir(parents=True, exist_ok=True)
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
