"""Gain scheduling pi_K: the agent's extra action picks the LHS design of the next period."""
import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from experiments import evaluate as ev

DESIGNS = [[-0.5, -1.5], [-2.0, -5.0], [-1.0, -3.0]]


def _env(**kw):
    return gym.make("dacph/Pendulum-v1", gain_schedule=DESIGNS, **kw).unwrapped


def _pick(env, a_k: float) -> int:
    """The design the schedule's action component a_k picks."""
    schedule = next(c for c in env.loop.components if c.action_dims)
    return int(schedule.pick([a_k])[0])


def test_the_pick_cuts_minus_one_to_one_into_equal_bins():
    env = _env()
    assert [_pick(env, a) for a in (-1.0, -0.34, -0.33, 0.0, 0.33, 0.34, 1.0, 7.0)] == \
        [0, 0, 1, 1, 1, 2, 2, 2]
    assert env.action_space.shape == (2,) and env.observation_space.shape == (4,)


def test_a_picked_design_drives_pi_c_as_that_design_alone_would():
    sched, fixed = _env(), gym.make("dacph/Pendulum-v1", gains=DESIGNS[1]).unwrapped
    _, i_s = sched.reset(seed=4)
    _, i_f = fixed.reset(seed=4)
    assert not np.allclose(i_s["next_pi_c"], i_f["next_pi_c"])  # the episode starts on design 0
    for _ in range(30):
        u = i_f["next_u_oracle"]
        obs, _, _, _, i_s = sched.step(np.append(u, 0.0))  # 0.0 picks design 1 of 3
        _, _, _, _, i_f = fixed.step(u)
        np.testing.assert_allclose(i_s["next_pi_c"], i_f["next_pi_c"], rtol=1e-12, atol=1e-12)
        assert i_s["gain_design"] == 1 and obs[-1] == 0.0  # design 1 of 0..2, in [-1, 1]


def test_each_change_of_design_is_charged_the_switch_penalty():
    env = _env(switch_penalty=0.25)
    _, info = env.reset(seed=0)
    picks = [-1, -1, 1, 1, 0, -1, -1, 1]
    charged = []
    for a_k in picks:
        _, _, _, _, info = env.step(np.array([0.0, a_k], np.float32))
        charged.append(info["reward_terms"]["switch"])
    designs = [_pick(env, a) for a in picks]
    changes = [d != p for d, p in zip(designs, [0] + designs[:-1])]
    assert charged == [-0.25 * c for c in changes] and sum(changes) == 4


def test_the_references_run_the_first_design_fixed():
    kw = {"gain_schedule": DESIGNS}
    ref = ev.resolved_env_kwargs("pendulum", "oracle", kw)
    assert ref["gains"] == DESIGNS[0] and "gain_schedule" not in ref
    assert ev.resolved_env_kwargs("pendulum", "dac", kw)["gain_schedule"] == DESIGNS


@pytest.mark.parametrize("kw, match", [
    ({"gain_schedule": [[-0.5, -1.5]]}, "2 to 8"),
    ({"gain_schedule": [[-0.5, -1.5], [1.0, 2.0]]}, r"gain_schedule\[1\]"),
    ({"gain_schedule": DESIGNS, "gains": [-1, -2]}, "not gains"),
    ({"gain_schedule": DESIGNS, "integrator": True}, "integrator"),
    ({"gain_schedule": DESIGNS, "method": "e2e"}, "dac and residual"),
    ({"switch_penalty": 0.1}, "switch_penalty applies"),
    ({"gain_schedule": DESIGNS, "switch_penalty": -1.0}, "switch_penalty"),
])
def test_bad_schedules_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **kw)
    with pytest.raises(ValueError, match="LQR"):
        gym.make("dacph/CartPole-v1", gain_schedule=[[1, 0.1], [2, 0.1]])


def test_an_action_without_the_pick_is_refused():
    env = _env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="gain schedule's pick"):
        env.step(np.zeros(1, np.float32))
    env.step(np.zeros(2, np.float32))  # the env is still usable
