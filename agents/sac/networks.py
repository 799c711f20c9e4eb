"""Factories for the SAC networks: a TanhNormal actor bounded by the action range, twin critics.

Both networks read the *normalized* observation ``OBS_N`` that ``ObservationNormalizer`` writes
(the raw ``observation`` stays in the replay buffer), and the critics see actions rescaled from the
physical range [low, high] to [-1, 1], so one set of learning rates fits any torque range.
"""
from __future__ import annotations

import torch
from tensordict.nn import InteractionType, NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from agents.sac.config import SACConfig

OBS = "observation"
OBS_N = "observation_normalized"
ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


class ObservationNormalizer(nn.Module):
    """y = clip((x - loc) / scale, -clip, clip), with loc and scale frozen once fitted.

    Identity until ``fit`` is called (or when built with ``enabled=False``). The statistics are
    buffers, so they travel in ``state_dict`` with the networks.
    """

    def __init__(self, dim: int, *, enabled: bool = True, clip: float = 10.0,
                 min_scale: float = 1e-2) -> None:
        super().__init__()
        self.enabled = enabled
        self.clip = clip
        self.min_scale = min_scale
        self.register_buffer("loc", torch.zeros(dim))
        self.register_buffer("scale", torch.ones(dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @torch.no_grad()
    def fit(self, observations: torch.Tensor) -> None:
        """Freeze loc/scale to the mean/std of ``observations`` [N, dim] (no-op when disabled)."""
        if not self.enabled:
            return
        obs = observations.reshape(-1, self.loc.numel()).to(self.loc)
        self.loc.copy_(obs.mean(0))
        self.scale.copy_(obs.std(0, correction=0).clamp_min(self.min_scale))
        self.fitted.fill_(True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return x
        return ((x - self.loc) / self.scale).clamp(-self.clip, self.clip)


def _mlp(in_features: int, out_features: int, config: SACConfig, *, layer_norm: bool = False
         ) -> MLP:
    return MLP(in_features=in_features, out_features=out_features,
               num_cells=list(config.hidden_sizes), activation_class=ACTIVATIONS[config.activation],
               norm_class=nn.LayerNorm if layer_norm else None,
               norm_kwargs=[{"normalized_shape": h} for h in config.hidden_sizes]
               if layer_norm else None)


def make_normalizer_module(obs_dim: int, config: SACConfig) -> TensorDictModule:
    """TensorDictModule ``observation -> observation_normalized``."""
    return TensorDictModule(ObservationNormalizer(obs_dim, enabled=config.normalize_observations),
                            in_keys=[OBS], out_keys=[OBS_N])


def make_actor(obs_dim: int, action_spec: TensorSpec, config: SACConfig, *,
               zero_initial_action: bool = False) -> ProbabilisticActor:
    """Gaussian policy squashed by tanh into the action box [low, high] (physical units).

    ``zero_initial_action``: the output layer's mean rows start at zero, so the initial
    deterministic action is the middle of the box (residual policy learning's start: du = 0 on
    a symmetric box). The scale rows keep their random initialization, and the zero rows still
    get gradients (the hidden activations are not zero), so learning is unchanged otherwise."""
    act_dim = int(action_spec.shape[-1])
    mlp = _mlp(obs_dim, 2 * act_dim, config)
    if zero_initial_action:
        last = [m for m in mlp.modules() if isinstance(m, nn.Linear)][-1]
        with torch.no_grad():
            last.weight[:act_dim].zero_()
            last.bias[:act_dim].zero_()
    net = nn.Sequential(mlp,
                        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4))
    module = TensorDictModule(net, in_keys=[OBS_N], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module, in_keys=["loc", "scale"], spec=action_spec, distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        default_interaction_type=InteractionType.RANDOM, return_log_prob=False)


class _QNet(nn.Module):
    def __init__(self, obs_dim: int, action_spec: TensorSpec, config: SACConfig) -> None:
        super().__init__()
        low, high = action_spec.space.low.float(), action_spec.space.high.float()
        self.register_buffer("a_mid", (high + low) / 2)
        self.register_buffer("a_half", (high - low) / 2)
        self.mlp = _mlp(obs_dim + int(action_spec.shape[-1]), 1, config,
                        layer_norm=config.critic_layer_norm)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([obs, (action - self.a_mid) / self.a_half], dim=-1))


def make_critic(obs_dim: int, action_spec: TensorSpec, config: SACConfig) -> ValueOperator:
    """Q(s, a): one critic; SACLoss makes the twin copies (``num_qvalue_nets=2``)."""
    return ValueOperator(_QNet(obs_dim, action_spec, config), in_keys=[OBS_N, "action"],
                         out_keys=["state_action_value"])
