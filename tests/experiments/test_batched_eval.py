"""Batched evaluation (one vector-env rollout of the fixed states) gives the sequential numbers.

The sequential path (``batched=False``) runs ``run_episode`` on the single Gymnasium env, seed
after seed; the batched one resets one vector-env row per seed and calls the policy once per
step on the whole batch. Every metric of every episode is compared.

Tolerances: the baselines, and any policy called row by row, agree to 1e-9 (in practice the
costs are bit-identical; the vector env's batched Pinocchio calls round a few quantities of the
cart-pole differently, 1e-15 relative). A SAC network called on a batch rounds its float32
matmul differently from the same network on one row (an ulp of the action; measured 3e-7 to
8e-7 N.m), and a rollout carries that on: its metrics agree to 1e-4, its costs to 1e-5
(measured at most 4e-6, on pendulum-hard's Coulomb friction), and the per-row SAC, the same
network without that rounding difference, agrees to 1e-9.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.data import Bounded, Unbounded

from agents import SACAgent, SACConfig, make_baseline
from agents.policy import act_batch, row_info, takes_batch
from experiments import evaluate as ev

SEEDS = ev.eval_seeds(5)
TASKS = ("pendulum", "cartpole", "arm2-reach")
#: the baselines' episodes: 2 s, not the tasks' 10 s and 5 s (they never fall: every row runs
#: to the time limit either way); the SAC policies and the features run the tasks' own
SHORT = {"episode_seconds": 2}


#: training runs on one torch thread (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_thread")


def _fresh_sac(task: str, method: str) -> SACAgent:
    """A freshly initialized SAC agent (the default SACConfig: 256x256) for ``method``."""
    env = ev.make_env(task, method)
    box, obs_shape = env.action_space, env.observation_space.shape
    torch.manual_seed(0)
    return SACAgent(SACConfig(), observation_spec=Unbounded(shape=obs_shape, dtype=torch.float32),
                    action_spec=Bounded(low=torch.as_tensor(box.low),
                                        high=torch.as_tensor(box.high), shape=box.shape,
                                        dtype=torch.float32),
                    name=method, zero_initial_action=method == "residual")


class Counting:
    """A batched policy that counts its calls and the rows of each."""

    batched = True

    def __init__(self, inner):
        self.inner, self.name, self.calls, self.rows = inner, inner.name, 0, []

    def act(self, obs, info):
        self.calls += 1
        self.rows.append(len(obs))
        return self.inner.act(obs, info)


class RowByRow:
    """A policy without batch support: the evaluation must call it on single rows."""

    batched = False

    def __init__(self, inner):
        self.inner, self.name, self.calls = inner, inner.name, 0

    def act(self, obs, info):
        assert obs.ndim == 1
        assert all(np.ndim(v) <= 1 for v in info.values() if not isinstance(v, dict))
        self.calls += 1
        return self.inner.act(obs, info)


def _compare(seq, bat, *, rtol, cost_rtol, what):
    assert [r.seed for r in seq] == [r.seed for r in bat] == SEEDS, what
    for a, b in zip(seq, bat):
        assert a.metrics.keys() == b.metrics.keys(), what
        for k, v in a.metrics.items():
            w, where = b.metrics[k], f"{what} seed {a.seed} {k}"
            if isinstance(v, (bool, np.bool_)) or k == "length":
                assert v == w, where
            else:
                tol = cost_rtol if k in ("cost", "return") else rtol
                assert w == pytest.approx(v, rel=tol, abs=1e-12), where


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("method", ("lhs", "oracle"))
def test_baselines_batched_equal_sequential(task, method):
    env, policy = ev.make_env(task, method, SHORT), make_baseline(method)
    assert takes_batch(policy)
    seq = ev.evaluate(env, policy, SEEDS, batched=False)
    bat = ev.evaluate(env, policy, SEEDS)
    _compare(seq, bat, rtol=1e-9, cost_rtol=1e-9, what=f"{task}/{method}")
    assert [r.metrics["cost"] for r in bat] == pytest.approx(
        [r.metrics["cost"] for r in ev.evaluate(env, policy, SEEDS)], rel=0, abs=0), "repeatable"


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("method", ("dac", "e2e", "residual"))
def test_fresh_sac_batched_equals_sequential(task, method):
    agent = _fresh_sac(task, method)
    env = ev.make_env(task, method)
    assert takes_batch(agent)
    seq = ev.evaluate(env, agent, SEEDS, batched=False)
    bat = ev.evaluate(env, agent, SEEDS)
    _compare(seq, bat, rtol=1e-4, cost_rtol=1e-5, what=f"{task}/{method} batched SAC")
    rows = RowByRow(agent)
    per_row = ev.evaluate(env, rows, SEEDS)
    _compare(seq, per_row, rtol=1e-9, cost_rtol=1e-9, what=f"{task}/{method} per-row SAC")
    lengths = [r.metrics["length"] for r in seq]
    # a row is called only while its episode runs: one call per step of each episode
    assert rows.calls == sum(lengths)
    max_steps = env.unwrapped.max_steps
    if method == "residual":  # du = 0 at the start: the LHS law, full episodes
        assert lengths == [max_steps] * len(SEEDS)
    else:  # an untrained policy falls, at different steps: rows end at their own time
        assert all(r.metrics["terminated"] for r in seq) and len(set(lengths)) > 1
        assert max(lengths) < max_steps


def test_traced_episodes_run_sequentially_and_the_rest_as_a_batch():
    env, policy = ev.make_env("pendulum", "oracle"), make_baseline("oracle")
    seq = ev.evaluate(env, policy, SEEDS, batched=False)
    done = []
    mixed = ev.evaluate(env, policy, SEEDS, keep_traces=2, on_episode=done.append)
    assert done == list(range(len(SEEDS)))
    assert [r.qpos is not None for r in mixed] == [True, True, False, False, False]
    assert mixed[0].qpos.shape == (seq[0].metrics["length"] + 1, 1) and len(mixed[0].infos) == 200
    _compare(seq, mixed, rtol=1e-9, cost_rtol=1e-9, what="pendulum/oracle keep_traces=2")
    # more seeds than rows: turns of num_envs rows, the last one padded
    vec = ev.vector_like(ev.make_env("pendulum", "oracle"), 2)
    _compare(seq, ev.evaluate(env, policy, SEEDS, vec=vec), rtol=1e-9, cost_rtol=1e-9,
             what="pendulum/oracle in turns of 2")


def test_evaluate_policy_batched_equals_sequential_with_its_oracle():
    """To rounding: the arm's full-matrix LQR gains sum in another order in the batch (relative
    differences of about 3e-16 measured)."""
    a = ev.evaluate_policy("arm2-reach", "lhs", make_baseline("lhs"), episodes=3, batched=False)
    b = ev.evaluate_policy("arm2-reach", "lhs", make_baseline("lhs"), episodes=3)
    for seq, bat in zip(a[:2], b[:2]):
        assert [r.seed for r in seq] == [r.seed for r in bat] == ev.eval_seeds(3)
        for x, y in zip(seq, bat):
            assert x.metrics.keys() == y.metrics.keys()
            for k, v in x.metrics.items():
                assert y.metrics[k] == pytest.approx(v, rel=1e-12, abs=1e-15), (x.seed, k)
    sa, sb = ev.eval_summary(*a[:2]), ev.eval_summary(*b[:2])
    assert sa.keys() == sb.keys()
    assert sb == pytest.approx(sa, rel=1e-12, abs=1e-15)


def test_act_batch_calls_a_batched_policy_once_and_others_per_row():
    vec = ev.vector_like(ev.make_env("arm2-reach", "oracle"), 3)
    obs, info = vec.reset(seed=SEEDS[:3])
    oracle = make_baseline("oracle")
    batched = Counting(oracle)
    a = act_batch(batched, obs, info)
    assert batched.calls == 1 and batched.rows == [3]  # the whole batch in one call
    assert a.shape == (3, 2) and a.dtype == np.float32
    per_row = RowByRow(oracle)
    fill = np.array([7.0, -7.0], np.float32)
    b = act_batch(per_row, obs, info, rows=np.array([0, 2]), fill=fill)
    assert per_row.calls == 2
    np.testing.assert_array_equal(b[[0, 2]], a[[0, 2]])
    np.testing.assert_array_equal(b[1], fill)
    r = row_info(info, 1)
    np.testing.assert_array_equal(r["next_u_oracle"], info["next_u_oracle"][1])
    assert r["reward_terms"] == {}


@pytest.mark.parametrize("env_kwargs", [
    {"shield": "cbf"}, {"observe": "q"}, {"mass_scale": 1.5, "adaptive": True},
    {"obs_noise": (0.01, 0.1), "delay": 1, "impulse": (2.0, 1.0)}])
def test_every_feature_evaluates_as_a_batch_with_the_sequential_numbers(env_kwargs):
    env, policy = ev.make_env("pendulum", "oracle", env_kwargs), make_baseline("oracle")
    seq = ev.evaluate(env, policy, SEEDS, batched=False)
    bat = ev.evaluate(env, policy, SEEDS)
    for r in seq + bat:  # a timing, not a result
        r.metrics.pop("shield_median_solve_ms", None)
    _compare(seq, bat, rtol=1e-9, cost_rtol=1e-9, what=f"pendulum/oracle {env_kwargs}")
    if "shield" in env_kwargs:
        assert "shield_intervention_fraction" in bat[0].metrics
