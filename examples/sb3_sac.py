"""stable-baselines3's SAC as an outside learner of ``dacph score`` (the ``sb3`` extra:
``pip install -e '.[sb3]'``; docs/your-method.md).

    dacph score --method examples/sb3_sac.py:make --tasks pendulum arm2-reach --out runs/score-sb3

It trains on the environments ``make_env`` builds (the task's training design, the public
observation (q, p, Pi_c) and the input u as action) with SB3's default SAC, stops at the end
of the episode that uses up the task's budget, and hands back its deterministic actor after
every episode as an intermediate policy, from which the suite selects on its validation
states as it does for its own SAC.
"""
from __future__ import annotations

import copy

import numpy as np

from experiments.methods import Learned


class SB3Policy:
    """A frozen copy of an SB3 actor: ``act(obs, info)`` is its deterministic action, for one
    observation or a batch (``batched``)."""

    batched = True

    def __init__(self, policy, name: str = "sb3_sac") -> None:
        self.policy, self.name = policy, name

    def act(self, obs, info):
        action, _ = self.policy.predict(np.asarray(obs, np.float32), deterministic=True)
        return action

    def __getstate__(self):  # pickled for `dacph eval RUN`: the network on the CPU
        return {"policy": self.policy.to("cpu"), "name": self.name}


class SB3SAC:
    """SB3 SAC within a Budget: the callback stops training when the budget's episodes are
    done (an episode that ends early at a fall still counts one), or before its env steps
    would run out.

    It checkpoints after every episode (``checkpoints``: the model with its optimizers, the
    replay buffer, the random-number states and the snapshots so far), at the start of the
    next step, once SB3 has stored the episode's last transition and trained on it. A run
    started again loads it and goes on as the uninterrupted run would: SB3 resets the env
    again, and the suite's reset stream repeats the seed of the episode the checkpoint began."""

    def __init__(self, task, **sac_kwargs) -> None:
        self.task, self.kwargs = task, sac_kwargs

    def learn(self, make_env, budget, seed, checkpoints):
        import io  # noqa: PLC0415
        import random  # noqa: PLC0415

        import torch  # noqa: PLC0415
        from stable_baselines3 import SAC  # noqa: PLC0415
        from stable_baselines3.common.callbacks import BaseCallback  # noqa: PLC0415

        torch.set_num_threads(1)
        saved = checkpoints.load()
        if saved is None:
            model = SAC("MlpPolicy", make_env(), seed=seed, device="cpu", verbose=0,
                        **self.kwargs)
            episodes, snapshots = 0, []
        else:  # load reseeds SB3's generators: their saved states go back after it. The env
            # joins after load, which would seed its next reset: the suite replays that one
            model = SAC.load(io.BytesIO(saved["model"]), device="cpu")
            model.set_env(make_env())
            model.load_replay_buffer(io.BytesIO(saved["buffer"]))
            torch.set_rng_state(saved["rng"]["torch"])
            np.random.set_state(saved["rng"]["numpy"])
            random.setstate(saved["rng"]["random"])
            model.action_space.np_random.bit_generator.state = saved["rng"]["space"]
            episodes, snapshots = saved["episodes"], saved["snapshots"]

        def save() -> None:
            last, model._last_obs = model._last_obs, None  # so that a resumed learn resets
            blob, buffer = io.BytesIO(), io.BytesIO()
            model.save(blob)
            model._last_obs = last
            model.save_replay_buffer(buffer)
            checkpoints.save({"model": blob.getvalue(), "buffer": buffer.getvalue(),
                              "episodes": episodes, "snapshots": snapshots,
                              "rng": {"torch": torch.get_rng_state(),
                                      "numpy": np.random.get_state(),
                                      "random": random.getstate(),
                                      "space": model.action_space.np_random.bit_generator.state}})

        class Episodes(BaseCallback):
            ended = False

            def _on_rollout_start(self) -> None:
                if self.ended:  # the episode's last transition is stored and trained on
                    self.ended = False
                    save()

            def _on_step(self) -> bool:
                nonlocal episodes
                if bool(self.locals["dones"][0]):
                    episodes += 1
                    snapshots.append((episodes, SB3Policy(copy.deepcopy(model.policy))))
                    self.ended = True
                    return episodes < budget.episodes
                return self.num_timesteps < budget.env_steps

        model.learn(total_timesteps=budget.env_steps - model.num_timesteps, callback=Episodes(),
                    reset_num_timesteps=saved is None)
        return Learned(SB3Policy(model.policy), intermediate=snapshots[:-1])


def make(task) -> SB3SAC:
    """The factory ``dacph score`` calls once per task: SB3's default SAC."""
    return SB3SAC(task)
