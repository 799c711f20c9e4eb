"""The classical references (agents/references.py): their laws, batches and committed gains."""
from __future__ import annotations

import numpy as np
import pytest

from agents.references import LQRPolicy, PDPolicy, _Plant, lqr_gain, make_reference
from experiments import evaluate as ev
from experiments.references import load_baselines, load_gains, make_tuned


def _costs_batched(task, policy_for, seeds, env_kwargs=None):
    env = ev.make_env(task, "oracle", env_kwargs)
    vec = ev.vector_like(env, len(seeds))
    return [r.metrics["cost"] for r in ev.evaluate_batch(vec, policy_for(vec), seeds)]


#: episodes of 2 s (the tasks' are 5 s and 10 s) where a batch is compared with the single env
#: step by step, not with the committed costs
SHORT = {"episode_seconds": 2}


@pytest.mark.parametrize("task,name,gains", [
    ("pendulum", "pd", {"kp": 10.0, "kd": 3.0}),
    ("arm2-track", "lqr", {"q_scale": 1.0, "p_scale": 1.0}),
    ("cartpole", "pd", {"kp": 1.0, "kd": 1.0}),
])
def test_batch_is_the_single_env_row_for_row(task, name, gains):
    seeds = ev.eval_seeds(3)
    batched = _costs_batched(task, lambda vec: make_reference(name, vec, gains), seeds, SHORT)
    env = ev.make_env(task, "oracle", SHORT)
    single = [ev.run_episode(env, make_reference(name, env, gains), seed=s).metrics["cost"]
              for s in seeds]
    np.testing.assert_allclose(batched, single, rtol=1e-9)


def test_pd_is_gravity_compensated_pd_on_the_momentum_error():
    env = ev.make_env("arm2-reach", "oracle")
    _, info = env.reset(seed=ev.eval_seeds(1)[0])
    pol = PDPolicy(env, {"kp": 7.0, "kd": 2.0})
    n = 2
    q, p, q_d = info["x"][:n], info["x"][n:], info["x_d"][:n]
    ph = env.unwrapped.ph
    want = np.linalg.solve(ph.B, ph.gravity(q) - 7.0 * (q - q_d) - 2.0 * p)
    want = np.clip(want, env.action_space.low, env.action_space.high)
    np.testing.assert_allclose(pol.act(None, info), want, rtol=1e-6)


def test_lqr_gain_stabilizes_the_sampled_linearization_with_the_true_friction():
    for task in ("pendulum-hard", "cartpole-hard", "arm2-hard"):
        env = ev.make_env(task, "oracle")
        plant = _Plant(env)
        assert plant.gain == pytest.approx(1.0 + env.unwrapped.base_friction.gear_error)
        q_eq = np.zeros(plant.n)
        K = lqr_gain(plant, q_eq, 1.0, 1.0)
        A, Bc = plant.linearization(q_eq)
        from scipy.linalg import expm
        nx, nu = A.shape[0], Bc.shape[1]
        E = expm(np.block([[A, Bc], [np.zeros((nu, nx + nu))]]) * plant.Ts)
        Ad, Bd = E[:nx, :nx], E[:nx, nx:]
        assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ K))) < 1.0
        assert np.max(np.abs(np.linalg.eigvals(Ad))) > 1.0 or task == "arm2-hard"


def test_bad_gains_and_envs_are_refused():
    env = ev.make_env("pendulum", "oracle")
    with pytest.raises(ValueError, match="takes the gains"):
        make_reference("pd", env, {"kp": 1.0})
    with pytest.raises(ValueError, match="must be a finite number > 0"):
        make_reference("lqr", env, {"q_scale": -1.0, "p_scale": 1.0})
    with pytest.raises(ValueError, match="unknown reference controller"):
        make_reference("pid", env, {})
    with pytest.raises(ValueError, match="method='dac'"):
        make_reference("pd", ev.make_env("pendulum", "e2e"), {"kp": 1.0, "kd": 1.0})
    with pytest.raises(ValueError, match="needs a dacph environment"):
        LQRPolicy(object(), {"q_scale": 1.0, "p_scale": 1.0})


@pytest.mark.parametrize("task", ["pendulum", "arm2-reach", "pendulum-swingup"])
def test_committed_gains_reproduce_their_evaluation_costs(task):
    data = load_baselines(task)
    assert data["procedure"]["budget"] == len(data["references"]["pd"]["evaluations"])
    assert not set(data["procedure"]["tuning_seeds"]) & set(data["evaluation"]["seeds"])
    seeds = data["evaluation"]["seeds"][:3]
    for name in ("pd", "lqr"):
        assert load_gains(task, name) == data["references"][name]["gains"]
        got = _costs_batched(task, lambda vec: make_tuned(task, name, vec), seeds)
        np.testing.assert_allclose(got, data["evaluation"]["cost"][name][:3], rtol=1e-9)
    # the tuned gains are the search's best point
    for name in ("pd", "lqr"):
        ref = data["references"][name]
        assert ref["tuning_cost"] == min(e["cost"] for e in ref["evaluations"])
