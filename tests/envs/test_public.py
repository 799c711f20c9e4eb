"""envs.public: the environment an outside method sees."""
import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the dacph/ ids)
from envs.public import PublicEnv


def test_the_public_env_keeps_spaces_metadata_id_and_reset_options():
    inner = gym.make("dacph/Pendulum-v1")
    env = PublicEnv(inner)
    assert env.metadata == inner.metadata and env.action_space == inner.action_space
    assert env.task_id == "dacph/Pendulum-v1" and repr(env) == "PublicEnv(dacph/Pendulum-v1)"
    assert env.spec is None  # the design's keywords (friction included) stay hidden
    obs, info = env.reset(seed=0, options={"qpos": [0.3], "qvel": [-0.1]})
    assert info["qpos"] == pytest.approx([0.3]) and info["qvel"] == pytest.approx([-0.1])
    assert np.isfinite(obs).all()
