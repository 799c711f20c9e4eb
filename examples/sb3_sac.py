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
    would run out."""

    def __init__(self, task, **sac_kwargs) -> None:
        self.task, self.kwargs = task, sac_kwargs

    def learn(self, make_env, budget, seed):
        import torch  # noqa: PLC0415
        from stable_baselines3 import SAC  # noqa: PLC0415
        from stable_baselines3.common.callbacks import BaseCallback  # noqa: PLC0415

        torch.set_num_threads(1)
        model = SAC("MlpPolicy", make_env(), seed=seed, device="cpu", verbose=0, **self.kwargs)
        snapshots: list[tuple[int, SB3Policy]] = []

        class Episodes(BaseCallback):
            def __init__(self):
                super().__init__()
                self.episodes = 0

            def _on_step(self) -> bool:
                if bool(self.locals["dones"][0]):
                    self.episodes += 1
                    snapshots.append((self.episodes, SB3Policy(copy.deepcopy(model.policy))))
                    return self.episodes < budget.episodes
                return self.num_timesteps < budget.env_steps

        model.learn(total_timesteps=budget.env_steps, callback=Episodes())
        return Learned(SB3Policy(model.policy), intermediate=snapshots[:-1])


def make(task) -> SB3SAC:
    """The factory ``dacph score`` calls once per task: SB3's default SAC."""
    return SB3SAC(task)
