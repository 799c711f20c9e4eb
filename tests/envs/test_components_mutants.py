"""envs/components where the mutation run (docs/mutation.md) found it unchecked: the friction
that ``randomize`` draws per episode, and what it refuses."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401


def test_randomized_friction_is_drawn_in_each_range_and_leaves_the_rest():
    ranges = {"viscous": (0.1, 0.3), "coulomb": (0.05, 0.15), "armature": (0.01, 0.02)}
    env = gym.make("dacph/Pendulum-v1", randomize=ranges).unwrapped
    plain = gym.make("dacph/Pendulum-v1").unwrapped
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
                           r"'armature', 'gear_error', 'actuator_lag', 'bias', 'gain_speed', "
                           r"'integrator'\)"),
    ({"viscous": (0.3, 0.1)}, r"randomize\['viscous'\] needs low <= high, got \(0.3, 0.1\)"),
])
def test_bad_randomize_is_refused_with_the_field_named(randomize, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", randomize=randomize)


def test_a_range_of_one_value_is_that_value():
    env = gym.make("dacph/Pendulum-v1", randomize={"viscous": (0.2, 0.2)}).unwrapped
    env.reset(seed=5)
    assert env.friction.viscous == 0.2


def test_an_empty_randomize_draws_nothing():
    env = gym.make("dacph/Pendulum-v1", randomize={}).unwrapped
    plain = gym.make("dacph/Pendulum-v1").unwrapped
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
        env = gym.make("dacph/Pendulum-v1", **kw)
        _, info = env.reset(seed=0, options={"qpos": [0.4], "qvel": [-0.3]})
        pi_c[name] = float(info["pi_c"][0])
    assert pi_c["adaptive"] == pytest.approx(pi_c["fixed"], abs=1e-12)
    assert abs(pi_c["adaptive"] - pi_c["default"]) > 1e-3


def test_a_delay_of_up_to_100_periods_is_accepted_and_101_refused():
    gym.make("dacph/Pendulum-v1", delay=100)
    with pytest.raises(ValueError, match="delay must be a whole number of control periods in "
                                         "0..100, got 101"):
        gym.make("dacph/Pendulum-v1", delay=101)


@pytest.mark.parametrize("kw", [dict(obs_noise=(0.02, 0.3)), dict(observe="q")])
def test_rows_that_are_not_reset_keep_their_measurement(kw):
    """A partial reset of the vector env measures the reset row anew; the other rows keep the
    noisy (or observed) state they measured at their last step, and step on from it as a twin
    env that was not reset does."""
    vecs = [gym.make_vec("dacph/Pendulum-v1", num_envs=3,
                         autoreset_mode=gym.vector.AutoresetMode.DISABLED, **kw) for _ in range(2)]
    zero = np.zeros((3, 1), np.float32)
    out = []
    for k, vec in enumerate(vecs):
        vec.reset(seed=4)
        for _ in range(4):
            obs, *_ = vec.step(zero)
        if k == 1:
            obs_r, _ = vec.reset(options={"reset_mask": np.array([False, True, False])})
            np.testing.assert_array_equal(obs_r[[0, 2]], obs[[0, 2]])
            assert not np.array_equal(obs_r[1], obs[1])
        out.append(vec.step(zero)[0])
    np.testing.assert_array_equal(out[1][[0, 2]], out[0][[0, 2]])


def test_torque_noise_draws_each_input_of_a_row_on_its_own():
    """The first step from the same state with and without the noise: the delivered inputs
    differ by one draw per input (a draw shared by both joints would differ by equal amounts)."""
    noisy = gym.make("dacph/Arm2-v1", torque_noise=0.5, fall="none")
    plain = gym.make("dacph/Arm2-v1", fall="none")
    noise = []
    for seed in range(6):
        for env in (noisy, plain):
            env.reset(seed=seed)
        a = np.zeros(2, np.float32)
        noise.append(noisy.step(a)[4]["u"] - plain.step(a)[4]["u"])
    noise = np.array(noise)
    assert np.abs(noise).max() > 0.1  # the noise is there
    assert np.abs(noise[:, 0] - noise[:, 1]).min() > 1e-6
