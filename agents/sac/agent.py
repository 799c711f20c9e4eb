"""SACAgent: TorchRL's SACLoss, SoftUpdate and a tensor replay buffer around the networks.

The agent receives environment *specs* (it builds no environment). A training loop hands it the
transitions a collector gathered (``observe``); the agent stores them and runs the gradient
updates the update-to-data ratio makes due. Everything that changes during training
(networks, targets, optimizers, log-alpha, observation statistics, replay buffer, counters) is in
``state_dict``, so a run resumes exactly; RNG states are the caller's business (one process, one
global torch generator).
"""
from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer, TensorSpec
from torchrl.data.replay_buffers import RandomSampler
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, SoftUpdate

from agents.sac.config import SACConfig
from agents.sac.networks import OBS, make_actor, make_critic, make_normalizer_module

__all__ = ["SACAgent", "CheckpointMismatch"]


class CheckpointMismatch(ValueError):
    """A saved agent state does not fit this agent (other network, spaces or hyperparameters)."""


class SACAgent:
    """Soft Actor-Critic with twin critics and automatic entropy tuning.

    Args:
        config: hyperparameters.
        observation_spec: spec of the flat float observation, shape [obs_dim].
        action_spec: bounded spec of the action in physical units, shape [act_dim].
        zero_initial_action: start from the deterministic action at the middle of the box (the
            residual method's start: du = 0, i.e. the LHS law). A property of the method, not a
            hyperparameter: the SACConfig stays the same for every method.
    """

    def __init__(self, config: SACConfig, *, observation_spec: TensorSpec,
                 action_spec: TensorSpec, name: str = "sac",
                 zero_initial_action: bool = False) -> None:
        self.name = name
        self.config = config
        self.obs_dim = int(observation_spec.shape[-1])
        self.action_spec = action_spec
        self.act_dim = int(action_spec.shape[-1])
        low, high = action_spec.space.low, action_spec.space.high
        if not (torch.isfinite(low).all() and torch.isfinite(high).all()):
            raise ValueError(f"SAC needs a bounded action space, got low={low}, high={high}")

        self.normalizer = make_normalizer_module(self.obs_dim, config)
        self.actor = make_actor(self.obs_dim, action_spec, config,
                                zero_initial_action=zero_initial_action)
        self.critic = make_critic(self.obs_dim, action_spec, config)
        self._actor_net = self.actor.module[0].module  # obs_n -> (loc, scale)
        #: the evaluation policy's network: a Polyak average of the actor (or the actor itself)
        self._eval_net = copy.deepcopy(self._actor_net) if config.eval_ema else self._actor_net
        for p in self._eval_net.parameters():
            p.requires_grad_(self._eval_net is self._actor_net)
        self._a_mid = ((high + low) / 2).float()
        self._a_half = ((high - low) / 2).float()
        #: collection policy: raw observation in, (sampled or deterministic) action out
        self.policy = TensorDictSequential(self.normalizer, self.actor)
        self.loss = SACLoss(
            self.actor, self.critic, num_qvalue_nets=2, loss_function="l2",
            alpha_init=config.alpha_init, min_alpha=config.min_alpha,
            fixed_alpha=config.fixed_alpha, action_spec=action_spec,
            target_entropy="auto" if config.target_entropy is None else config.target_entropy,
            delay_actor=False, delay_qvalue=True)
        self.loss.make_value_estimator(gamma=config.gamma)
        self.target_updater = SoftUpdate(self.loss, tau=config.tau)
        self.optimizers = {
            "actor": _adam(_trainable(self.loss.actor_network_params), config.actor_lr),
            "critic": _adam(_trainable(self.loss.qvalue_network_params), config.critic_lr),
        }
        if not config.fixed_alpha:
            self.optimizers["alpha"] = _adam([self.loss.log_alpha], config.alpha_lr)
        self.replay_buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(config.buffer_size), sampler=RandomSampler(),
            batch_size=config.batch_size)
        self.frames = 0    # transitions observed
        self.updates = 0   # gradient updates done
        self._utd_updates = 0  # of which owed to the update-to-data ratio
        self.episode_updates = 0  # updates since the last episode end

    # ------------------------------------------------------------------ acting
    @property
    def learning_starts(self) -> int:
        """Frames observed before the first gradient update (minibatches are drawn with
        replacement, so updates may start before the buffer holds ``batch_size`` frames)."""
        return max(self.config.init_random_frames, 1)

    def act(self, obs: np.ndarray, info: dict[str, Any] | None = None) -> np.ndarray:
        """The evaluation policy: deterministic action mid + half * tanh(mean) of the squashed
        Gaussian of the averaged actor (``eval_ema``); ``obs`` may be [obs_dim] or
        [batch, obs_dim]. ``info`` is ignored."""
        return self._deterministic(self._eval_net, obs)

    def act_online(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action of the actor being trained (not averaged)."""
        return self._deterministic(self._actor_net, obs)

    @torch.no_grad()
    def _deterministic(self, net: nn.Module, obs: np.ndarray) -> np.ndarray:
        # the networks called directly (no TensorDict): the same numbers as ``policy`` under
        # ExplorationType.DETERMINISTIC (a test checks it) at a fraction of the overhead
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        loc, _ = net(self.normalizer.module(x))
        return (self._a_mid + self._a_half * torch.tanh(loc)).numpy()

    @torch.no_grad()
    def act_tensordict(self, obs: np.ndarray) -> np.ndarray:
        """``act_online`` through the TorchRL policy module (the reference path)."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        td = TensorDict({OBS: x}, batch_size=x.shape[:-1])
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.policy(td)["action"].numpy()

    # ---------------------------------------------------------------- learning
    def observe(self, transitions: TensorDictBase) -> dict[str, float]:
        """Store ``transitions`` (flat batch from a collector) and run the updates now due.

        Returns the mean losses of those updates (empty when none ran).
        """
        transitions = transitions.reshape(-1)
        self.replay_buffer.extend(transitions)
        self.frames += transitions.numel()
        due = self.updates_due()
        self._utd_updates += due
        episode_end = bool(transitions.get(("next", "done")).any())
        if episode_end and self.frames >= self.learning_starts:
            due = max(due, self.config.min_updates_per_episode - self.episode_updates)
        out = self.update(due) if due else {}
        if episode_end:
            self.episode_updates = 0
        return out

    def updates_due(self) -> int:
        """Gradient updates owed by the update-to-data ratio after ``frames`` transitions."""
        if self.frames < self.learning_starts:
            return 0
        owed = math.floor((self.frames - self.learning_starts + 1) * self.config.utd_ratio + 1e-9)
        return max(owed - self._utd_updates, 0)

    def update(self, num_updates: int) -> dict[str, float]:
        """Run ``num_updates`` SAC gradient steps on minibatches from the replay buffer."""
        if len(self.replay_buffer) == 0:
            raise RuntimeError("SACAgent.update called with an empty replay buffer")
        norm = self.normalizer.module
        if norm.enabled and not bool(norm.fitted):
            norm.fit(self.replay_buffer.storage[: len(self.replay_buffer)][OBS])
        sums: dict[str, float] = {}
        base_lr = {"actor": self.config.actor_lr, "critic": self.config.critic_lr,
                   "alpha": self.config.alpha_lr}
        for _ in range(num_updates):
            if self.config.lr_half_life is not None:
                decay = 0.5 ** (self.updates / self.config.lr_half_life)
                for k, opt in self.optimizers.items():
                    for g in opt.param_groups:
                        g["lr"] = base_lr[k] * decay
            batch = self.replay_buffer.sample()
            self.normalizer(batch)
            self.normalizer(batch.get("next"))
            if self.config.reward_scale != 1.0:
                key = ("next", "reward")
                batch.set(key, batch.get(key) * self.config.reward_scale)
            losses = self.loss(batch)
            total = losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]
            for opt in self.optimizers.values():
                opt.zero_grad(set_to_none=True)
            total.backward()
            if self.config.max_grad_norm is not None:
                for opt in self.optimizers.values():
                    params = [p for g in opt.param_groups for p in g["params"]]
                    nn.utils.clip_grad_norm_(params, self.config.max_grad_norm)
            for opt in self.optimizers.values():
                opt.step()
            self.target_updater.step()
            if self._eval_net is not self._actor_net:
                with torch.no_grad():
                    for p_e, p in zip(self._eval_net.parameters(), self._actor_net.parameters()):
                        p_e.lerp_(p, self.config.eval_ema)
            self.updates += 1
            self.episode_updates += 1
            for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
                sums[k] = sums.get(k, 0.0) + float(losses[k].detach())
        return {k: v / num_updates for k, v in sums.items()} if num_updates else {}

    # ------------------------------------------------------------- persistence
    def state_dict(self, *, include_buffer: bool = True) -> dict[str, Any]:
        """A snapshot (deep copy) of everything needed to continue training exactly (RNG states
        excluded). A copy, not references: optimizers update their state in place."""
        state: dict[str, Any] = {
            "format": 1,
            "config": self.config.to_dict(),
            "obs_dim": self.obs_dim,
            "action_low": self.action_spec.space.low.clone(),
            "action_high": self.action_spec.space.high.clone(),
            "normalizer": self.normalizer.state_dict(),
            "actor": self.actor.state_dict(),
            "eval_net": self._eval_net.state_dict(),
            "loss": self.loss.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "frames": self.frames,
            "updates": self.updates,
            "utd_updates": self._utd_updates,
            "episode_updates": self.episode_updates,
        }
        if include_buffer:
            n = len(self.replay_buffer)
            rb = self.replay_buffer
            state["buffer"] = {
                "data": rb.storage[:n].clone() if n else None,
                "writer": rb._writer.state_dict(),
                "sampler": rb._sampler.state_dict(),
            }
        return copy.deepcopy(state)

    def load_state_dict(self, state: dict[str, Any], *, strict_config: bool = True) -> None:
        """Restore a ``state_dict``; raises ``CheckpointMismatch`` saying what differs."""
        self.check_compatible(state, strict_config=strict_config)
        self.normalizer.load_state_dict(state["normalizer"])
        self.loss.load_state_dict(state["loss"])
        self.actor.load_state_dict(state["actor"])
        self._eval_net.load_state_dict(state["eval_net"])
        for k, opt in self.optimizers.items():
            opt.load_state_dict(state["optimizers"][k])
        self.frames = int(state["frames"])
        self.updates = int(state["updates"])
        self._utd_updates = int(state["utd_updates"])
        self.episode_updates = int(state["episode_updates"])
        buf = state.get("buffer")
        if buf is not None:
            rb = self.replay_buffer
            rb.empty()
            if buf["data"] is not None:
                rb.extend(buf["data"])
            rb._writer.load_state_dict(buf["writer"])
            rb._sampler.load_state_dict(buf["sampler"])

    def check_compatible(self, state: dict[str, Any], *, strict_config: bool = True) -> None:
        """Raise ``CheckpointMismatch`` if ``state`` was saved by a differently built agent."""
        problems = []
        if state.get("format") != 1:
            problems.append(f"format {state.get('format')!r} (expected 1)")
        if state.get("obs_dim") != self.obs_dim:
            problems.append(f"observation size {state.get('obs_dim')} (this agent: {self.obs_dim})")
        for key, mine in (("action_low", self.action_spec.space.low),
                          ("action_high", self.action_spec.space.high)):
            theirs = state.get(key)
            if theirs is None or tuple(theirs.shape) != tuple(mine.shape) or not torch.equal(
                    theirs.to(mine.dtype), mine):
                problems.append(f"{key} {None if theirs is None else theirs.tolist()} "
                                f"(this agent: {mine.tolist()})")
        saved = state.get("config", {})
        mine_cfg = self.config.to_dict()
        keys = mine_cfg if strict_config else ("hidden_sizes", "activation")
        for k in keys:
            if saved.get(k) != mine_cfg[k]:
                problems.append(f"sac.{k} = {saved.get(k)!r} (this agent: {mine_cfg[k]!r})")
        if problems:
            raise CheckpointMismatch("checkpoint does not match the agent: " + "; ".join(problems))


def _adam(params: list[torch.Tensor], lr: float) -> torch.optim.Adam:
    # fused: one kernel per step instead of a loop over tensors (about 1 ms per update on CPU)
    return torch.optim.Adam(params, lr=lr, fused=True)


def _trainable(params: TensorDictBase) -> list[torch.Tensor]:
    return [p for p in params.values(include_nested=True, leaves_only=True) if p.requires_grad]
