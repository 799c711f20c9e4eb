"""Property-based tests (hypothesis) over environment keywords, reset options and actions.

Whatever a user passes, the only exception is a ValueError with a message, raised at
construction, at reset or at step; observations are always finite; a plant that diverges ends
its episode with ``diverged=True``; and after any refused call the next reset works.
"""
from __future__ import annotations

import math
import os

import gymnasium as gym
import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import envs  # noqa: F401  (registers the ids)

#: examples per property (DACPH_HYPOTHESIS_EXAMPLES=1000 for a longer search)
EXAMPLES = int(os.environ.get("DACPH_HYPOTHESIS_EXAMPLES", 60))
IDS = {"dacph/Pendulum-v1": 1, "dacph/CartPole-v1": 2, "dacph/Arm2-v1": 2}
#: bad numbers of every kind: NaN, infinities, negative, zero, a bool, a string
BAD = st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, True, "x", None])
NUM = st.floats(allow_nan=True, allow_infinity=True, width=32)

KEYWORDS = {
    "method": st.sampled_from(["dac", "e2e", "residual", "lhs", "oracle", "ppo"]),
    "reward": st.sampled_from(["state", "port", "both", "tolerance", "tolerance_effort",
                               "alive", "sparse"]),
    "fall": st.sampled_from(["terminate", "none", "restart", "explode"]),
    "control_period": st.one_of(st.sampled_from([0.01, 0.02, 0.05, 0.0015]), BAD),
    "episode_seconds": st.one_of(st.sampled_from([0.05, 0.2]), BAD),
    "gains": st.one_of(st.lists(NUM, min_size=1, max_size=3), BAD),
    "reward_weights": st.one_of(st.lists(NUM, min_size=3, max_size=6), BAD),
    "tolerance_margin": st.one_of(st.sampled_from([0.05, 1.0]), BAD),
    "tolerance_sigmoid": st.sampled_from(["gaussian", "linear", "square"]),
    "friction_scale": st.one_of(st.sampled_from([0.5, 2.0]), BAD),
    "residual_scale": st.one_of(st.sampled_from([0.2, 1.0, 1.5]), BAD),
    "friction": st.one_of(st.fixed_dictionaries({}, optional={
        "viscous": NUM, "coulomb": NUM, "gear_error": NUM, "torque_limit": NUM,
        "actuator_lag": NUM}), BAD),
    "fall_limit": st.one_of(st.sampled_from([0.3, 1.0]), BAD),
    "observe": st.sampled_from(["state", "q", "qdot"]),
    "observer_pole": st.one_of(st.sampled_from([0.0, 0.5, 0.99]), BAD),
}


@st.composite
def env_kwargs(draw):
    keys = draw(st.lists(st.sampled_from(sorted(KEYWORDS)), max_size=4, unique=True))
    return {k: draw(KEYWORDS[k]) for k in keys}


def _make(env_id, kw):
    """The env, or None when construction refused the keywords with a ValueError."""
    try:
        return gym.make(env_id, **kw).unwrapped
    except ValueError as e:
        assert str(e), "a ValueError without a message"
        return None


def _finite(obs) -> bool:
    return bool(np.isfinite(np.asarray(obs, float)).all())


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(env_id=st.sampled_from(sorted(IDS)), kw=env_kwargs(), seed=st.integers(0, 2**31 - 1))
def test_any_keywords_construct_or_are_refused_with_a_value_error(env_id, kw, seed):
    env = _make(env_id, kw)
    assume(env is not None)  # refusals are checked in _make; no valid example at all fails the test
    obs, _ = env.reset(seed=seed)
    assert _finite(obs) and env.observation_space.shape == obs.shape


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(env_id=st.sampled_from(sorted(IDS)), method=st.sampled_from(["dac", "e2e", "residual"]),
       qpos=st.one_of(st.lists(NUM, min_size=1, max_size=3), NUM, st.just("a")),
       qvel=st.one_of(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=3), st.none()),
       actions=st.lists(st.one_of(st.lists(NUM, min_size=1, max_size=3), st.just("x")),
                        min_size=1, max_size=8))
def test_any_reset_options_and_actions_give_finite_observations_or_a_value_error(
        env_id, method, qpos, qvel, actions):
    env = gym.make(env_id, method=method, episode_seconds=0.2).unwrapped
    options = {"qpos": qpos} if qvel is None else {"qpos": qpos, "qvel": qvel}
    try:
        obs, _ = env.reset(seed=0, options=options)
    except ValueError as e:
        assert "reset option" in str(e)
        obs, _ = env.reset(seed=0)  # a refused reset leaves the env usable
    assert _finite(obs)
    for a in actions:
        try:
            obs, reward, terminated, truncated, info = env.step(a)
        except ValueError as e:
            assert str(e).startswith("action must")
            obs, _ = env.reset(seed=1)  # the next reset works after a refused step
            assert _finite(obs)
            continue
        assert _finite(obs) and math.isfinite(reward) and math.isfinite(float(info["cost"]))
        if info["diverged"]:
            assert terminated, "a diverged plant must end its episode"
        if terminated or truncated:
            obs, _ = env.reset(seed=2)
            assert _finite(obs)


def test_a_diverging_plant_ends_the_episode_with_diverged_true():
    """An arm started at 4000 rad/s on one joint leaves MuJoCo's range within a step or two:
    the episode ends, diverged is set, the observation is the last finite one, and the next
    reset is clean."""
    env = gym.make("dacph/Arm2-v1", fall="none").unwrapped
    env.reset(seed=0, options={"qpos": [0.0, 0.0], "qvel": [4e3, 0.0]})
    for _ in range(5):
        obs, reward, terminated, _, info = env.step(np.zeros(2, np.float32))
        if terminated:
            break
    assert terminated and info["diverged"] and _finite(obs) and math.isfinite(reward)
    obs, info = env.reset(seed=0)
    assert _finite(obs) and not info["diverged"]
