"""randomize's design fields: the LHS design drawn per episode (gain_speed, integrator), what
reaches the policy (Pi_c of the drawn design, nothing else), info ``lhs_design``, and what is
refused."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from dacph import Reference

DESIGN = {"gain_speed": (0.4, 2.5), "integrator": 0.5}


def _draws(env, seeds):
    out = []
    for s in seeds:
        _, info = env.reset(seed=s)
        out.append(info["lhs_design"])
    return out


def test_each_episode_draws_its_design_within_the_range_and_pi_c_follows_it():
    env = gym.make("dacph/Pendulum-v1", randomize=DESIGN).unwrapped
    plain = gym.make("dacph/Pendulum-v1").unwrapped
    speeds, ons = [], []
    for seed in range(30):
        obs, info = env.reset(seed=seed)
        d = info["lhs_design"]
        s, on = d["gain_speed"], d["integrator"]
        assert 0.4 <= s <= 2.5 and on in (0.0, 1.0)
        speeds.append(s)
        ons.append(on)
        law = env.lhs
        # the drawn design: the paper's gains made s times as fast, K_I scaled with them
        np.testing.assert_allclose(law.K21, [[-0.5 * s ** 2]], rtol=1e-12)
        np.testing.assert_allclose(law.K22, [[-1.5 * s]], rtol=1e-12)
        if on:
            np.testing.assert_allclose(law.K_Ip, [[-1.5 * s ** 3, -2.0 * s ** 2]], rtol=1e-12)
        else:
            assert law.K_Ip is None
        # the observation is (q, p, Pi_c) as without randomization, Pi_c the drawn law's
        assert obs.shape == plain.observation_space.shape
        q = info["qpos"]
        pi = law.pi_c(q, env.ph.momentum(q, info["qvel"]), Reference.hold(np.zeros(1)))
        np.testing.assert_allclose(obs[-1], pi[0], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(info["next_pi_c"], pi, rtol=1e-9)
    assert set(ons) == {0.0, 1.0}
    assert max(speeds) / min(speeds) > 3  # spread over the range (log-uniform)
    assert sum(s < 1 for s in speeds) > 5 and sum(s > 1 for s in speeds) > 5


def test_the_design_is_reproducible_and_drawn_after_the_friction():
    both = gym.make("dacph/Pendulum-v1", randomize={"coulomb": (0.0, 0.3), **DESIGN}).unwrapped
    friction = gym.make("dacph/Pendulum-v1", randomize={"coulomb": (0.0, 0.3)}).unwrapped
    for seed in (3, 4):
        _, a = both.reset(seed=seed)
        friction.reset(seed=seed)
        assert both.friction == friction.friction  # the friction stream is the friction-only one
        _, b = both.reset(seed=seed)
        assert a["lhs_design"] == b["lhs_design"]
    # a step keeps the episode's design
    _, info = both.reset(seed=7)
    step = both.step(both.action_space.sample())[4]
    assert step["lhs_design"] == info["lhs_design"]


def test_integrator_probability_zero_and_one_and_the_eigenvalues_scale_with_the_speed():
    never = gym.make("dacph/Pendulum-v1", randomize={"integrator": 0.0}).unwrapped
    always = gym.make("dacph/Pendulum-v1", randomize={"integrator": 1.0}).unwrapped
    assert {d["integrator"] for d in _draws(never, range(8))} == {0.0}
    assert {d["integrator"] for d in _draws(always, range(8))} == {1.0}
    assert "gain_speed" not in _draws(always, [0])[0]
    # the integrator-augmented loop's eigenvalues are the nominal ones times the speed
    cfg = always.loop.cfg
    base = np.sort_complex(cfg.design(1.0, True).eigenvalues_integrator)
    fast = np.sort_complex(cfg.design(2.0, True).eigenvalues_integrator)
    np.testing.assert_allclose(fast, 2.0 * base, atol=1e-9)


def test_arm2_hard_draws_its_own_lqr_design_and_the_cartpole_its_lqr():
    from experiments import evaluate as ev  # noqa: PLC0415

    env = ev.make_env("arm2-hard", "dac", {"randomize": DESIGN}).unwrapped
    cfg = env.loop.cfg
    K21, K22 = (np.asarray(g) for g in cfg.gains)
    for seed in range(6):
        (d,) = _draws(env, [seed])
        s = d["gain_speed"]
        np.testing.assert_allclose(env.lhs.K21, s ** 2 * K21, rtol=1e-12)
        np.testing.assert_allclose(env.lhs.K22, s * K22, rtol=1e-12)
        assert (env.lhs.K_Ip is not None) == (d["integrator"] == 1.0)
    cart = gym.make("dacph/CartPole-v1", randomize={"gain_speed": (2.0, 2.0)}).unwrapped
    cart.reset(seed=0)
    Q, R = cart.loop.cfg.gains
    from dacph import LQRLHS  # noqa: PLC0415

    want = LQRLHS(cart.ph, np.diag(np.asarray(Q, float)), R / 16.0)
    np.testing.assert_allclose(cart.lhs.K, want.K, rtol=1e-9)


@pytest.mark.parametrize("kwargs, match", [
    (dict(randomize={"gain_speed": (0.0, 2.0)}),
     r"randomize\['gain_speed'\] needs finite numbers 0 < low <= high .*got \(0.0, 2.0\)"),
    (dict(randomize={"gain_speed": (2.0, 1.0)}), r"randomize\['gain_speed'\] needs low <= high"),
    (dict(randomize={"gain_speed": (1.0, float("inf"))}), r"got \(1.0, inf\)"),
    (dict(randomize={"integrator": 1.5}),
     r"randomize\['integrator'\] must be a probability in \[0, 1\].*got 1.5"),
    (dict(randomize={"integrator": True}), r"must be a probability .*got True"),
    (dict(lhs="computed_torque", randomize={"integrator": 0.5}),
     r"randomize\['integrator'\] applies to the momentum law .*lhs='computed_torque'"),
    (dict(method="e2e", randomize={"gain_speed": (0.5, 2.0)}),
     r"applies to methods dac and residual .*got method 'e2e'"),
    (dict(gain_schedule=[[-0.5, -1.5], [-2.0, -5.0]], randomize={"gain_speed": (0.5, 2.0)}),
     r"do not apply with gain_schedule or adaptive"),
    (dict(adaptive=True, randomize={"integrator": 0.5}),
     r"do not apply with gain_schedule or adaptive"),
])
def test_bad_design_draws_are_refused_with_the_value_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **kwargs)


def test_the_swingup_law_refuses_design_draws():
    with pytest.raises(ValueError, match="not the energy-shaping swing-up law"):
        gym.make("dacph/PendulumSwingup-v1", randomize={"gain_speed": (0.5, 2.0)})


def test_evaluation_records_each_episodes_design_batched_or_not():
    """eval.csv's lhs_design_* columns: the episode's draw, the same whether the episodes ran as
    one batch on the vector env or one after another."""
    from agents import make_baseline  # noqa: PLC0415
    from experiments import evaluate as ev  # noqa: PLC0415

    env = gym.make("dacph/Pendulum-v1", randomize=DESIGN, episode_seconds=0.3)
    seeds = ev.eval_seeds(4)
    batched = ev.evaluate(env, make_baseline("lhs"), seeds)
    one_by_one = ev.evaluate(env, make_baseline("lhs"), seeds, batched=False)
    want = [_draws(env.unwrapped, [s])[0] for s in seeds]
    for rolls in (batched, one_by_one):
        got = [{k[len("lhs_design_"):]: v for k, v in r.metrics.items()
                if k.startswith("lhs_design_")} for r in rolls]
        assert got == want
    assert len({d["gain_speed"] for d in want}) == 4
