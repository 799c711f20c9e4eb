"""The SAC losses as plain tensor code, over the very parameters TorchRL's SACLoss holds.

``SACLoss`` (agents/sac/agent.py, ``implementation="torchrl"``) computes the same three losses
through TensorDicts, ``to_module`` parameter swaps and vmapped critics; on one CPU thread that
machinery costs more than the arithmetic at 64x64 (about 5.5 ms an update against 2 ms) and
a third of it at 256x256. This module computes, per minibatch:

- the TD target y = r + gamma (1 - terminated) (min_k Q'_k(s', a') - alpha log pi(a'|s')),
  a' ~ pi(.|s') from the target critics (no gradient);
- the critic loss sum_k mean (Q_k(s, a) - y)^2;
- the actor loss mean(alpha log pi(a~|s) - min_k Q_k(s, a~)), with the critics' parameters
  detached, and the entropy-coefficient loss mean(-log_alpha (log pi + target entropy)).

The twin critics run as batched matrix products over the stacked [2, ...] parameters of
``SACLoss.qvalue_network_params``; the actor is the agent's own network. The Gaussian noise of
both reparametrized samples is an input (drawn by the caller in SACLoss's order: next state
first, then the current one), so the function is deterministic and ``torch.compile`` gives the
eager numbers. Log-probabilities are TorchRL's TanhNormal's: the Normal log-density of the
pre-tanh sample, minus log|d tanh| = 2 (log 2 - x - softplus(-2x)), minus sum log(half range).
"""
from __future__ import annotations

import math
from typing import Callable

import torch
import torch.nn.functional as F
from torch import nn

_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
_LOG2 = math.log(2.0)
#: largest float32 below 1: TorchRL's safe tanh keeps |tanh| below it
TANH_MAX = 1.0 - torch.finfo(torch.float32).eps


class SACLosses(nn.Module):
    """``forward(obs_n, action, reward, next_obs_n, terminated, eps_next, eps_cur)`` -> (critic
    loss, actor loss, alpha loss, entropy); inputs are batch-first, observations normalized,
    ``reward`` already scaled, ``terminated`` 0/1 floats, ``action`` in physical units."""

    def __init__(self, *, actor_net: nn.Module, critic_template: nn.Module,
                 qvalue_params, target_params, log_alpha: torch.Tensor,
                 target_entropy: float, gamma: float, a_mid: torch.Tensor,
                 a_half: torch.Tensor, min_log_alpha: float | None,
                 max_log_alpha: float | None) -> None:
        super().__init__()
        self.actor_net = actor_net
        self.q_layers = _critic_layers(critic_template, qvalue_params)
        self.t_layers = _critic_layers(critic_template, target_params)
        self.log_alpha = log_alpha
        self.target_entropy = float(target_entropy)
        self.gamma = float(gamma)
        self.register_buffer("a_mid", a_mid.clone())
        self.register_buffer("a_half", a_half.clone())
        self.log_half_sum = float(torch.log(a_half).sum())
        self.min_log_alpha, self.max_log_alpha = min_log_alpha, max_log_alpha

    def alpha(self) -> torch.Tensor:
        if self.min_log_alpha is not None or self.max_log_alpha is not None:
            self.log_alpha.data.clamp_(self.min_log_alpha, self.max_log_alpha)
        return self.log_alpha.detach().exp()

    def _sample(self, obs_n: torch.Tensor, eps: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(tanh of the reparametrized pre-tanh sample, its log-probability)."""
        loc, scale = self.actor_net(obs_n)
        pre = loc + scale * eps
        squashed = torch.tanh(pre).clamp(-TANH_MAX, TANH_MAX)
        log_prob = (-0.5 * eps.square() - scale.log() - _LOG_SQRT_2PI
                    - 2.0 * (_LOG2 - pre - F.softplus(-2.0 * pre))).sum(-1) - self.log_half_sum
        return squashed, log_prob

    def forward(self, obs_n, action, reward, next_obs_n, terminated, eps_next, eps_cur):
        alpha = self.alpha()
        with torch.no_grad():
            a_next, logp_next = self._sample(next_obs_n, eps_next)
            q_next = _critics(self.t_layers, torch.cat([next_obs_n, a_next], -1)).squeeze(-1)
            v_next = torch.minimum(q_next[0], q_next[1]) - alpha * logp_next
            target = reward + self.gamma * (1.0 - terminated) * v_next
        q = _critics(self.q_layers, torch.cat([obs_n, (action - self.a_mid) / self.a_half], -1))
        loss_q = (q.squeeze(-1) - target).square().sum(0).mean()
        a_cur, logp = self._sample(obs_n, eps_cur)
        frozen = [(kind, *(t.detach() if isinstance(t, torch.Tensor) else t for t in rest))
                  for kind, *rest in self.q_layers]
        q_pi = _critics(frozen, torch.cat([obs_n, a_cur], -1)).squeeze(-1)
        loss_actor = (alpha * logp - torch.minimum(q_pi[0], q_pi[1])).mean()
        logp_d = logp.detach()
        loss_alpha = (-self.log_alpha * (logp_d + self.target_entropy)).mean()
        return loss_q, loss_actor, loss_alpha, -logp_d.mean()


def _critic_layers(template: nn.Module, params) -> list[tuple]:
    """The critic MLP (``template``: Linear / LayerNorm / activation modules in order) as a list
    of ops on the stacked twin parameters ``params`` (SACLoss's TensorDictParams, leading dim 2):
    ("linear", W [2, out, in], b [2, out]), ("norm", w [2, H], b [2, H], eps) and ("act",
    module). The tensors are SACLoss's own, so optimizer steps and ``load_state_dict`` (both in
    place) reach them."""
    layers: list[tuple] = []
    for name, mod in template.named_children():
        key = ("module", "mlp", name)
        if isinstance(mod, nn.Linear):
            w, b = params.get((*key, "weight")), params.get((*key, "bias"))
            layers.append(("linear", w, b))
        elif isinstance(mod, nn.LayerNorm):
            w, b = params.get((*key, "weight")), params.get((*key, "bias"))
            layers.append(("norm", w, b, float(mod.eps)))
        else:
            layers.append(("act", mod))
    return layers


def _critics(layers: list[tuple], x: torch.Tensor) -> torch.Tensor:
    """Both critics on the shared input ``x`` [B, in] -> [2, B, 1]."""
    h = x.unsqueeze(0).expand(2, *x.shape)
    for kind, *p in layers:
        if kind == "linear":
            w, b = p
            h = torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2))
        elif kind == "norm":
            w, b, eps = p
            h = torch.addcmul(b.unsqueeze(1), F.layer_norm(h, h.shape[-1:], eps=eps),
                              w.unsqueeze(1))
        else:
            h = p[0](h)
    return h


def maybe_compile(fn: Callable, enabled: bool) -> Callable:
    """``torch.compile(fn)`` when ``enabled`` (inductor's CPU backend), else ``fn``."""
    return torch.compile(fn, dynamic=False) if enabled else fn
