"""The task registry: names, designs and the reference costs it states."""
import functools

import numpy as np
import pytest

import envs
from agents import make_baseline
from experiments import evaluate as ev
from experiments import leaderboard

REQUIRED = ("pendulum", "cartpole", "arm2-reach", "arm2-track", "chain3-reach", "chain5-reach",
            "pendulum-hard", "cartpole-hard", "arm2-hard")


def test_every_required_task_is_registered():
    assert set(REQUIRED) <= set(envs.TASKS)
    for spec in envs.TASKS.values():
        assert spec.episodes >= 1 and spec.description and spec.reason


@functools.cache
def _rollouts(name, method):
    """The baseline ``method``'s episodes on the task's evaluation states (run once per file)."""
    return ev.evaluate(ev.make_env(name, method), make_baseline(method),
                       ev.eval_seeds(ev.EVAL_EPISODES))


#: the evaluation states recomputed per task: the first, the last and the two costliest for lhs
#: and for the oracle (where a fall or a saturation would show first)
RECOMPUTED = 4


def _recomputed_states(committed: dict[int, dict[str, float]]) -> list[int]:
    seeds = list(committed)
    costliest = [max(seeds, key=lambda s: committed[s][m]) for m in ("lhs", "oracle")]
    return sorted({seeds[0], seeds[-1], *costliest})


@pytest.mark.parametrize("name", list(envs.TASKS))
def test_reference_costs_are_reproduced(name):
    """`dacph list` prints the registry's lhs and oracle costs, and the committed leaderboard
    (leaderboard/references.csv, which dacph score reads instead of rerunning them) holds them
    with their per-state costs (leaderboard/states/): a few states of each task, recomputed now,
    give the committed costs, and the committed states' means give the registry's and
    references.csv's."""
    spec = envs.TASKS[name]
    assert spec.reference, f"{name} has no reference costs"
    committed = leaderboard.references()
    assert spec.id in committed, (f"{spec.id} has no row in leaderboard/references.csv: run "
                                  f"`dacph leaderboard --references --write` and commit it")
    assert committed[spec.id]["eval_states"] == ev.EVAL_EPISODES
    states = leaderboard.reference_states(spec.id)
    assert list(states) == ev.eval_seeds(ev.EVAL_EPISODES)
    for m in ("lhs", "oracle"):
        mean = float(np.mean([c[m] for c in states.values()]))
        assert mean == pytest.approx(committed[spec.id][m], rel=1e-12), (spec.id, m)
        assert mean == pytest.approx(spec.reference[m], rel=1e-6), (name, m, mean)
    assert committed[spec.id]["oracle"] > 1e-3  # a score divides by it: never about zero
    picked = _recomputed_states(states)
    assert 2 <= len(picked) <= RECOMPUTED
    got = leaderboard.compute_references([name], seeds=picked)[spec.id]["states"]
    for s in picked:
        for m in ("lhs", "oracle"):
            assert got[s][m] == pytest.approx(states[s][m], rel=1e-9), (spec.id, s, m, got[s][m])


@pytest.mark.parametrize("name", [n for n in envs.TASKS if n.endswith("-hard")])
def test_hard_variants_make_learning_the_rhs_matter(name):
    ref = envs.TASKS[name].reference
    assert ref["lhs"] >= 1.5 * ref["oracle"], (name, ref)


@pytest.mark.parametrize("name", ["pendulum-swingup", "cartpole-swingup"])
def test_the_energy_shaping_lhs_swings_up_and_balances_from_every_evaluation_state(name):
    """The nominal swing-up tasks' lhs alone: from hanging to upright (within 0.2 rad to the
    episode's end) within 10 s on all 50 evaluation states; on the hard variants it does not
    (test_hard_variants_make_learning_the_rhs_matter)."""
    rolls = _rollouts(name, "lhs")
    assert len(rolls) == 50 and all(r.metrics["upright_end"] for r in rolls)
    assert max(r.metrics["upright_s"] for r in rolls) < 10.0
    assert not any(r.metrics["hard_violation"] for r in rolls)


def test_the_hard_arms_oracle_holds_on_every_evaluation_state():
    """arm2-hard's motors are sized for its gear error: the oracle, which inverts the RHS, never
    saturates into a fall (with -30 % on 10 N.m motors it fell from 8 of the 50 states), so its
    reference cost is not a fall's boundary charge."""
    rolls = _rollouts("arm2-hard", "oracle")
    assert not any(r.metrics["hard_violation"] for r in rolls)
    assert len(rolls) == 50


def test_unknown_task_lists_the_known_ones():
    with pytest.raises(ValueError, match="unknown task 'hopper'; known tasks: pendulum, pendulum-hard"):
        envs.make("hopper")
    with pytest.raises(ValueError, match="known tasks: .*arm2-reach"):
        envs.make_vec("arm2", 4)


def test_a_task_design_applies_and_a_user_keyword_goes_on_top():
    env = envs.make("arm2-hard").unwrapped
    assert env.task.fall == "terminate" and env.task.reward_mode == "tolerance_effort"
    assert env.task.w.u == 0.002 and env.task.W.u == 0.01  # effort in the reward, a fifth
    assert env.base_friction.coulomb == 1.0 and env.base_friction.gear_error == pytest.approx(-0.5)
    # the hard arm's 20 N.m motors deliver arm2-reach's 10 N.m after the -50 % gear error
    assert np.all(env.action_space.high == 20.0) and np.all(env.plant.u_high == 20.0)
    env = envs.make("arm2-reach").unwrapped
    # the arms' design (arm2 and the chains): the momentum law with LQR gains (full matrices)
    # and its integral gain on e_q only; arm2 has 10 N.m motors, every chain motor >= 3 N.m
    assert type(env.lhs).__name__ == "MomentumLHS" and env.lhs.K_Ip is not None
    assert np.count_nonzero(env.lhs.K21 - np.diag(np.diag(env.lhs.K21))) > 0
    assert np.all(env.lhs.K_Ip[:, 2:] == 0) and np.all(np.diag(env.lhs.K_Ip[:, :2]) < 0)
    assert np.all(env.action_space.high == 10.0) and np.all(env.plant.u_high == 10.0)
    chain3 = envs.make("chain3-reach").unwrapped
    assert type(chain3.lhs).__name__ == "MomentumLHS" and chain3.lhs.K21.shape == (3, 3)
    assert np.count_nonzero(chain3.lhs.K21 - np.diag(np.diag(chain3.lhs.K21))) > 0
    assert np.all(chain3.lhs.K_Ip[:, 3:] == 0) and np.all(np.diag(chain3.lhs.K_Ip[:, :3]) < 0)
    assert chain3.plant.u_high.min() == 3.0 and chain3.task.w.u == 0.002
    assert envs.make("arm2-hard", reward="port").unwrapped.task.reward_mode == "port"
    # the cart-pole's LQR integrates the cart's position; the hard variant's plain LQR does not
    cart, cart_hard = envs.make("cartpole").unwrapped, envs.make("cartpole-hard").unwrapped
    assert type(cart.lhs).__name__ == "LQRLHS" and cart.lhs.K_Ip is not None
    assert np.count_nonzero(cart.lhs.K_Ip) == 1 and cart.lhs.K_Ip[0, 0] != 0  # cart force, from z_x
    assert cart_hard.lhs.K_Ip is None
    chain = envs.make("chain5-reach").unwrapped
    assert chain.n == 5 and np.all(chain.task.fall_limit == envs.registry.ARM_FALL_LIMIT)


def test_training_only_keywords_apply_to_training_episodes_alone():
    """The arms' training episodes run their full length; their evaluation still ends at a fall
    (and charges the boundary cost), and a user keyword wins over both."""
    spec = envs.TASKS["arm2-reach"]
    assert spec.training == {"fall": "none"}
    assert ev.make_env("arm2-reach", "dac").unwrapped.task.fall == "terminate"
    assert ev.make_env("arm2-reach", "dac", training=True).unwrapped.task.fall == "none"
    assert ev.make_env("arm2-reach", "dac", {"fall": "terminate"}, training=True
                       ).unwrapped.task.fall == "terminate"
    assert ev.make_env("pendulum", "dac", training=True).unwrapped.task.fall == "terminate"


def test_a_methods_own_keywords_apply_to_that_method_alone():
    """The arms' residual runs with du in +-30 % of the motors' half range (arm2-hard's in 60 %,
    its training and its evaluation); dac and the references never see the keyword, and a
    user's value wins."""
    for name, scale in (("arm2-reach", 0.3), ("arm2-hard", 0.6), ("chain3-reach", 0.3)):
        assert envs.TASKS[name].methods == {"residual": {"residual_scale": scale}}
        for training in (False, True):
            res = ev.make_env(name, "residual", training=training).unwrapped
            assert res.residual_scale == scale
            assert np.allclose(res.action_space.high, scale * res.plant.u_high)
    assert np.all(ev.make_env("arm2-reach", "dac").unwrapped.action_space.high == 10.0)
    assert ev.make_env("arm2-reach", "lhs").unwrapped.method == "dac"  # the references run as dac
    assert ev.make_env("arm2-reach", "residual", {"residual_scale": 1.0}
                       ).unwrapped.residual_scale == 1.0
    assert ev.make_env("pendulum", "residual").unwrapped.residual_scale == 1.0
