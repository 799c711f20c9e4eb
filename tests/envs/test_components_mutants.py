"""envs/components where the mutation run (docs/mutation.md) found it unchecked: the friction
that ``randomize`` draws per episode, and what it refuses."""
from __future__ import annotations

import gymnasium as gym
import pytest

import envs  # noqa: F401


def test_randomized_friction_is_drawn_in_each_range_and_leaves_the_rest():
    ranges = {"viscous": (0.1, 0.3), "coulomb": (0.05, 0.15), "armature": (0.01, 0.02)}
    env = gym.make("dacph/Pendulum-v0", randomize=ranges).unwrapped
    plain = gym.make("dacph/Pendulum-v0").unwrapped
    plain.reset(seed=0)
    draws = {k: [] for k in ranges}
    for seed in range(12):
        env.reset(seed=seed)
        for k in ranges:
            draws[k].append(float(env.friction.__dict__[k]))
        assert env.friction.gear_error == plain.friction.gear_error
        assert env.friction.bias == plain.friction.bias
    for k, (lo, hi) in ranges.items():
        assert all(lo <= v <= hi for v in draws[k]), (k, draws[k])
        assert max(draws[k]) - min(draws[k]) > 0.4 * (hi - lo)  # spread over the range
    # the fields drawn independently of one another (not one number scaled)
    assert len({round((v - 0.1) / 0.2 - (c - 0.05) / 0.1, 9)
                for v, c in zip(draws["viscous"], draws["coulomb"])}) > 1
    env.reset(seed=3)
    again = float(env.friction.viscous)
    env.reset(seed=3)
    assert float(env.friction.viscous) == again == draws["viscous"][3]


@pytest.mark.parametrize("randomize, match", [
    ({"mass": (0.5, 2.0)}, r"cannot randomize 'mass'; accepted: \('viscous', 'coulomb', "
                           r"'armature', 'gear_error', 'actuator_lag', 'bias'\)"),
    ({"viscous": (0.3, 0.1)}, r"randomize\['viscous'\] needs low <= high, got \(0.3, 0.1\)"),
])
def test_bad_randomize_is_refused_with_the_field_named(randomize, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v0", randomize=randomize)


def test_an_empty_randomize_draws_nothing():
    env = gym.make("dacph/Pendulum-v0", randomize={}).unwrapped
    plain = gym.make("dacph/Pendulum-v0").unwrapped
    env.reset(seed=1)
    plain.reset(seed=1)
    assert env.friction == plain.friction
    env.reset(seed=2)
    assert env.friction == plain.friction


def test_the_adaptive_law_starts_from_the_given_gains():
    """At an episode's start the adaptive LHS holds the nominal model, so its Pi_c is the fixed
    law's of the same gains, and not the default gains' Pi_c."""
    gains = (-2.0, -5.0)
    pi_c = {}
    for name, kw in {"adaptive": dict(adaptive=True, gains=gains), "fixed": dict(gains=gains),
                     "default": dict(adaptive=True)}.items():
        env = gym.make("dacph/Pendulum-v0", **kw)
        _, info = env.reset(seed=0, options={"qpos": [0.4], "qvel": [-0.3]})
        pi_c[name] = float(info["pi_c"][0])
    assert pi_c["adaptive"] == pytest.approx(pi_c["fixed"], abs=1e-12)
    assert abs(pi_c["adaptive"] - pi_c["default"]) > 1e-3
