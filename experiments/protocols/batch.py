"""Seed-batched training: S seeds of one (task, method) in one process, in lockstep.

The S runs are the runs ``dacph train`` makes of each seed (experiments/protocols/train.py),
each in its own run directory with its own config.json, metrics.csv, checkpoints, eval.csv,
summary.json and report; what they share is the work of a step:

- one vector env of S rows (``envs.DACVectorEnv``: row i's episodes are the single env's,
  each row reset from its own seed's stream of training reset seeds);
- one batched SAC update of every seed (``agents.sac.batch.SeedBatch``), each seed on its own
  minibatch from its own replay buffer, with its own torch generator;
- one action selection of every seed's actor.

A seed in a batch makes the updates, draws and episodes it makes alone, to float rounding
(tests/experiments/test_seed_batch.py). Each seed's episodes end at its own time (a fall ends a
pendulum episode early): its episode boundary (metrics row, validation, checkpoint) is its
own, and it leaves the batch when its budget is spent, its final evaluation and reports
written at once. A checkpoint is the single run's (the seed's generator states and its
agent's state in the agent's own layout), so a seed resumes alone (``dacph resume RUN``) or
in a batch, and a batch resumes seeds that stopped at different episodes.

A run's time columns (metrics.csv's ``time_*_s``, summary.json's ``profile_s``,
``train_time_s``) are its share of the batch's: a step's time divided among the seeds it
stepped, and its own validations, checkpoints and final evaluation in full.

``seed_groups`` chooses which runs of a protocol share a batch; ``train_group_job`` is the
worker pool's job of one group.
"""
from __future__ import annotations

import contextlib
import math
import os
import random
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from experiments import evaluate as ev
from experiments import rundirs as rd
from experiments.checkpoints import latest_checkpoint
from experiments.files import write_csv, write_json
from experiments.provenance import run_state
from experiments.protocols.train import (LOOP_PHASES, TRAIN_RESET_STREAM, TrainConfig, _finish,
                                         _Progress, _progress_bar, _save_checkpoint, agent_specs,
                                         matching_checkpoint, provenance, train_job)

#: the fields of a TrainConfig that may differ between the runs of one batch
PER_SEED = ("seed", "name")


def batch_key(cfg: TrainConfig) -> str:
    """Runs with equal keys can share a batch: one configuration but for seed and name."""
    import json  # noqa: PLC0415

    d = {k: v for k, v in cfg.to_dict().items() if k not in PER_SEED}
    return json.dumps(d, sort_keys=True, default=str)


def batchable(cfg: TrainConfig) -> bool:
    """A learned method on the fast update, uncompiled (the batch's update is the fast one)."""
    return (cfg.method in ev.LEARNED_METHODS and cfg.sac.implementation == "fast"
            and not cfg.sac.compile)


def seed_groups(cfgs: Sequence[TrainConfig], workers: int, *, max_size: int | None = None
                ) -> list[list[int]]:
    """Which of ``cfgs`` train together: indices of batches and of single runs, covering
    every config once, in ``cfgs`` order of their first member.

    Runs that can share a batch (``batchable``, equal ``batch_key``) are cut into batches of
    S seeds, S = ceil(learned runs / ``workers``) capped at ``max_size``: so many batches that
    every worker has one (a batch of S seeds is faster than its seeds one after another, not
    than S workers side by side); then some are cut in two where that shortens the longest
    worker's share (:func:`_balanced`). Everything else is a group of one."""
    learned = [i for i, c in enumerate(cfgs) if batchable(c)]
    size = max(1, math.ceil(len(learned) / max(int(workers), 1)))
    if max_size is not None:
        size = max(1, min(size, int(max_size)))
    by_key: dict[str, list[int]] = {}
    for i in learned:
        by_key.setdefault(batch_key(cfgs[i]), []).append(i)
    batches = []
    for members in by_key.values():
        n_batches = math.ceil(len(members) / size)
        # as even as they go: 5 seeds in 2 batches are 3 + 2
        batches += [members[b::n_batches] for b in range(n_batches)]
    groups = {part[0]: part for part in _balanced(batches, max(int(workers), 1))}
    for i, c in enumerate(cfgs):
        if i not in learned:
            groups[i] = [i]
    return [groups[i] for i in sorted(groups)]


def _makespan(batches: list[list[int]], workers: int) -> float:
    """The longest worker's share when ``batches`` go to ``workers`` longest first, a batch of
    S seeds costing 1 + S (its fixed part, validation and process start, about one seed's
    share: on the quick compare a batch of 3 pendulum seeds took 2.0x one seed alone)."""
    loads = [0.0] * workers
    for cost in sorted((1.0 + len(b) for b in batches), reverse=True):
        loads[loads.index(min(loads))] += cost
    return max(loads)


def _balanced(batches: list[list[int]], workers: int) -> list[list[int]]:
    """``batches`` with some cut in two (as even as they go) while that shortens the longest
    worker's share (:func:`_makespan`): 3 methods of 3 seeds on 2 workers are batches of
    3, 3, 2 and 1 (a share of 3 + 2 seeds) rather than 3, 3 and 3 (3 + 3)."""
    batches = [list(b) for b in batches]
    best = _makespan(batches, workers)
    while True:
        trials = []
        for j, b in enumerate(batches):
            if len(b) > 1:
                cut = batches[:j] + [b[0::2], b[1::2]] + batches[j + 1:]
                trials.append((_makespan(cut, workers), j, cut))
        if not trials:
            return batches
        span, _, cut = min(trials, key=lambda t: (t[0], t[1]))
        if span >= best - 1e-9:
            return batches
        best, batches = span, cut


def protocol_groups(cfgs: Sequence[TrainConfig], *, sequential: bool, backend: str,
                    address: str | None, workers: int | None) -> list[list[int]] | None:
    """A protocol's seed batches (``seed_groups`` over the workers its runs go to), or None
    for one job a run (``sequential``, or no batch of two seeds or more)."""
    if sequential:
        return None
    from experiments.workers import worker_count  # noqa: PLC0415

    # a Ray cluster's size is not known before it is reached: its CPUs as --workers says,
    # else this machine's
    n = worker_count(workers, len(cfgs)) if backend != "ray" or address is None else (
        workers or os.cpu_count() or 1)
    groups = seed_groups(cfgs, n)
    return groups if any(len(g) > 1 for g in groups) else None


def training_jobs(cfgs: Sequence[TrainConfig], *, seed_batch: bool, backend: str,
                  address: str | None, workers: int | None) -> dict[str, Any]:
    """``launch``'s ``job`` and ``groups`` for a protocol's runs: its seed batches
    (:func:`protocol_groups`) with :func:`train_group_job` when ``seed_batch`` and a batch has
    two seeds or more, else one ``train.train_job`` a run."""
    groups = protocol_groups(cfgs, sequential=not seed_batch, backend=backend, address=address,
                             workers=workers)
    return {"job": train_group_job if groups else train_job, "groups": groups}


def train_group_job(cfg_dicts: list[dict[str, Any]]) -> list[tuple[str, bool, float]]:
    """The worker pool's job of one group (``seed_groups``): (run directory, reused?, wall
    seconds) of each of its TrainConfigs (given as dicts), trained as one batch, or alone
    (``train.train_job``) when the group is one run."""
    if len(cfg_dicts) == 1:
        return [train_job(cfg_dicts[0])]
    cfgs = [TrainConfig.from_dict(d) for d in cfg_dicts]
    t0 = time.perf_counter()
    reused = [rd.is_finished(Path(c.out) / c.name) for c in cfgs]
    runs = train_batch(cfgs)
    wall = time.perf_counter() - t0
    return [(str(r), u, wall) for r, u in zip(runs, reused)]


# ---------------------------------------------------------------------------- a batch's runs
class _ResetStream:
    """A run's training reset seeds (``train.SeededResets``'s stream and checkpoint state,
    for one row of a vector env)."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng([seed, TRAIN_RESET_STREAM])
        self.last_seed: int | None = None
        self._replay: int | None = None

    def draw(self) -> int:
        s = self._replay if self._replay is not None else int(self.rng.integers(2**20, 2**31))
        self._replay, self.last_seed = None, s
        return s

    def state(self) -> dict[str, Any]:
        return {"rng": self.rng.bit_generator.state, "last_seed": self.last_seed}

    def restore(self, state: dict[str, Any]) -> None:
        self.rng.bit_generator.state = state["rng"]
        self._replay = state["last_seed"]


@dataclass
class _Member:
    """One run of a batch and its episode in progress."""

    cfg: TrainConfig
    run: Path
    checkpoint: dict | None
    prog: _Progress = field(default_factory=_Progress)
    stream: _ResetStream | None = None
    agent: Any = None
    best: dict | None = None
    numpy_state: Any = None
    python_state: Any = None
    # the episode in progress
    ret: float = 0.0
    cost: float = 0.0
    length: int = 0
    u_err2: float = 0.0
    falls: int = 0
    losses: dict[str, float] = field(default_factory=dict)
    n_loss: int = 0

    def new_episode(self) -> None:
        self.ret = self.cost = self.u_err2 = 0.0
        self.length = self.falls = self.n_loss = 0
        self.losses = {}


def train_batch(cfgs: Sequence[TrainConfig], *, stop_after: int | None = None) -> list[Path]:
    """Train, resume or reuse the runs ``cfg.out / cfg.name`` of ``cfgs`` (one configuration
    but for seed and name, ``batch_key``) as one batch; returns their run directories in
    ``cfgs`` order. Each run is what ``train.train_or_reuse`` makes of it alone: reused when
    finished, resumed from its newest checkpoint when interrupted, trained when new.
    ``stop_after``: each run stops after that many episodes without finishing."""
    cfgs = list(cfgs)
    if not cfgs:
        return []
    keys = {batch_key(c) for c in cfgs}
    if len(keys) > 1:
        raise ValueError("a seed batch trains one configuration but for seed and name; got "
                         f"{len(keys)} configurations")
    if not batchable(cfgs[0]):
        raise ValueError(f"a seed batch trains a learned method ({', '.join(ev.LEARNED_METHODS)}) "
                         f"on the uncompiled fast update, got method {cfgs[0].method!r}, "
                         f"sac.implementation {cfgs[0].sac.implementation!r}, sac.compile "
                         f"{cfgs[0].sac.compile}")
    runs = [Path(c.out) / c.name for c in cfgs]
    if len(set(runs)) != len(runs) or len({c.seed for c in cfgs}) != len(cfgs):
        raise ValueError(f"a seed batch needs distinct seeds and run directories, got seeds "
                         f"{[c.seed for c in cfgs]}")
    for c in cfgs:
        c.validate()
    with contextlib.ExitStack() as stack:
        members = []
        for c, run in zip(cfgs, runs):
            if rd.is_finished(run):
                run_state(c, provenance(c))  # refuses a stale run as train_or_reuse does
                continue
            stack.enter_context(rd.run_lock(run))
            state = run_state(c, provenance(c))
            if state == "finished":
                continue
            if state == "interrupted":
                members.append(_resumed(c, run))
                continue
            if run.exists():
                shutil.rmtree(run)  # empty folders only (checked by run_state)
            run = rd.new_run_dir(c.out, c.name)
            write_json(run / rd.CONFIG, c.to_dict())
            write_json(run / rd.PROVENANCE, provenance(c))
            members.append(_Member(c, run, None))
        if members:
            for m in members:
                (m.run / rd.FAILED).unlink(missing_ok=True)
            try:
                _session(members, stop_after=stop_after)
            except Exception as e:
                for m in members:
                    if not rd.is_finished(m.run):
                        latest = latest_checkpoint(m.run)
                        write_json(m.run / rd.FAILED, {
                            "error": f"{type(e).__name__}: {e}",
                            "last_checkpoint_episode": latest[0] if latest else None,
                            "config": m.cfg.to_dict()})
                raise
    return runs


def _resumed(cfg: TrainConfig, run: Path) -> _Member:
    saved = TrainConfig.from_dict(rd.read_config(run))
    return _Member(saved, run, matching_checkpoint(run, saved))


def _session(members: list[_Member], *, stop_after: int | None) -> None:
    import torch  # noqa: PLC0415

    from agents.sac import CheckpointMismatch, SACAgent  # noqa: PLC0415
    from agents.sac.batch import SeedBatch  # noqa: PLC0415

    torch.set_num_threads(1)
    clock = time.perf_counter
    t_setup = clock()
    cfg0 = members[0].cfg
    single = ev.make_env(cfg0.task, cfg0.method, cfg0.env_kwargs(), training=True)
    obs_spec, act_spec = agent_specs(single)
    gens = []
    for m in members:
        c = m.cfg
        torch.manual_seed(c.seed)  # the agent's initialization, as the run alone makes it
        m.agent = SACAgent(c.sac, observation_spec=obs_spec, action_spec=act_spec,
                           name=c.method, zero_initial_action=c.method == "residual")
        g = torch.Generator()
        m.stream = _ResetStream(c.seed)
        if m.checkpoint is None:
            g.set_state(torch.get_rng_state())
            np_rng, py_rng = np.random.RandomState(c.seed), random.Random(c.seed)
            m.numpy_state, m.python_state = np_rng.get_state(), py_rng.getstate()
            (m.run / rd.METRICS).unlink(missing_ok=True)
        else:
            ck = m.checkpoint
            try:
                m.agent.load_state_dict(ck["agent"])
            except CheckpointMismatch as e:
                raise rd.RunDirError(f"checkpoint of {m.run} does not fit the run's config: {e}")
            m.prog = _Progress(**ck["progress"])
            write_csv(m.run / rd.METRICS, m.prog.rows)
            m.stream.restore(ck["reset_stream"])
            g.set_state(ck["rng"]["torch"])
            m.numpy_state, m.python_state = ck["rng"]["numpy"], ck["rng"]["python"]
            m.best = ck.get("best_policy")
        gens.append(g)
    batch = SeedBatch([m.agent for m in members], gens)

    eval_env = ev.make_env(cfg0.task, cfg0.method, cfg0.env_kwargs())
    oracle_env = ev.make_env(cfg0.task, "oracle", cfg0.env_kwargs())
    curve_seeds = ev.validation_seeds(cfg0.curve_eval_episodes)
    eval_vec = ev.vector_like(eval_env, len(curve_seeds)) if cfg0.eval_every else None
    from agents import make_baseline  # noqa: PLC0415

    t_ref = clock()
    oracle_curve_cost = ev.mean_cost(ev.evaluate(oracle_env, make_baseline("oracle"),
                                                 curve_seeds))
    t_ref_end = clock()
    for m in members:  # shared: each run's share
        m.prog.add("oracle_reference", (t_ref_end - t_ref) / len(members))
        m.prog.add("setup", (t_ref - t_setup) / len(members))

    def wants_more(m: _Member) -> bool:
        return m.prog.episode < m.cfg.episodes and (stop_after is None
                                                    or m.prog.episode < stop_after)

    todo = [k for k, m in enumerate(members) if wants_more(m)]
    bar = None
    if cfg0.progress and todo:
        from tqdm.auto import tqdm  # noqa: PLC0415

        bar = tqdm(total=sum(members[k].cfg.episodes for k in todo),
                   initial=sum(members[k].prog.episode for k in todo), unit="ep",
                   dynamic_ncols=True, desc=f"{cfg0.task}/{cfg0.method}/s"
                   + ",".join(str(members[k].cfg.seed) for k in todo))
    try:
        if todo:
            _loop(members, todo, batch, single, eval_env, eval_vec, curve_seeds,
                  oracle_curve_cost, bar, wants_more)
    finally:
        if bar is not None:
            bar.close()
        single.close()
    for m in members:  # runs with nothing left to train (an interrupted finish)
        if m.prog.episode >= m.cfg.episodes and not rd.is_finished(m.run):
            _complete(m, batch, members.index(m))


def _rng(m: _Member, gen) -> dict[str, Any]:
    return {"torch": gen.get_state(), "numpy": m.numpy_state, "python": m.python_state}


def _complete(m: _Member, batch, k: int) -> None:
    """A run whose budget is spent: its last checkpoint, final evaluation and reports."""
    batch.sync(k)
    latest = latest_checkpoint(m.run)
    if latest is None or latest[0] < m.prog.episode:
        _save_checkpoint(m.run, m.cfg, m.prog, m.agent, m.stream, m.best,
                         rng=_rng(m, batch.gens[k]))
    _finish(m.run, m.cfg, m.agent, m.prog, m.best if m.cfg.select == "best" else None)


def _loop(members, todo, batch, single, eval_env, eval_vec, curve_seeds, oracle_curve_cost,
          bar, wants_more) -> None:
    """Step the runs ``todo`` together. A run whose episode ends waits (its row idle) until
    every run's episode has ended; then the updates of their last steps (the episodes'
    top-ups) run as one batch, and each run's episode end follows. A run's own sequence of
    steps and updates is the same whatever the others do, so the wait changes nothing in it;
    it lets the top-ups, most of a run's updates when falls end its episodes early, run
    together rather than each seed's alone."""
    clock = time.perf_counter
    restart = single.unwrapped.task.fall == "restart"
    max_steps = single.unwrapped.max_steps
    # one row per run still training; rows whose run ends are left ended (unsimulated)
    vec = ev.vector_like(single, len(todo)).unwrapped
    row_of = {k: r for r, k in enumerate(todo)}
    space = vec.single_action_space
    actions = np.tile(((space.low + space.high) / 2).astype(np.float32), (len(todo), 1))
    obs, _ = vec.reset(seed=[members[k].stream.draw() for k in todo])
    obs = np.array(obs, np.float32)
    live = list(todo)
    waiting: dict[int, bool] = {}  # run -> its episode ended with a termination
    while live:
        stepping = [k for k in live if k not in waiting]
        t0 = clock()
        rows = [row_of[k] for k in stepping]
        act = batch.explore(obs[rows], stepping)
        actions[rows] = act
        t1 = clock()
        next_obs, reward, terminated, truncated, info = vec.step(actions)
        t2 = clock()
        term = np.asarray(terminated, bool)[rows]
        trunc = np.asarray(truncated, bool)[rows].copy()
        u_err2 = np.sum(np.square(np.asarray(info["u"], float) - np.asarray(
            info["u_oracle"], float)).reshape(vec.num_envs, -1), axis=1)
        for j, k in enumerate(stepping):
            m, r = members[k], rows[j]
            m.ret += float(reward[r])
            m.cost += float(info["cost"][r])
            m.length += 1
            m.u_err2 += float(u_err2[r])
            m.prog.env_steps += 1
            if restart and m.length >= max_steps:
                trunc[j] = True  # the episode's length in env steps is used
        done = trunc | (term & (not restart))
        losses = batch.observe(stepping, obs[rows], act, np.asarray(reward)[rows],
                               np.asarray(next_obs)[rows], term, done, defer=True)
        t3 = clock()
        _charge(members, stepping, losses, t0, t1, t2, t3)
        new_obs = np.array(next_obs, np.float32)
        obs[rows] = new_obs[rows]
        resets: dict[int, int] = {}  # row -> reset seed
        for j, k in enumerate(stepping):
            m = members[k]
            m.falls += int(term[j])
            if restart and term[j] and not trunc[j]:
                resets[rows[j]] = m.stream.draw()  # a new initial state, in the same episode
            elif term[j] or trunc[j]:
                waiting[k] = bool(term[j])
        if len(waiting) == len(live):  # every run's episode has ended: their top-ups, then
            t_flush = clock()          # their episode ends
            kept = batch.flush()
            _charge(members, list(kept), [kept[k] for k in kept], t_flush, t_flush, t_flush,
                    clock())
            for k, terminated_ in waiting.items():
                m = members[k]
                resets[row_of[k]] = m.stream.draw()  # before the checkpoint: a resume replays it
                _boundary(m, k, terminated_, batch, eval_env, eval_vec, curve_seeds,
                          oracle_curve_cost)
                if bar is not None:
                    bar.update(1)
                if not wants_more(m):
                    resets.pop(row_of[k])
                    if m.prog.episode >= m.cfg.episodes:
                        _complete(m, batch, k)
            waiting = {}
            live = [k for k in live if wants_more(members[k])]
        if resets:
            mask = np.zeros(vec.num_envs, bool)
            mask[list(resets)] = True
            seeds = [resets.get(r) for r in range(vec.num_envs)]
            reset_obs, _ = vec.reset(seed=seeds, options={"reset_mask": mask})
            obs[mask] = np.asarray(reset_obs, np.float32)[mask]


def _charge(members, stepping, losses, t0, t1, t2, t3) -> None:
    """A step's (or the waiting runs' top-ups') time, shared among its runs, and their
    losses."""
    n = max(len(stepping), 1)
    for j, k in enumerate(stepping):
        m = members[k]
        m.prog.add("action", (t1 - t0) / n)
        m.prog.add("env_step", (t2 - t1) / n)
        m.prog.add("update", (t3 - t2) / n)
        m.prog.train_time_s += (t3 - t0) / n
        if losses[j]:
            for key, v in losses[j].items():
                m.losses[key] = m.losses.get(key, 0.0) + v
            m.n_loss += 1


def _boundary(m: _Member, k: int, terminated: bool, batch, eval_env, eval_vec, curve_seeds,
              oracle_curve_cost) -> None:
    """Run ``m``'s episode end as the single loop does: metrics row, validation point (and
    the selected policy), checkpoint."""
    t_boundary, nested = time.perf_counter(), 0.0
    cfg, prog = m.cfg, m.prog
    prog.episode += 1
    row: dict[str, Any] = {
        "episode": prog.episode, "env_steps": prog.env_steps, "updates": m.agent.updates,
        "return": m.ret, "cost": m.cost, "length": m.length, "terminated": terminated,
        "falls": m.falls, "train_rms_u_minus_oracle": math.sqrt(m.u_err2 / m.length),
        "next_reset_seed": m.stream.last_seed,
    }
    for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
        row[key] = m.losses[key] / m.n_loss if m.n_loss else None
    synced = False
    if cfg.eval_every and (prog.episode % cfg.eval_every == 0 or prog.episode == cfg.episodes):
        batch.sync(k)
        synced = True
        t_eval = time.perf_counter()
        c = ev.mean_cost(ev.evaluate(eval_env, m.agent, curve_seeds, vec=eval_vec))
        dt = time.perf_counter() - t_eval
        prog.eval_time_s += dt
        prog.add("validation", dt)
        nested += dt
        row.update(eval_cost=c, oracle_cost=oracle_curve_cost,
                   eval_cost_ratio=ev.cost_ratio(c, oracle_curve_cost))
        if cfg.select == "best" and (prog.best_eval_cost is None or c <= prog.best_eval_cost):
            prog.best_episode, prog.best_eval_cost = prog.episode, c
            m.best = m.agent.policy_snapshot()
    row["wall_time_s"] = prog.train_time_s + prog.eval_time_s
    row.update({f"time_{p}_s": prog.profile.get(p, 0.0) for p in LOOP_PHASES})
    prog.rows.append(row)
    write_csv(m.run / rd.METRICS, prog.rows)
    done = prog.episode >= cfg.episodes
    if done or (cfg.checkpoint_every and prog.episode % cfg.checkpoint_every == 0):
        t_ckpt = time.perf_counter()
        if not synced:
            batch.sync(k)
        _save_checkpoint(m.run, cfg, prog, m.agent, m.stream, m.best,
                         rng=_rng(m, batch.gens[k]))
        dt = time.perf_counter() - t_ckpt
        prog.add("checkpoint", dt)
        nested += dt
    m.new_episode()
    prog.add("episode_end", time.perf_counter() - t_boundary - nested)
