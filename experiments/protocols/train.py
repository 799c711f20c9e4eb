"""Training: one loop for every learned method, stepping the Gymnasium env and feeding the agent, exact resume.

Learned methods (dac, e2e, residual) are SAC on their own environment semantics. The baselines
(lhs, oracle) learn nothing and are deterministic: a baseline run makes no training episode;
its learning curve is one evaluation on the validation states, written at every curve point
(a constant line), and its final evaluation is every run's. Several seeds of one learned
method can also train as one batch in one process (experiments/protocols/batch.py), each
into its own run directory as here.

Exact resume. Checkpoints are taken at episode boundaries and hold the agent (networks, targets,
optimizers, log-alpha, observation statistics, replay buffer, counters), the torch / numpy /
python RNG states, the reset-seed stream of the training environment and the metrics rows.
Every training episode starts from ``reset(seed=s)`` with ``s`` drawn from that stream, so the
environment's state at a boundary is a function of saved numbers; on resume the environment is
reset with the saved seed. With one torch thread on CPU a resumed run reproduces the
uninterrupted run's rows bit for bit (wall-clock columns excepted).

The loop steps the env itself and hands each transition to ``SACAgent.observe``, whose
``explore`` is the collection policy (uniform random for the first ``init_random_frames``, then a
sample of the actor). TorchRL's ``Collector`` did this at about 1.5 ms a step on this machine's
CPU (TensorDict building, spec checks, info reading): as long as a whole 64x64 SAC update.

Learning-curve evaluation (every ``eval_every`` episodes) and the final evaluation run the
deterministic policy on the fixed evaluation states as one vector-env batch; the final
evaluation's recorded episodes step the single env (experiments/evaluate.py).

For the protocols that reuse runs (compare, paper, suite): ``train_or_reuse`` trains, resumes or
reuses the run at its place in ``out``, and ``train_job`` is that as the job they hand the worker
pool (``experiments.pool.run_all``).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import shutil
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import gymnasium as gym
import numpy as np
import tyro

from agents import SACConfig, make_baseline
from experiments import evaluate as ev
from experiments import plots
from experiments import rundirs as rd
from experiments.checkpoints import (atomic_torch_save, checkpoint_path, latest_checkpoint,
                                     load_latest_checkpoint, prune_checkpoints)
from experiments.checks import check_fields
from experiments.files import write_csv, write_json
from experiments.provenance import code_provenance, result_config, run_state
from experiments.references import make_tuned
from experiments.report import write_run_report

if TYPE_CHECKING:
    from torchrl.data import Bounded, Unbounded

    from agents.sac import SACAgent

TRAIN_RESET_STREAM = 1  # SeedSequence key of the training reset seeds (eval uses fixed seeds)


@dataclass(frozen=True)
class TrainConfig:
    """One training run: task, method, seed, budget, SAC hyperparameters, evaluation protocol."""

    task: str = "pendulum"
    """Task name (``dacph list``)."""
    method: str = "dac"
    """dac | e2e | residual (SAC) or lhs | oracle (no learning)."""
    seed: int = 0
    """Seed of network initialization, exploration and the training initial states."""
    episodes: int | None = None
    """Training budget in episodes (None: the task's own budget, ``dacph list``; the pendulum's
    is the paper's 45)."""
    out: Path = Path("runs")
    """Parent folder of the run directory."""
    name: str | None = None
    """Run directory name under ``out``; default ``{task}__{method}__{seed}__{YYYYmmdd-HHMMSS}``."""
    env: tuple[str, ...] = ()
    """Extra environment keywords as KEY=VALUE (VALUE parsed as JSON, else a string), e.g.
    ``--env fall=none reward=port`` or ``--env 'gains=[-2,-5]'``."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC hyperparameters (the same for every learned method). The task's own settings
    (``dacph list``) go on the fields left at ``SACConfig()``'s defaults: a value given equal to
    the default cannot be told from none (``--sac.actor-warmup 1`` is, in effect, no burn-in)."""
    eval_every: int = 1
    """Evaluate the deterministic policy every this many training episodes (0: never)."""
    curve_eval_episodes: int = 10
    """Validation states per learning-curve point (``experiments.evaluate.validation_seeds``:
    disjoint from the final evaluation's states and from the training resets)."""
    eval_episodes: int = ev.EVAL_EPISODES
    """Evaluation (test) states of the final evaluation (eval.csv, summary.json); the
    registry's reference costs are on this many."""
    select: Literal["best", "last"] = "best"
    """Which policy a learned run reports. ``best``: the deterministic policy of the
    learning-curve point with the lowest cost on the validation states (the latest of equal
    ones), chosen during training and scored on the evaluation states it was not chosen on;
    ``last``: the policy at the end of the budget. A run with ``best`` also scores its last
    policy (summary.json's ``last_policy``). Measured on arm2-reach, where consecutive
    evaluations of one run swung 1.0-1.6x the oracle and one state of ten where a final
    policy fell cost 12x on the mean."""
    checkpoint_every: int = 5
    """Checkpoint every this many episodes (and always at the end)."""
    keep_checkpoints: int = 2
    """How many of the newest checkpoints to keep."""
    record_episodes: int = 2
    """Final-evaluation episodes saved as Rerun recordings (if experiments.recording exists)."""
    progress: bool = True
    """Show a progress bar."""
    task_sac: tyro.conf.Suppress[bool] = True
    """Put the task's own SAC settings on ``sac`` (False: ``sac`` as given, as the --quick
    protocols do: their small SAC replaces the task's)."""
    reuse_stale: tyro.conf.Suppress[bool] = False
    """Reuse (or resume) a run in this place even when its provenance differs: made by other
    code or under another task design (set by compare, suite and paper's ``--reuse-stale``)."""

    def __post_init__(self) -> None:
        if self.episodes is None and self.task in ev.task_table():
            object.__setattr__(self, "episodes", ev.task_table()[self.task].episodes)
        if self.task_sac and self.task in ev.task_table():
            object.__setattr__(self, "sac", ev.task_sac(self.task, self.sac))

    def env_kwargs(self) -> dict[str, Any]:
        return parse_env_kwargs(self.env)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["out"] = str(self.out)
        d["env"] = list(self.env)
        d["sac"] = self.sac.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields {unknown}; known: {sorted(known)}")
        d = dict(d)
        d.setdefault("select", "last")  # a run made before selection reported its last policy
        d["out"] = Path(d.get("out", "runs"))
        d["env"] = tuple(d.get("env", ()))
        d["sac"] = SACConfig.from_dict(d.get("sac", {}))
        cfg = cls(**d)
        object.__setattr__(cfg, "sac", d["sac"])  # the SAC the run was made with, exactly
        return cfg

    def validate(self) -> None:
        ev.check_task(self.task)
        ev.check_method(self.method)
        check_fields(self, {"seed": 0, "episodes": 1, "eval_every": 0, "checkpoint_every": 0,
                            "record_episodes": 0, "eval_episodes": 1,
                            "curve_eval_episodes": 1, "keep_checkpoints": 1})
        if self.select not in ("best", "last"):
            raise ValueError(f"--select must be 'best' or 'last', got {self.select!r}")
        if self.select == "best" and not self.eval_every:
            raise ValueError("--select best picks a policy on the learning curve's validation "
                             "states, and --eval-every 0 turns the curve off; give "
                             "--eval-every N (N >= 1) or --select last")
        if self.seed >= 2**32:
            raise ValueError(f"seed must be below 2**32 (numpy's seed range), got {self.seed}")
        if "residual_scale" in self.env_kwargs() and self.method != "residual":
            raise ValueError(f"--env residual_scale applies to --method residual only, got "
                             f"method {self.method!r}")
        if self.name is not None and (not self.name or self.name in (".", "..")
                                      or Path(self.name).name != self.name or "\\" in self.name):
            raise ValueError(f"--name must be a plain folder name inside --out (no path "
                             f"separators, not '.' or '..'), got {self.name!r}")
        # build both environments once, so that a bad keyword value fails here, before a run
        # directory exists
        for training in (False, True):
            try:
                ev.make_env(self.task, self.method, self.env_kwargs(), training=training).close()
            except TypeError as e:
                raise ValueError(f"bad environment keywords {list(self.env)}: {e}") from None


def parse_env_kwargs(items: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """``["fall=none", "gains=[-2,-5]"]`` -> ``{"fall": "none", "gains": [-2, -5]}``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"environment keyword {item!r} is not KEY=VALUE")
        if key == "method":
            raise ValueError("set the method with --method, not --env method=...")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


# ---------------------------------------------------------------------------- environment
class SeededResets(gym.Wrapper):
    """Every reset without an explicit seed uses ``reset(seed=s)``, s drawn from ``rng``.

    The environment's state after a reset is then a function of ``s`` alone, which is what makes
    checkpoints at episode boundaries exact: ``state()`` / ``restore()`` save and replay it.
    """

    def __init__(self, env: gym.Env, rng: np.random.Generator) -> None:
        super().__init__(env)
        self.rng = rng
        self.last_seed: int | None = None
        self._replay: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = self._replay if self._replay is not None else int(self.rng.integers(2**20, 2**31))
            self._replay = None
        self.last_seed = seed
        return self.env.reset(seed=seed, options=options)

    def state(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state, "last_seed": self.last_seed}

    def restore(self, state: dict[str, Any]) -> None:
        """The next reset repeats the saved last one; later ones continue the saved stream."""
        self.rng.bit_generator.state = state["rng"]
        self._replay = state["last_seed"]


def make_training_env(cfg: TrainConfig) -> SeededResets:
    """The task's Gymnasium env of training episodes for ``cfg.method`` (the task's
    training-only keywords included), its resets drawn from the run's seed stream."""
    raw = ev.make_env(cfg.task, cfg.method, cfg.env_kwargs(), training=True)
    return SeededResets(raw, np.random.default_rng([cfg.seed, TRAIN_RESET_STREAM]))


def agent_specs(env: gym.Env) -> tuple[Unbounded, Bounded]:
    """TorchRL specs of the env's flat observation and bounded action (what SACAgent takes)."""
    import torch  # noqa: PLC0415 - torch and TorchRL load with the first run, not with the CLI
    from torchrl.data import Bounded, Unbounded  # noqa: PLC0415

    box = env.action_space
    return (Unbounded(shape=env.observation_space.shape, dtype=torch.float32),
            Bounded(low=torch.as_tensor(box.low, dtype=torch.float32),
                    high=torch.as_tensor(box.high, dtype=torch.float32), shape=box.shape,
                    dtype=torch.float32))


# ---------------------------------------------------------------------------- state
def _rng_state() -> dict[str, Any]:
    import torch  # noqa: PLC0415

    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
            "python": random.getstate()}


def _set_rng_state(s: dict[str, Any]) -> None:
    import torch  # noqa: PLC0415

    torch.set_rng_state(s["torch"])
    np.random.set_state(s["numpy"])
    random.setstate(s["python"])


def _seed_everything(seed: int) -> None:
    import torch  # noqa: PLC0415

    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


@dataclass
class _Progress:
    episode: int = 0          # training episodes completed
    env_steps: int = 0
    train_time_s: float = 0.0  # wall time in collection + updates
    eval_time_s: float = 0.0   # wall time in learning-curve evaluations
    rows: list[dict[str, Any]] = field(default_factory=list)
    best_episode: int | None = None       # the selected policy's learning-curve point
    best_eval_cost: float | None = None   # its cost on the validation states
    #: wall time by phase (s): setup, action, env_step, update, validation, oracle_reference,
    #: checkpoint, episode_end, final_evaluation, reports (summary.json's ``profile_s``)
    profile: dict[str, float] = field(default_factory=dict)

    def add(self, phase: str, seconds: float) -> None:
        self.profile[phase] = self.profile.get(phase, 0.0) + seconds


# ---------------------------------------------------------------------------- the loop
def train(cfg: TrainConfig, *, stop_after: int | None = None) -> Path:
    """Train ``cfg`` into a new run directory and evaluate it; returns the run directory.

    ``stop_after`` ends the session after that many episodes without finishing the run (as an
    interruption would); ``resume`` continues it.
    """
    cfg.validate()
    name = cfg.name or rd.run_name(cfg.task, cfg.method, cfg.seed)
    with rd.run_lock(Path(cfg.out) / name):
        run = rd.new_run_dir(cfg.out, name)
        write_json(run / rd.CONFIG, cfg.to_dict())
        write_json(run / rd.PROVENANCE, provenance(cfg))
        return _run(run, cfg, checkpoint=None, stop_after=stop_after)


def provenance(cfg: TrainConfig) -> dict[str, Any]:
    """What config.json does not pin: the environment keywords the run's evaluation and
    training episodes resolve to (the task's design included), the package version, the
    source hash and the task's versioned id (``pendulum-v1``: what ``dacph leaderboard
    --from-suite`` files the run's numbers under). A run is reused only when this matches
    (``experiments.provenance.run_state``)."""
    kw = cfg.env_kwargs()
    return {**code_provenance(), "task_id": ev.task_table()[cfg.task].id,
            "evaluation_env": ev.resolved_env_kwargs(cfg.task, cfg.method, kw),
            "training_env": ev.resolved_env_kwargs(cfg.task, cfg.method, kw, training=True)}


def resume(run: Path, *, stop_after: int | None = None) -> Path:
    """Continue an interrupted run from its newest checkpoint to its own budget."""
    run = rd.require_run_dir(run)
    with rd.run_lock(run):
        return _resume(run, stop_after=stop_after)


def _resume(run: Path, *, stop_after: int | None) -> Path:
    if rd.is_finished(run):
        raise rd.RunDirError(f"run {run} is already finished ({rd.SUMMARY} exists); nothing to "
                             f"resume. Evaluate it with `dacph eval {run}` or train a new run.")
    cfg = TrainConfig.from_dict(rd.read_config(run))
    cfg.validate()
    return _run(run, cfg, checkpoint=matching_checkpoint(run, cfg), stop_after=stop_after)


def matching_checkpoint(run: Path, cfg: TrainConfig) -> dict | None:
    """The latest checkpoint of ``run`` (None: none yet), refused unless it was made under
    ``cfg``, the run's own config.json."""
    latest = load_latest_checkpoint(run)
    ckpt = latest[2] if latest else None
    if ckpt is not None:
        diff = rd.config_diff(result_config(ckpt["config"]), result_config(cfg.to_dict()))
        if diff:
            raise rd.RunDirError(f"checkpoint {latest[1]} does not match {run / rd.CONFIG}: "
                                 + "; ".join(diff))
    return ckpt


def train_or_reuse(cfg: TrainConfig) -> Path:
    """The finished run ``cfg.out / cfg.name``: reused when finished, resumed when interrupted,
    trained otherwise (see :func:`experiments.provenance.run_state`)."""
    run = Path(cfg.out) / cfg.name
    if rd.is_finished(run):  # final (summary.json is written last): read without the lock,
        run_state(cfg, provenance(cfg))  # which a read-only folder could not hold
        return run
    with rd.run_lock(run):  # decided and done by one process (rd.run_lock)
        state = run_state(cfg, provenance(cfg))
        if state == "finished":
            return run
        if state == "interrupted":
            return resume(run)
        if run.exists():
            shutil.rmtree(run)  # empty folders only (checked by run_state)
        return train(cfg)


def train_job(cfg_dict: dict[str, Any]) -> tuple[str, bool, float]:
    """The worker pool's job (``experiments.pool.run_all``): (run directory, reused?, wall
    seconds) of one TrainConfig, given as its dict."""
    cfg = TrainConfig.from_dict(cfg_dict)
    t0 = time.perf_counter()
    run = Path(cfg.out) / cfg.name
    reused = rd.is_finished(run)
    run = train_or_reuse(cfg)
    return str(run), reused, time.perf_counter() - t0


def _run(run: Path, cfg: TrainConfig, *, checkpoint: dict | None, stop_after: int | None) -> Path:
    """The training session, with a failure marked in the run directory (``FAILED``, the
    error and the last checkpoint's episode): a corrected rerun into the same place then
    replaces the run instead of being refused (``experiments.provenance.run_state``). An
    interruption (Ctrl-C, a kill) is not a failure: the run resumes."""
    (run / rd.FAILED).unlink(missing_ok=True)
    try:
        return _session(run, cfg, checkpoint=checkpoint, stop_after=stop_after)
    except Exception as e:
        latest = latest_checkpoint(run)
        write_json(run / rd.FAILED, {"error": f"{type(e).__name__}: {e}",
                                     "last_checkpoint_episode": latest[0] if latest else None,
                                     "config": cfg.to_dict()})
        raise


def _session(run: Path, cfg: TrainConfig, *, checkpoint: dict | None,
             stop_after: int | None) -> Path:
    import torch  # noqa: PLC0415

    from agents.sac import CheckpointMismatch, SACAgent  # noqa: PLC0415

    torch.set_num_threads(1)
    t_setup, clock = time.perf_counter(), time.perf_counter
    if checkpoint is None:
        _seed_everything(cfg.seed)
        (run / rd.METRICS).unlink(missing_ok=True)  # rows of a session killed before checkpoint 1
    env = make_training_env(cfg)
    learned = cfg.method in ev.LEARNED_METHODS
    agent = None
    if learned:
        obs_spec, act_spec = agent_specs(env)
        agent = SACAgent(cfg.sac, observation_spec=obs_spec, action_spec=act_spec,
                         name=cfg.method, zero_initial_action=cfg.method == "residual")
    prog = _Progress()
    if checkpoint is not None:
        if learned:
            try:
                agent.load_state_dict(checkpoint["agent"])
            except CheckpointMismatch as e:
                raise rd.RunDirError(f"checkpoint of {run} does not fit the run's config: {e}")
        prog = _Progress(**checkpoint["progress"])
        # rows a killed session wrote after this checkpoint are dropped here and recomputed
        write_csv(run / rd.METRICS, prog.rows)
    if checkpoint is not None:
        env.restore(checkpoint["reset_stream"])
        _set_rng_state(checkpoint["rng"])

    eval_env = ev.make_env(cfg.task, cfg.method, cfg.env_kwargs())
    oracle_env = ev.make_env(cfg.task, "oracle", cfg.env_kwargs())
    curve_seeds = ev.validation_seeds(cfg.curve_eval_episodes)
    # the curve's states as one batch, built once (none when the curve is off)
    eval_vec = ev.vector_like(eval_env, len(curve_seeds)) if cfg.eval_every else None
    t_ref = clock()
    oracle_curve_cost = ev.mean_cost(ev.evaluate(oracle_env, make_baseline("oracle"), curve_seeds))
    prog.add("oracle_reference", clock() - t_ref)
    prog.add("setup", t_ref - t_setup)
    policy = agent if learned else (make_tuned(cfg.task, cfg.method, eval_env)
                                    if cfg.method in ev.REFERENCE_METHODS
                                    else make_baseline(cfg.method))
    if not learned:
        return _baseline_session(run, cfg, policy, prog, eval_env, curve_seeds, eval_vec,
                                 oracle_curve_cost, env, stop_after=stop_after)
    selecting = cfg.select == "best"
    best = checkpoint.get("best_policy") if checkpoint is not None else None

    bar = _progress_bar(cfg, prog.episode)
    # fall=restart: a fall resets the plant and the episode goes on until its length is used
    restart, max_steps = env.unwrapped.task.fall == "restart", env.unwrapped.max_steps
    ep_return, ep_cost, ep_len, u_err2, losses_sum, n_loss = 0.0, 0.0, 0, 0.0, {}, 0
    falls = 0
    t0 = time.perf_counter()
    try:
        if prog.episode < cfg.episodes and (stop_after is None or prog.episode < stop_after):
            obs, info = env.reset()
            t_act = clock()
            while True:
                action = agent.explore(obs) if learned else policy.act(obs, info)
                t_step = clock()
                next_obs, reward, terminated, truncated, info = env.step(action)
                t_stepped = clock()
                ep_return += float(reward)
                ep_cost += float(info["cost"])
                ep_len += 1
                u_err2 += float(np.sum(np.square(info["u"] - info["u_oracle"])))
                prog.env_steps += 1
                if restart and ep_len >= max_steps:
                    truncated = True  # the episode's length in env steps is used
                if learned:
                    # done = the episode ends (the update top-up); not at a restart's fall
                    losses = agent.observe(obs, action, reward, next_obs, terminated,
                                           truncated or (terminated and not restart))
                    if losses:
                        for k, v in losses.items():
                            losses_sum[k] = losses_sum.get(k, 0.0) + v
                        n_loss += 1
                prog.add("action", t_step - t_act)
                prog.add("env_step", t_stepped - t_step)
                t_act = clock()
                prog.add("update", t_act - t_stepped)  # the replay buffer and the SAC updates
                obs = next_obs
                falls += int(terminated)
                if restart and terminated and not truncated:
                    obs, info = env.reset()  # a new initial state, in the same episode
                    continue
                if not (terminated or truncated):
                    continue
                t_boundary, nested = clock(), 0.0  # validation and checkpoint apart
                # ---- episode boundary (the next episode's reset seed is drawn before the
                # checkpoint, so a resume replays it)
                obs, info = env.reset()
                prog.episode += 1
                prog.train_time_s += time.perf_counter() - t0
                row: dict[str, Any] = {
                    "episode": prog.episode, "env_steps": prog.env_steps,
                    "updates": agent.updates if learned else 0,
                    "return": ep_return, "cost": ep_cost, "length": ep_len,
                    "terminated": bool(terminated), "falls": falls,
                    "train_rms_u_minus_oracle": math.sqrt(u_err2 / ep_len),
                    "next_reset_seed": env.last_seed,
                }
                for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
                    row[k] = losses_sum[k] / n_loss if n_loss else None
                if cfg.eval_every and (prog.episode % cfg.eval_every == 0
                                       or prog.episode == cfg.episodes):
                    t_eval = time.perf_counter()
                    c = ev.mean_cost(ev.evaluate(eval_env, policy, curve_seeds, vec=eval_vec))
                    dt = time.perf_counter() - t_eval
                    prog.eval_time_s += dt
                    prog.add("validation", dt)
                    nested += dt
                    row.update(eval_cost=c, oracle_cost=oracle_curve_cost,
                               eval_cost_ratio=ev.cost_ratio(c, oracle_curve_cost))
                    if selecting and (prog.best_eval_cost is None or c <= prog.best_eval_cost):
                        prog.best_episode, prog.best_eval_cost = prog.episode, c
                        best = agent.policy_snapshot()
                row["wall_time_s"] = prog.train_time_s + prog.eval_time_s
                row.update({f"time_{k}_s": prog.profile.get(k, 0.0)  # cumulative, by phase
                            for k in LOOP_PHASES})
                prog.rows.append(row)
                write_csv(run / rd.METRICS, prog.rows)
                done = prog.episode >= cfg.episodes
                if done or (cfg.checkpoint_every and prog.episode % cfg.checkpoint_every == 0):
                    t_ckpt = clock()
                    _save_checkpoint(run, cfg, prog, agent, env, best)
                    dt = clock() - t_ckpt
                    prog.add("checkpoint", dt)
                    nested += dt
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(ret=f"{ep_return:.1f}", eval=_fmt(row.get("eval_cost")),
                                    ratio=_fmt(row.get("eval_cost_ratio"), 2))
                ep_return, ep_cost, ep_len, u_err2, losses_sum, n_loss = 0.0, 0.0, 0, 0.0, {}, 0
                falls = 0
                prog.add("episode_end", clock() - t_boundary - nested)  # reset, metrics, bar
                if done or (stop_after is not None and prog.episode >= stop_after):
                    break
                t0 = t_act = time.perf_counter()
    finally:
        if bar is not None:
            bar.close()
        env.close()
    if prog.episode < cfg.episodes:
        return run  # interrupted on purpose (stop_after); `resume` continues
    if latest_checkpoint(run) is None or latest_checkpoint(run)[0] < prog.episode:
        _save_checkpoint(run, cfg, prog, agent, env, best)
    _finish(run, cfg, policy, prog, best)
    return run


def _baseline_session(run: Path, cfg: TrainConfig, policy, prog: _Progress, eval_env,
                      curve_seeds: list[int], eval_vec, oracle_curve_cost: float,
                      env: SeededResets, *, stop_after: int | None) -> Path:
    """A baseline (lhs, oracle) run: no training episodes. Its policy is deterministic and
    learns nothing, so its learning curve is one evaluation on the validation states, the
    same at every curve point (metrics.csv's rows carry it, with no training columns)."""
    env.close()
    t_eval = time.perf_counter()
    c = ev.mean_cost(ev.evaluate(eval_env, policy, curve_seeds, vec=eval_vec)) if (
        cfg.eval_every) else None
    dt = time.perf_counter() - t_eval
    prog.eval_time_s += dt
    prog.add("validation", dt)
    last = cfg.episodes if stop_after is None else min(stop_after, cfg.episodes)
    prog.rows = []  # a resumed baseline evaluates again: its rows are written anew
    for e in range(1, last + 1):
        if c is None or not (e % cfg.eval_every == 0 or e == cfg.episodes):
            continue
        prog.rows.append({"episode": e, "env_steps": 0, "updates": 0, "eval_cost": c,
                          "oracle_cost": oracle_curve_cost,
                          "eval_cost_ratio": ev.cost_ratio(c, oracle_curve_cost),
                          "wall_time_s": prog.eval_time_s,
                          **{f"time_{k}_s": prog.profile.get(k, 0.0) for k in LOOP_PHASES}})
    prog.episode = last
    write_csv(run / rd.METRICS, prog.rows)
    _save_checkpoint(run, cfg, prog, None, env)
    if last < cfg.episodes:
        return run  # stopped on purpose (stop_after); `resume` evaluates again
    _finish(run, cfg, policy, prog)
    return run


def _finish(run: Path, cfg: TrainConfig, policy, prog: _Progress,
            best: dict | None = None) -> dict[str, Any]:
    """Final evaluation -> eval.csv, figures, report.md, rollouts, then summary.json (last).
    With a selected policy (``best``) the last one is scored first, on the same states; where
    the selected snapshot is the last episode's, it is the last policy, scored once."""
    env_kwargs = cfg.env_kwargs()
    last, t_final = None, time.perf_counter()
    is_last = best is not None and prog.best_episode == prog.episode
    if best is not None and not is_last:  # the last policy, then the selected one
        last = ev.evaluate(ev.make_env(cfg.task, cfg.method, env_kwargs), policy,
                           ev.eval_seeds(cfg.eval_episodes))
        policy.load_policy_snapshot(best)
    rolls, oracle, env = ev.evaluate_policy(cfg.task, cfg.method, policy,
                                            episodes=cfg.eval_episodes, env_kwargs=env_kwargs,
                                            keep_traces=cfg.record_episodes)
    t_reports = time.perf_counter()
    prog.add("final_evaluation", t_reports - t_final)
    selection: dict[str, Any] = {}
    if is_last:
        last = rolls
    if last is not None:  # scored against the same oracle rollouts as the selected policy
        last_summary = ev.eval_summary(last, oracle)
        selection = {"select": "best", "selected_episode": prog.best_episode,
                     "selected_validation_cost": prog.best_eval_cost,
                     "last_policy": {k: last_summary[k] for k in LAST_POLICY_KEYS}}
    elif cfg.method in ev.LEARNED_METHODS:
        selection = {"select": "last", "selected_episode": prog.episode}
    write_csv(run / rd.EVAL, ev.eval_rows(cfg.method, rolls, oracle))
    curve = [(r["episode"], r["eval_cost_ratio"]) for r in prog.rows
             if r.get("eval_cost_ratio") is not None]
    summary: dict[str, Any] = {
        "task": cfg.task, "method": cfg.method, "seed": cfg.seed, "episodes": prog.episode,
        **ev.eval_summary(rolls, oracle),
        **selection,
        "eval_seeds": ev.eval_seeds(cfg.eval_episodes),
        "validation_seeds": ev.validation_seeds(cfg.curve_eval_episodes) if cfg.eval_every else [],
        "env_kwargs": env_kwargs,
        "env_steps": prog.env_steps,
        "updates": prog.rows[-1]["updates"] if prog.rows else 0,
        "train_time_s": prog.train_time_s,
        "eval_time_s": prog.eval_time_s,
        "train_steps_per_s": prog.env_steps / prog.train_time_s if prog.train_time_s else None,
        "sac": cfg.sac.to_dict() if cfg.method in ev.LEARNED_METHODS else None,
        **ev.learning_stats(curve),
    }
    plots.learning_curve_figure(prog.rows, run / rd.FIGURES / "learning_curve.png",
                                threshold=ev.SUCCESS_RATIO,
                                selected=prog.best_episode if best is not None else None,
                                title=f"{cfg.task} / {cfg.method} / seed {cfg.seed}")
    written, why = ev.save_recordings(run / rd.ROLLOUTS, env, rolls, prefix=cfg.method)
    summary["rollouts"] = [str(Path(p).relative_to(run)) for p in written]
    if why:
        summary["rollouts_note"] = why
    write_run_report(run, summary)  # it names a recording failure
    prog.add("reports", time.perf_counter() - t_reports)
    summary["profile_s"] = dict(prog.profile)
    write_json(run / rd.SUMMARY, summary)
    return summary


def _save_checkpoint(run: Path, cfg: TrainConfig, prog: _Progress, agent: SACAgent | None,
                     seeded: SeededResets, best: dict | None = None,
                     rng: dict[str, Any] | None = None) -> None:
    """Checkpoint ``prog.episode``; ``rng``: the run's generator states (default: this
    process's global ones, ``_rng_state``)."""
    ckpt = {
        "format": 1,
        "episode": prog.episode,
        "config": cfg.to_dict(),
        "agent": agent.state_dict() if agent is not None else None,
        "best_policy": best,  # the selected policy so far (select="best"), else None
        "rng": _rng_state() if rng is None else rng,
        "reset_stream": seeded.state(),
        "progress": dataclasses.asdict(prog),
    }
    atomic_torch_save(checkpoint_path(run, prog.episode), ckpt)
    prune_checkpoints(run, cfg.keep_checkpoints)
    if os.environ.get(KILL_AFTER_CHECKPOINT) == str(prog.episode):
        os.kill(os.getpid(), signal.SIGKILL)  # fault injection: a crash at a known point


#: the loop's phases that metrics.csv carries per episode, as cumulative seconds
#: (``TIME_COLUMNS``: wall-clock columns, not results)
LOOP_PHASES = ("action", "env_step", "update", "validation")
TIME_COLUMNS = tuple(f"time_{k}_s" for k in LOOP_PHASES)

#: what summary.json keeps of the last policy's evaluation when another one was selected
LAST_POLICY_KEYS = ("eval_cost_mean", "cost_ratio", "eval_rms_u_minus_oracle_mean",
                    "eval_terminated_mean", "eval_steady_state_error_mean")


#: fault injection for the resume test: ``DACPH_KILL_AFTER_CHECKPOINT=N`` makes training kill
#: its own process (SIGKILL, nothing flushed or cleaned up) right after checkpoint N is written
KILL_AFTER_CHECKPOINT = "DACPH_KILL_AFTER_CHECKPOINT"


def _progress_bar(cfg: TrainConfig, initial: int):
    if not cfg.progress:
        return None
    from tqdm.auto import tqdm  # noqa: PLC0415

    return tqdm(total=cfg.episodes, initial=initial, unit="ep",
                desc=f"{cfg.task}/{cfg.method}/s{cfg.seed}", dynamic_ncols=True)


def _fmt(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"
