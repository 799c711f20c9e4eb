"""One SAC update as plain tensor code with hand-written gradients, over the very parameters
TorchRL's SACLoss holds.

``SACLoss`` (agents/sac/agent.py, ``implementation="torchrl"``) computes the same three losses
through TensorDicts, ``to_module`` parameter swaps, vmapped critics and autograd; on one CPU
thread that machinery costs more than the arithmetic at 64x64 (about 5 ms an update against
1.1 ms here) and a third of a 256x256 update. ``FastSAC.step`` computes, per minibatch:

- the TD target y = r + gamma (1 - terminated) (min_k Q'_k(s', a') - alpha log pi(a'|s')),
  a' ~ pi(.|s'), from the target critics;
- the critic loss sum_k mean (Q_k(s, a) - y)^2 and its gradient for both critics;
- the actor loss mean(alpha log pi(a~|s) - min_k Q_k(s, a~)) and its gradient for the actor
  only (the critics' weights are constants in it), and the entropy-coefficient loss
  mean(-log_alpha (log pi + target entropy)) and its gradient;

and writes the gradients into the parameters' ``.grad`` for the optimizer, all without
autograd: its graph of a hundred small nodes is most of a 64x64 update's time. The backward
passes are the chain rule written out (linear, LayerNorm, ReLU / tanh / ELU, tanh squashing,
the scale's softplus); a test checks them against SACLoss with autograd to float tolerance.

The twin critics run as batched matrix products over the stacked [2, ...] parameters of
``SACLoss.qvalue_network_params``, feature-major ([2, features, batch]: h' = W h + b), so each
weight gradient comes out of one product in the parameter's own [out, in] layout. The actor is
the agent's own network. The Gaussian noise of both reparametrized samples is an input (drawn
by the caller in SACLoss's order: next state first, then the current one), so the step is
deterministic and ``torch.compile`` gives the eager numbers. Log-probabilities are TorchRL's
TanhNormal's: the Normal log-density of the pre-tanh sample, minus log|d tanh| =
2 (log 2 - x - softplus(-2x)), minus sum log(half range).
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


# ---------------------------------------------------------------------------- activations
def _relu_back(g: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    # one pass, in place (masked_fill_ with a mask: three)
    return torch.ops.aten.threshold_backward.grad_input(g, out, 0.0, grad_input=g)


def _tanh_back(g: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    return g.mul_(1.0 - out.square())


def _elu_back(g: torch.Tensor, out: torch.Tensor) -> torch.Tensor:  # ELU with alpha = 1
    return g.mul_(torch.where(out > 0, 1.0, out + 1.0))


#: activation module type -> (in-place forward, backward from the output; may reuse g)
_ACTIVATIONS: dict[type, tuple[Callable, Callable]] = {
    nn.ReLU: (torch.relu_, _relu_back),
    nn.Tanh: (torch.tanh_, _tanh_back),
    nn.ELU: (lambda x: F.elu(x, inplace=True), _elu_back),
}


def _activation(mod: nn.Module) -> tuple[Callable, Callable]:
    if type(mod) not in _ACTIVATIONS or (isinstance(mod, nn.ELU) and mod.alpha != 1.0):
        raise TypeError(f"the fast SAC update has no gradient for {mod!r}; use "
                        "implementation='torchrl' or one of relu, tanh, elu")
    return _ACTIVATIONS[type(mod)]


def _buf(ws: dict, key: tuple, shape) -> torch.Tensor:
    """The buffer ``ws[key]`` of ``shape`` (made on first use)."""
    t = ws.get(key)
    if t is None or t.shape != shape:
        t = ws[key] = torch.empty(tuple(shape))
    return t


# ---------------------------------------------------------------------------- the actor
class FunctionalActor:
    """The actor network ``nn.Sequential(MLP, NormalParamExtractor)`` (agents/sac/networks.py)
    as plain calls on its own parameters, batch-major: obs_n [B, in] -> (loc, scale), with an
    optional cache for ``backward``."""

    def __init__(self, actor_net: nn.Sequential) -> None:
        mlp, extractor = actor_net[0], actor_net[1]
        self.layers: list[list] = []  # [weight, bias, activation or None]
        for mod in mlp.children():
            if isinstance(mod, nn.Linear):
                self.layers.append([mod.weight, mod.bias, None])
            else:
                self.layers[-1][2] = _activation(mod)
        mapping = extractor.scale_mapping
        # tensordict's biased_softplus: scale = softplus(x + bias) + min_val >= scale_lb
        self.scale_bias, self.scale_min = float(mapping.bias), float(mapping.min_val)
        if self.scale_min < float(extractor.scale_lb):
            raise TypeError("the fast SAC update assumes the scale's lower clamp is inactive "
                            f"(min_val {self.scale_min} >= scale_lb {extractor.scale_lb})")
        self.params = [t for w, b, _ in self.layers for t in (w, b)]
        self.ws: dict[tuple, torch.Tensor] = {}  # as TwinCritics.ws

    def __call__(self, x: torch.Tensor, cache: list | None = None, tag: str | None = None
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(loc, scale, softplus input); ``cache`` (a list) collects what ``backward`` needs.
        With a ``tag``, the layer outputs go to buffers of that tag (``x``: [B, in])."""
        for k, (w, b, act) in enumerate(self.layers):
            if cache is not None:
                cache.append(x)
            x = (F.linear(x, w, b) if tag is None else
                 torch.addmm(b, x, w.t(), out=_buf(self.ws, (tag, k), (x.shape[0], w.shape[0]))))
            if act is not None:
                x = act[0](x)
                if cache is not None:
                    cache.append(x)
        loc, s = x.chunk(2, -1)
        s = s + self.scale_bias
        return loc, F.softplus(s) + self.scale_min, s

    def backward(self, cache: list, g: torch.Tensor) -> list[torch.Tensor]:
        """Gradients of (weight, bias) of every layer, in ``params`` order, from the gradient
        ``g`` [B, out] of the last layer's output."""
        grads: list[torch.Tensor] = []
        i = len(cache)
        for k in range(len(self.layers) - 1, -1, -1):
            w, _, act = self.layers[k]
            if act is not None:
                i -= 1
                g = act[1](g, cache[i])
            i -= 1
            grads += [g.sum(0), torch.mm(g.t(), cache[i], out=_buf(self.ws, ("dW", k), w.shape))]
            if k:
                g = torch.mm(g, w, out=_buf(self.ws, ("g", k), (g.shape[0], w.shape[1])))
        return grads[::-1]


# ---------------------------------------------------------------------------- the critics
class TwinCritics:
    """Both critics (the template MLP: Linear [, LayerNorm], activation, ..., Linear) over the
    stacked [2, ...] parameters ``params`` (SACLoss's TensorDictParams: the tensors themselves,
    so optimizer steps and ``load_state_dict``, both in place, reach them), feature-major."""

    def __init__(self, template: nn.Module, params) -> None:
        self.layers: list[list] = []  # [W [2,out,in], b [2,out], norm or None, act or None]
        for name, mod in template.named_children():
            key = ("module", "mlp", name)
            if isinstance(mod, nn.Linear):
                self.layers.append([params.get((*key, "weight")), params.get((*key, "bias")),
                                    None, None])
            elif isinstance(mod, nn.LayerNorm):
                self.layers[-1][2] = (params.get((*key, "weight")),
                                      params.get((*key, "bias")), float(mod.eps))
            else:
                self.layers[-1][3] = _activation(mod)
        self.params = []
        for w, b, norm, _ in self.layers:
            self.params += [w, b] + ([norm[0], norm[1]] if norm else [])
        #: buffers reused from update to update (layer outputs, gradients): memory that is
        #: already mapped and cached, where fresh [2, 256, 256] tensors cost page faults and
        #: cache misses (about 1 ms of a 256x256 update)
        self.ws: dict[tuple, torch.Tensor] = {}

    def __call__(self, x: torch.Tensor, cache: list | None = None, tag: str = "") -> torch.Tensor:
        """Q of both critics on the shared input ``x`` [B, in] -> [2, B] (a view of a buffer
        of ``tag``: calls that are alive at once need distinct tags)."""
        h = x.t().unsqueeze(0).expand(2, -1, -1)
        for k, (w, b, norm, act) in enumerate(self.layers):
            if cache is not None:
                cache.append(h)
            h = torch.baddbmm(b.unsqueeze(2), w, h,
                              out=_buf(self.ws, (tag, k), (2, w.shape[1], h.shape[2])))
            if norm is not None:
                nw, nb, eps = norm
                hc = h - h.mean(1, keepdim=True)
                rstd = torch.rsqrt(hc.square().mean(1, keepdim=True) + eps)
                y = hc.mul_(rstd)
                if cache is not None:
                    cache += [y, rstd]
                h = torch.addcmul(nb.unsqueeze(2), y, nw.unsqueeze(2))
            if act is not None:
                h = act[0](h)
                if cache is not None:
                    cache.append(h)
        return h.squeeze(1)

    def backward(self, cache: list, g: torch.Tensor, *, weights: bool
                 ) -> tuple[list[torch.Tensor], torch.Tensor | None]:
        """From dL/dQ ``g`` [2, B]: the parameters' gradients in ``params`` order (``weights``)
        or, without them, the gradient of the shared input, summed over both critics [B, in]."""
        grads: list[torch.Tensor] = []
        g = g.unsqueeze(1)
        i = len(cache)
        for k in range(len(self.layers) - 1, -1, -1):
            w, _, norm, act = self.layers[k]
            if act is not None:
                i -= 1
                g = act[1](g, cache[i])
            if norm is not None:
                y, rstd = cache[i - 2], cache[i - 1]
                i -= 2
                if weights:
                    grads += [g.sum(2), (g * y).sum(2)]  # (bias, weight), reversed below
                dy = g * norm[0].unsqueeze(2)
                g = rstd * (dy - dy.mean(1, keepdim=True)
                            - y * (dy * y).mean(1, keepdim=True))
            i -= 1
            if weights:
                grads += [g.sum(2), torch.bmm(g, cache[i].transpose(1, 2),
                                              out=_buf(self.ws, ("dW", k), tuple(w.shape)))]
            if k or not weights:
                g = torch.bmm(w.transpose(1, 2), g,
                              out=_buf(self.ws, ("g", k), (2, w.shape[2], g.shape[2])))
        return (grads[::-1], None) if weights else ([], g.sum(0).t())


# ---------------------------------------------------------------------------- the update
class FastSAC:
    """``step(obs_n, action, reward, next_obs_n, terminated, eps_next, eps_cur)`` -> (actor,
    critic, alpha loss, alpha, entropy) as a tensor, with every gradient written to ``.grad``. Inputs
    are batch-first, observations normalized, ``reward`` already scaled, ``terminated`` 0/1
    floats, ``action`` in physical units."""

    def __init__(self, *, actor_net: nn.Sequential, critic_template: nn.Module,
                 qvalue_params, target_params, log_alpha: torch.Tensor,
                 target_entropy: float, gamma: float, a_mid: torch.Tensor,
                 a_half: torch.Tensor, min_log_alpha: float | None,
                 max_log_alpha: float | None, fixed_alpha: bool) -> None:
        self.actor = FunctionalActor(actor_net)
        self.critics = TwinCritics(critic_template, qvalue_params)
        self.targets = TwinCritics(critic_template, target_params)
        self.log_alpha = log_alpha
        self.fixed_alpha = fixed_alpha
        self.target_entropy = float(target_entropy)
        self.gamma = float(gamma)
        self.a_mid, self.a_half = a_mid.clone(), a_half.clone()
        self.act_dim = a_half.numel()
        #: the constant part of log pi: Normal's -log sqrt(2 pi), tanh's -2 log 2 per action
        #: dimension, and the affine map's -sum log(half range)
        self.log_prob_const = float(self.act_dim * (-_LOG_SQRT_2PI - 2 * _LOG2)
                                    - torch.log(a_half).sum())
        self.min_log_alpha, self.max_log_alpha = min_log_alpha, max_log_alpha

    def alpha(self) -> torch.Tensor:
        if self.min_log_alpha is not None or self.max_log_alpha is not None:
            self.log_alpha.data.clamp_(self.min_log_alpha, self.max_log_alpha)
        return self.log_alpha.detach().exp()

    def _sample(self, loc, scale, eps):
        """(tanh of the reparametrized pre-tanh sample, its log-probability).

        log N(pre; loc, scale) = -eps^2 / 2 - log scale - log sqrt(2 pi), and
        log |d tanh / dx| = 2 (log 2 - x - softplus(-2x)) = 2 log 2 - 2 logaddexp(x, -x)."""
        pre = torch.addcmul(loc, scale, eps)
        tanh = torch.tanh(pre)
        log_prob = (2.0 * torch.logaddexp(pre, -pre) - scale.log() - 0.5 * eps.square()
                    ).sum(-1) + self.log_prob_const
        return tanh, log_prob

    @torch.no_grad()
    def step(self, obs_n, action, reward, next_obs_n, terminated, eps_next, eps_cur
             ) -> torch.Tensor:
        n = obs_n.shape[0]
        alpha = self.alpha()
        # TD target
        loc, scale, _ = self.actor(next_obs_n, tag="next")
        t_next, logp_next = self._sample(loc, scale, eps_next)
        q_next = self.targets(torch.cat([next_obs_n, t_next.clamp(-TANH_MAX, TANH_MAX)], -1),
                              tag="target")
        target = reward + self.gamma * (1.0 - terminated) * (
            torch.minimum(q_next[0], q_next[1]) - alpha * logp_next)
        # critic loss and its gradient
        cache: list = []
        q = self.critics(torch.cat([obs_n, (action - self.a_mid) / self.a_half], -1), cache,
                         tag="q")
        diff = q - target
        loss_q = diff.square().sum(0).mean()
        critic_grads, _ = self.critics.backward(cache, diff * (2.0 / n), weights=True)
        # actor loss through the critics (their weights constant), and its gradient
        a_cache: list = []
        loc, scale, s = self.actor(obs_n, a_cache, tag="cur")
        tanh, logp = self._sample(loc, scale, eps_cur)
        p_cache: list = []
        q_pi = self.critics(torch.cat([obs_n, tanh.clamp(-TANH_MAX, TANH_MAX)], -1), p_cache,
                            tag="pi")
        first = q_pi[0] <= q_pi[1]
        loss_actor = (alpha * logp - torch.where(first, q_pi[0], q_pi[1])).mean()
        g_min = torch.stack([first, ~first]).to(q_pi.dtype) * (-1.0 / n)
        _, d_input = self.critics.backward(p_cache, g_min, weights=False)
        d_logp = alpha / n
        d_pre = d_input[:, -self.act_dim:] * (1.0 - tanh.square()) + (2.0 * d_logp) * tanh
        d_scale = d_pre * eps_cur - d_logp / scale
        d_out = torch.cat([d_pre, d_scale * torch.sigmoid(s)], -1)
        actor_grads = self.actor.backward(a_cache, d_out)
        # entropy coefficient
        logp_err = logp + self.target_entropy
        loss_alpha = (-self.log_alpha.detach() * logp_err).mean()
        for p, g in zip(self.critics.params + self.actor.params, critic_grads + actor_grads):
            p.grad = g
        if not self.fixed_alpha:
            self.log_alpha.grad = -logp_err.mean().reshape(self.log_alpha.shape)
        return torch.stack([loss_actor, loss_q, loss_alpha, alpha, -logp.mean()])


def maybe_compile(fn: Callable, enabled: bool) -> Callable:
    """``torch.compile(fn)`` when ``enabled`` (inductor's CPU backend), else ``fn``."""
    return torch.compile(fn, dynamic=False) if enabled else fn
