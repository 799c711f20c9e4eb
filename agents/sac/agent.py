"""SACAgent: twin-critic SAC on TorchRL's networks and SACLoss, with a fast update path.

The agent receives environment *specs* (it builds no environment). A training loop hands it each
transition (``observe``); the agent stores it and runs the gradient updates the update-to-data
ratio makes due. ``explore`` is the collection policy (uniform random for the first
``init_random_frames``, then a sample of the actor), ``act`` the deterministic evaluation policy.

The parameters live in TorchRL's ``SACLoss`` (twin critics stacked, target critics, log-alpha)
and the actor module. An update computes the losses either with ``SACLoss`` itself
(``implementation="torchrl"``) or with the plain tensor code of agents/sac/fast.py over the same
parameters (``"fast"``, the default); both then take the same Adam steps and the same Polyak
updates. Everything that changes during training (networks, targets, optimizers, log-alpha,
observation statistics, replay buffer, counters) is in ``state_dict``, so a run resumes exactly;
RNG states are the caller's business (one process, one global torch generator).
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
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, SoftUpdate

from agents.sac.config import SACConfig
from agents.sac.fast import TANH_MAX, FastSAC, maybe_compile
from agents.sac.networks import OBS, OBS_N, make_actor, make_critic, make_normalizer_module
from agents.sac.replay import Replay

__all__ = ["SACAgent", "CheckpointMismatch"]

#: checkpoint layout version (2: the replay buffer is agents/sac/replay.py's)
FORMAT = 2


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

    #: ``act`` takes a batch of observations (agents/policy.py)
    batched = True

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
        target_entropy = (-float(self.act_dim) if config.target_entropy is None
                          else float(config.target_entropy))
        if config.entropy_units == "normalized":  # SACLoss measures it in physical units
            target_entropy += float(torch.log(self._a_half).sum())
        self.loss = SACLoss(
            self.actor, self.critic, num_qvalue_nets=2, loss_function="l2",
            alpha_init=config.alpha_init, min_alpha=config.min_alpha,
            fixed_alpha=config.fixed_alpha, action_spec=action_spec,
            target_entropy=target_entropy,
            delay_actor=False, delay_qvalue=True)
        self.target_updater = SoftUpdate(self.loss, tau=config.tau)
        self.loss.make_value_estimator(gamma=config.gamma)
        qp, tp = self.loss.qvalue_network_params, self.loss.target_qvalue_network_params
        keys = list(qp.keys(include_nested=True, leaves_only=True))
        #: Polyak pairs (target, online) of the critics, by key (what SoftUpdate pairs); the
        #: fast path lerps them in one foreach call, the torchrl path steps SoftUpdate
        self._polyak = ([tp.get(k) for k in keys], [qp.get(k).detach() for k in keys])
        #: one Adam, a parameter group per network ("name": actor, critic, alpha): one step
        #: call instead of three (each costs about 0.1 ms of Python on this CPU)
        groups = [{"name": "actor", "params": _trainable(self.loss.actor_network_params),
                   "lr": config.actor_lr},
                  {"name": "critic", "params": _trainable(self.loss.qvalue_network_params),
                   "lr": config.critic_lr}]
        if not config.fixed_alpha:
            groups.append({"name": "alpha", "params": [self.loss.log_alpha],
                           "lr": config.alpha_lr})
        # fused: one kernel per group instead of a loop over tensors
        self.optimizer = torch.optim.Adam(groups, fused=True)
        self._fast = FastSAC(
            actor_net=self._actor_net, critic_template=self.critic.module.mlp,
            qvalue_params=qp, target_params=tp, log_alpha=self.loss.log_alpha,
            target_entropy=float(self.loss.target_entropy), gamma=config.gamma,
            a_mid=self._a_mid, a_half=self._a_half, min_log_alpha=self.loss.min_log_alpha,
            max_log_alpha=self.loss.max_log_alpha, fixed_alpha=config.fixed_alpha)
        self._fast_step = maybe_compile(self._fast.step, config.compile)
        self.replay = Replay(config.buffer_size, self.obs_dim, self.act_dim)
        self._ema = ([p.detach() for p in self._eval_net.parameters()],
                     [p.detach() for p in self._actor_net.parameters()])
        self._base_lr = {"actor": config.actor_lr, "critic": config.critic_lr,
                         "alpha": config.alpha_lr}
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

    @torch.no_grad()
    def explore(self, obs: np.ndarray) -> np.ndarray:
        """The collection policy on ``obs`` [obs_dim] or [batch, obs_dim]: a uniform random
        action while fewer than ``init_random_frames`` transitions were observed, then a sample
        of the actor's squashed Gaussian (TorchRL's TanhNormal: mid + half * tanh(loc + scale
        * eps), eps ~ N(0, 1))."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        shape = (*x.shape[:-1], self.act_dim)
        if self.frames < self.config.init_random_frames:
            return (self._a_mid + self._a_half * (2 * torch.rand(shape) - 1)).numpy()
        loc, scale, _ = self._fast.actor(self.normalizer.module(x))
        pre = loc + scale * torch.empty(shape).normal_()
        return (self._a_mid + self._a_half * torch.tanh(pre).clamp(-TANH_MAX, TANH_MAX)).numpy()

    # ---------------------------------------------------------------- learning
    def observe(self, obs, action, reward, next_obs, terminated, done) -> dict[str, float]:
        """Store transitions (one, or a batch along the first axis: observation, action in
        physical units, reward, next observation, terminated, done = terminated or truncated)
        and run the updates now due. Returns the mean losses of those updates (empty when none
        ran)."""
        obs = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(-1, self.obs_dim)
        n = obs.shape[0]
        self.replay.extend(
            obs=obs, action=torch.as_tensor(np.asarray(action, np.float32)).reshape(n, -1),
            reward=torch.as_tensor(np.asarray(reward, np.float32)).reshape(n),
            next_obs=torch.as_tensor(np.asarray(next_obs, np.float32)).reshape(n, -1),
            terminated=torch.as_tensor(np.asarray(terminated, np.float32)).reshape(n))
        self.frames += n
        due = self.updates_due()
        self._utd_updates += due
        episode_end = bool(np.any(np.asarray(done)))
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
        if len(self.replay) == 0:
            raise RuntimeError("SACAgent.update called with an empty replay buffer")
        norm = self.normalizer.module
        if norm.enabled and not bool(norm.fitted):
            norm.fit(self.replay.observations())
        sums = torch.zeros(5)
        flush = self.config.flush_denormal and num_updates > 0
        if flush:
            torch.set_flush_denormal(True)
        try:
            for _ in range(num_updates):
                if self.config.lr_half_life is not None:
                    decay = 0.5 ** (self.updates / self.config.lr_half_life)
                    for g in self.optimizer.param_groups:
                        g["lr"] = self._base_lr[g["name"]] * decay
                sums += self.update_on(self.replay.sample(self.config.batch_size))
        finally:
            if flush:
                torch.set_flush_denormal(False)
        if not num_updates:
            return {}
        keys = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")
        return dict(zip(keys, (sums / num_updates).tolist()))

    def update_on(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """One gradient step on ``batch`` (``Replay.sample``'s fields, raw observations and
        unscaled rewards); returns (actor, critic, alpha loss, alpha, entropy) as a tensor."""
        cfg = self.config
        norm = self.normalizer.module
        obs_n, next_n = norm(batch["obs"]), norm(batch["next_obs"])
        reward = batch["reward"] * cfg.reward_scale if cfg.reward_scale != 1.0 else batch["reward"]
        if cfg.implementation == "fast":
            # the noise of a' ~ pi(s') first, then of a~ ~ pi(s): SACLoss's order of draws
            shape = (obs_n.shape[0], self.act_dim)
            eps_next, eps_cur = torch.empty(shape).normal_(), torch.empty(shape).normal_()
            out = self._fast_step(obs_n, batch["action"], reward, next_n, batch["terminated"],
                                  eps_next, eps_cur)  # writes every gradient
        else:
            done = batch["terminated"].bool().unsqueeze(-1)
            td = TensorDict({OBS_N: obs_n, "action": batch["action"], "next": {
                OBS_N: next_n, "reward": reward.unsqueeze(-1), "done": done, "terminated": done,
            }}, batch_size=[obs_n.shape[0]])
            losses = self.loss(td)
            self.optimizer.zero_grad(set_to_none=True)
            (losses["loss_qvalue"] + losses["loss_actor"] + losses["loss_alpha"]).backward()
            out = torch.stack([losses[k].detach() for k in (
                "loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")])
        if self.updates < cfg.actor_warmup:  # critic burn-in: Adam skips a None gradient
            for g in self.optimizer.param_groups:
                if g["name"] != "critic":
                    for p in g["params"]:
                        p.grad = None
        if cfg.max_grad_norm is not None:
            for g in self.optimizer.param_groups:  # each network's norm on its own
                nn.utils.clip_grad_norm_(g["params"], cfg.max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():
            if cfg.implementation == "fast":
                torch._foreach_lerp_(self._polyak[0], self._polyak[1], cfg.tau)
            else:
                self.target_updater.step()
            if self._eval_net is not self._actor_net:
                torch._foreach_lerp_(self._ema[0], self._ema[1], cfg.eval_ema)
        self.updates += 1
        self.episode_updates += 1
        return out

    # ------------------------------------------------------------- persistence
    def policy_snapshot(self) -> dict[str, Any]:
        """A copy of what the evaluation policy ``act`` computes with (the averaged actor and
        the observation statistics), for validated policy selection: ``load_policy_snapshot``
        makes ``act`` that policy again. Training state (optimizer, critics, buffer) is not in it."""
        return copy.deepcopy({"eval_net": self._eval_net.state_dict(),
                              "normalizer": self.normalizer.state_dict()})

    def load_policy_snapshot(self, snap: dict[str, Any]) -> None:
        """Make ``act`` the policy of a ``policy_snapshot`` (for evaluation: with ``eval_ema``
        off the evaluation network is the actor itself, which training would then continue)."""
        self._eval_net.load_state_dict(snap["eval_net"])
        self.normalizer.load_state_dict(snap["normalizer"])

    def state_dict(self, *, include_buffer: bool = True) -> dict[str, Any]:
        """A snapshot (deep copy) of everything needed to continue training exactly (RNG states
        excluded). A copy, not references: the optimizer updates its state in place."""
        state: dict[str, Any] = {
            "format": FORMAT,
            "config": self.config.to_dict(),
            "obs_dim": self.obs_dim,
            "action_low": self.action_spec.space.low.clone(),
            "action_high": self.action_spec.space.high.clone(),
            "normalizer": self.normalizer.state_dict(),
            "actor": self.actor.state_dict(),
            "eval_net": self._eval_net.state_dict(),
            "loss": self.loss.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "frames": self.frames,
            "updates": self.updates,
            "utd_updates": self._utd_updates,
            "episode_updates": self.episode_updates,
        }
        if include_buffer:
            state["buffer"] = self.replay.state_dict()
        return copy.deepcopy(state)

    def load_state_dict(self, state: dict[str, Any], *, strict_config: bool = True) -> None:
        """Restore a ``state_dict``; raises ``CheckpointMismatch`` saying what differs."""
        self.check_compatible(state, strict_config=strict_config)
        self.normalizer.load_state_dict(state["normalizer"])
        self.loss.load_state_dict(state["loss"])
        self.actor.load_state_dict(state["actor"])
        self._eval_net.load_state_dict(state["eval_net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.frames = int(state["frames"])
        self.updates = int(state["updates"])
        self._utd_updates = int(state["utd_updates"])
        self.episode_updates = int(state["episode_updates"])
        if state.get("buffer") is not None:
            self.replay.load_state_dict(state["buffer"])

    def check_compatible(self, state: dict[str, Any], *, strict_config: bool = True) -> None:
        """Raise ``CheckpointMismatch`` if ``state`` was saved by a differently built agent."""
        problems = []
        if state.get("format") != FORMAT:
            problems.append(f"format {state.get('format')!r} (expected {FORMAT}: saved by an "
                            "older dacph whose replay buffer this one cannot read; retrain)")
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


def _trainable(params: TensorDictBase) -> list[torch.Tensor]:
    return [p for p in params.values(include_nested=True, leaves_only=True) if p.requires_grad]
