"""Outside methods for tests/experiments/test_score.py, loaded by path as a user's file is."""
import numpy as np

from experiments.methods import Learned


class FollowLHS:
    """u = the LHS law's input: a controller whose score must be lhs's."""

    batched = True
    name = "follow_lhs"

    def act(self, obs, info):
        return np.asarray(info["next_u_lhs"])


class Constant:
    name = "constant"

    def __init__(self, value, shape):
        self.value, self.shape = value, shape

    def act(self, obs, info):
        return np.full(self.shape, self.value)


def make(task):
    return FollowLHS()


def cheat(task):
    class Cheat(FollowLHS):
        def act(self, obs, info):
            return np.asarray(info["next_u_oracle"])
    return Cheat()


def picky(task):
    if task.name.startswith("cartpole"):
        raise RuntimeError("no cart-poles")
    return FollowLHS()


def wrong_shape(task):
    return Constant(0.0, (task.n_inputs + 1,))


def nan_action(task):
    return Constant(np.nan, (task.n_inputs,))


def too_large(task):
    return Constant(1e6, (task.n_inputs,))


def not_a_policy(task):
    return 42


class Greedy:
    """A learner that steps past its budget."""

    def learn(self, make_env, budget, seed):
        env = make_env()
        env.reset(seed=seed)
        for _ in range(budget.env_steps + 1):
            _, _, term, trunc, _ = env.step(env.action_space.sample() * 0)
            if term or trunc:
                env.reset()
        return FollowLHS()


def greedy(task):
    return Greedy()


class Offers:
    """A learner that trains one episode and offers two intermediate policies."""

    def __init__(self, task):
        self.task = task

    def learn(self, make_env, budget, seed):
        env = make_env()
        obs, info = env.reset()
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(np.asarray(info["next_u_lhs"]))
            done = term or trunc
        zero = Constant(0.0, (self.task.n_inputs,))
        return Learned(zero, intermediate=[(0, zero), (1, FollowLHS())])


def offers(task):
    return Offers(task)


class Resumable:
    """A learner that checkpoints after every episode: its "policy" is a constant input, the
    mean of the costs it saw; with the file named by DACPH_TEST_INTERRUPT present it stops
    (raises) after the episode given in that file, as a killed run would."""

    def __init__(self, task):
        self.task = task

    def learn(self, make_env, budget, seed, checkpoints):
        import os
        from pathlib import Path

        state = checkpoints.load() or {"episodes": 0, "costs": [],
                                       "rng": np.random.default_rng(seed)}
        stop = Path(os.environ.get("DACPH_TEST_INTERRUPT", "/nonexistent"))
        env = make_env()
        rng = state["rng"]
        while state["episodes"] < budget.episodes:
            obs, info = env.reset()
            done, cost = False, 0.0
            while not done:
                u = np.asarray(info["next_u_lhs"]) + rng.normal(0.0, 0.1, self.task.n_inputs)
                obs, r, term, trunc, info = env.step(u)
                cost += info["cost"]
                done = term or trunc
            state["episodes"] += 1
            state["costs"].append(cost)
            checkpoints.save(state)
            if stop.is_file() and state["episodes"] == int(stop.read_text()):
                raise RuntimeError("interrupted")
        self.state = state
        return Constant(0.0, (self.task.n_inputs,))


def resumable(task):
    return Resumable(task)


class SavesMidEpisode(Resumable):
    """Checkpoints in the middle of its first episode."""

    def learn(self, make_env, budget, seed, checkpoints):
        env = make_env()
        obs, info = env.reset()
        env.step(np.asarray(info["next_u_lhs"]))
        checkpoints.save({})


def saves_mid_episode(task):
    return SavesMidEpisode(task)
