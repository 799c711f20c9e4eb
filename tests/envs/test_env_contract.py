"""Contract tests looped over every registered id (in the manner of dm_control's suite_test)."""
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs

IDS = sorted({spec.env_id for spec in envs.TASKS.values()})
REQUIRED = {"x", "x_d", "pi_c", "pi", "u", "u_oracle", "reward_terms", "constraint_violation", "diverged"}


#: the warnings of Gymnasium's check_env that these envs give by design (the start of each
#: message, after gymnasium's colour code and "WARN: "), with the reason
EXPECTED_CHECK_ENV_WARNINGS = {
    # the action is the physical input (N.m, N) in the plant's own range, e.g. +-15 N.m: the
    # agents scale it themselves, and the oracle, lhs and recordings read it in those units
    "For Box action spaces, we recommend using a symmetric and normalized space":
        "actions are in physical units",
    # the observation holds errors and momenta, which have no finite bound before a fall
    "A Box observation space minimum value is -infinity": "unbounded observation",
    "A Box observation space maximum value is infinity": "unbounded observation",
}


def _raise_on_unexpected_warnings() -> None:
    """Inside a catch_warnings block: every warning raises, but the expected ones."""
    warnings.simplefilter("error")
    for start in EXPECTED_CHECK_ENV_WARNINGS:  # gymnasium's logger colours its messages
        warnings.filterwarnings("ignore", message=rf"(\x1b\[\d+m)?(WARN: )?{re.escape(start)}",
                                category=UserWarning)


@pytest.mark.parametrize("method", envs.METHODS)
@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id, method):
    """check_env raises on any warning but the expected ones: its findings on dtypes,
    observations outside the space, determinism of reset and step come as warnings."""
    with warnings.catch_warnings():
        _raise_on_unexpected_warnings()
        check_env(gym.make(env_id, method=method).unwrapped, skip_render_check=True)


def test_an_unexpected_check_env_warning_fails_the_check():
    """The filter above lets only the expected warnings through: a terminated flag that is an
    int, not a bool (a finding check_env only warns about), raises."""
    class IntTerminated(gym.Env):  # not a wrapper: check_env warns about wrappers too
        def __init__(self, env):
            self.env = env
            self.action_space, self.observation_space = env.action_space, env.observation_space

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self.env.reset(seed=seed, options=options)

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, reward, int(terminated), truncated, info

    env = IntTerminated(gym.make(IDS[0]).unwrapped)
    with warnings.catch_warnings():
        _raise_on_unexpected_warnings()
        with pytest.raises(UserWarning, match="terminated.*boolean"):
            check_env(env, skip_render_check=True)


def _cost_parts(w, info) -> tuple[float, float]:
    """(w_q |e_q|^2 + w_p |e_p|^2 + w_c f(q), w_u |u|^2) from the true state and input in info."""
    n = len(info["x"]) // 2
    e = np.asarray(info["x"]) - np.asarray(info["x_d"])
    e_q, e_p, u, f = e[:n], e[n:], np.asarray(info["u"]), float(info["constraint_violation"])
    return float(w.q * e_q @ e_q + w.p * e_p @ e_p + w.constraint * f), float(w.u * u @ u)


def expected_cost(task, info) -> float:
    """A step's evaluation cost (before a fall), written out on the task's W."""
    return sum(_cost_parts(task.W, info))


def expected_reward(task, info, terminated: bool) -> float | None:
    """The step's reward recomputed from the true state and input in info, by the formulas of
    docs/environments.md#rewards written out here (the env sums its own reward_terms); None at
    a fall, whose charge
    depends on the remaining steps."""
    if terminated or info["diverged"]:
        return None
    w = task.w
    state, effort = _cost_parts(w, info)
    mode = task.reward_mode
    if mode in ("tolerance", "tolerance_effort"):
        assert task.tolerance_sigmoid == "gaussian", "the closed form below is the gaussian's"
        cost = state + (effort if mode == "tolerance" else 0.0)
        bounded = 0.1 ** (cost / task.tolerance_margin)  # 1 at zero cost, 0.1 at the margin
        return bounded - (effort if mode == "tolerance_effort" else 0.0)
    e_pi = np.asarray(info["e_pi"])
    port = w.port * e_pi @ e_pi
    return {"state": -(state + effort), "alive": 1.0 - (state + effort), "port": -port,
            "both": -(state + effort + port)}[mode]


def _rollout(env, seed, steps=30):
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(rng.uniform(env.action_space.low, env.action_space.high))
        out.append((obs, reward, info))
        expected = expected_reward(env.unwrapped.task, info, term)
        if expected is not None:
            assert reward == pytest.approx(expected, rel=1e-9, abs=1e-9), (env.spec.id, info["reward_terms"])
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("method", envs.METHODS)
@pytest.mark.parametrize("env_id", IDS)
def test_contract(env_id, method):
    env = gym.make(env_id, method=method)
    a, b = _rollout(env, 3), _rollout(env, 3)
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b):
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb
    for obs, reward, info in a:
        assert np.isfinite(obs).all() and env.observation_space.contains(obs)
        assert REQUIRED <= set(info)
    starts = {tuple(env.reset(seed=s)[1]["x"]) for s in range(5)}
    assert len(starts) == 5, "initial states must differ across seeds"


@pytest.mark.parametrize("reward", ["state", "port", "both", "alive", "tolerance", "tolerance_effort"])
@pytest.mark.parametrize("env_id", ["dacph/Pendulum-v1", "dacph/Arm2-v1"])
def test_reward_follows_its_formula_in_every_mode(env_id, reward):
    env = gym.make(env_id, method="dac", reward=reward)
    steps = _rollout(env, 1)  # _rollout checks each step against expected_reward
    rewards = [r for _, r, _ in steps[1:]]
    assert len(set(rewards)) > 1, "a rollout of random actions must see different rewards"


@pytest.mark.parametrize("env_id", ["dacph/Pendulum-v1", "dacph/Arm2-v1"])
def test_torchrl_check_env_specs(env_id):
    from torchrl.envs.utils import check_env_specs

    from envs.adapters import to_torchrl

    env = to_torchrl(gym.make(env_id, method="dac"))
    env.set_seed(0)
    check_env_specs(env)


def test_dm_env_adapter_episode():
    import dm_env

    from envs.adapters import DmEnvAdapter

    env = DmEnvAdapter(gym.make("dacph/Pendulum-v1", episode_seconds=0.5), seed=0)
    ts = env.reset()
    assert ts.first() and env.observation_spec().shape == ts.observation.shape
    steps = 0
    while not ts.last():
        ts = env.step(np.zeros(env.action_spec().shape, np.float32))
        steps += 1
    assert steps == 10 and ts.step_type == dm_env.StepType.LAST and ts.discount == 1.0


def test_armN_accepts_2_to_10_links_and_names_bad_values():
    # dac observes (q, p, q_d, p_d, Pi_c): 5 n; e2e (q, p, q_d, p_d): 4 n
    assert gym.make("dacph/ArmN-v1", n_links=10).observation_space.shape == (50,)
    assert gym.make("dacph/ArmN-v1", n_links=10, method="e2e").observation_space.shape == (40,)
    for bad in (1, 11):
        with pytest.raises(ValueError, match=r"n_links must be an integer in 2..10, got " + str(bad)):
            gym.make("dacph/ArmN-v1", n_links=bad)


def test_residual_scale_narrows_the_residuals_range_and_only_applies_to_residual():
    """u = B^+ Pi_c + du with du inside +-residual_scale x the input's half range; the plant's
    own range still clips u."""
    import envs
    env = envs.make("arm2-reach", method="residual", residual_scale=0.2)  # 10 N.m motors
    np.testing.assert_allclose(env.action_space.high, [2.0, 2.0])
    lhs = envs.make("arm2-reach", method="residual", residual_scale=0.2)
    env.reset(seed=3)  # a state whose LHS input is inside the motors' range (seed 0 saturates)
    lhs.reset(seed=3)
    u_lhs = lhs.step(np.zeros(2, np.float32))[4]["u"]  # du = 0: the LHS law's input
    _, _, _, _, info = env.step(np.array([3.0, -2.0], np.float32))  # 3 is clipped to 2
    assert np.abs(u_lhs).max() > 1.0 and np.abs(u_lhs).max() < 8.0
    np.testing.assert_allclose(info["u"], np.clip(u_lhs + [2.0, -2.0], -10, 10), atol=1e-9)
    with pytest.raises(ValueError, match="residual_scale applies to method 'residual' only"):
        envs.make("arm2-reach", method="dac", residual_scale=0.2)
    for bad in (0, 1.5, float("nan"), "big", True):
        with pytest.raises(ValueError, match="residual_scale must be a number in \\(0, 1\\]"):
            envs.make("arm2-reach", method="residual", residual_scale=bad)
