"""One SAC update of S seeds three ways, timed in one process on one thread:

    python -m experiments.bench_seed_axis

- S single fast updates (agents/sac/fast.py: one ``SACAgent.update(1)`` per seed);
- one ``SeedBatch`` update (agents/sac/batch.py: fast.py's hand-written gradients with a seed
  axis, torch's fused Adam per seed);
- autograd over stacked parameters: ``torch.func.stack_module_state`` and ``vmap`` of
  ``grad`` of the same three losses on TorchRL's networks, a fused Adam over the stacks;

at 64x64 / batch 64 and 256x256 / batch 128 (best of 3 bursts, ms per update of all S seeds).
The batched update keeps the hand-written gradients: it is the faster of the two batched
ways at 64x64 and no slower at 256x256.
"""
from __future__ import annotations

import copy
import math
import time

import numpy as np
import torch
from torch.func import functional_call, grad, stack_module_state, vmap
from torchrl.data import Bounded, Unbounded

from agents.sac import SACAgent, SACConfig
from agents.sac.batch import SeedBatch

OBS_DIM, SEEDS, ROWS = 3, 5, 2000


def _agents(cfg: SACConfig) -> list[SACAgent]:
    """SEEDS agents with ROWS synthetic transitions each (observations fitted)."""
    out = []
    for s in range(SEEDS):
        torch.manual_seed(s)
        a = SACAgent(cfg, observation_spec=Unbounded(shape=(OBS_DIM,)),
                     action_spec=Bounded(low=torch.full((1,), -15.0),
                                         high=torch.full((1,), 15.0), shape=(1,)))
        o = torch.randn(ROWS, OBS_DIM)
        a.replay.extend(obs=o, action=torch.rand(ROWS, 1) * 30 - 15, reward=-o[:, 0] ** 2,
                        next_obs=o + 0.1, terminated=torch.zeros(ROWS))
        a.normalizer.module.fit(a.replay.observations())
        out.append(a)
    return out


def _ms(fn, n: int) -> float:
    """Best of 3 bursts of ``n`` calls, ms a call (after 5 warm-up calls)."""
    for _ in range(5):
        fn()
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e3


class VmapSAC:
    """The fast update's three losses through autograd over stacked parameters, vmapped over
    the seeds (the twin critics vmapped inside)."""

    def __init__(self, agents: list[SACAgent]) -> None:
        a0 = agents[0]
        self.actor_base = copy.deepcopy(a0._actor_net).to("meta")
        self.critic_base = copy.deepcopy(a0.critic.module.mlp).to("meta")
        ap, _ = stack_module_state([a._actor_net for a in agents])
        cp, _ = stack_module_state([copy.deepcopy(a.critic.module.mlp)
                                    for a in agents for _ in range(2)])
        self.ap = {k: v.detach().requires_grad_() for k, v in ap.items()}
        self.cp = {k: v.reshape(SEEDS, 2, *v.shape[1:]).detach().requires_grad_()
                   for k, v in cp.items()}
        self.tp = {k: v.detach().clone() for k, v in self.cp.items()}
        self.la = torch.full((SEEDS,), math.log(0.1), requires_grad=True)
        self.opt = torch.optim.Adam([*self.ap.values(), *self.cp.values(), self.la], lr=1e-3,
                                    fused=True)
        self.a_mid, self.a_half = a0._a_mid, a0._a_half
        self.target_entropy, self.gamma = a0._fast.target_entropy, a0.config.gamma
        self.log_prob_const = a0._fast.log_prob_const

    def _sample(self, ap, x, eps):
        loc, scale = functional_call(self.actor_base, ap, (x,))
        pre = loc + scale * eps
        lp = (2 * torch.logaddexp(pre, -pre) - scale.log() - 0.5 * eps ** 2).sum(-1)
        return torch.tanh(pre), lp + self.log_prob_const

    def _q(self, cp, x):
        return vmap(lambda p: functional_call(self.critic_base, p, (x,)).squeeze(-1))(cp)

    def _loss(self, ap, cp, tp, la, o, a, r, o2, d, e1, e2):
        alpha = la.detach().exp()
        with torch.no_grad():
            t2, lp2 = self._sample(ap, o2, e1)
            y = r + self.gamma * (1 - d) * (self._q(tp, torch.cat([o2, t2], -1)).min(0).values
                                            - alpha * lp2)
        q = self._q(cp, torch.cat([o, (a - self.a_mid) / self.a_half], -1))
        t, lp = self._sample(ap, o, e2)
        q_pi = self._q({k: v.detach() for k, v in cp.items()}, torch.cat([o, t], -1))
        return (((q - y) ** 2).sum(0).mean() + (alpha * lp - q_pi.min(0).values).mean()
                + (-la * (lp.detach() + self.target_entropy)).mean())

    def step(self, batch) -> None:
        ga, gc, gl = vmap(grad(self._loss, argnums=(0, 1, 3)))(self.ap, self.cp, self.tp,
                                                              self.la, *batch)
        for k in self.ap:
            self.ap[k].grad = ga[k]
        for k in self.cp:
            self.cp[k].grad = gc[k]
        self.la.grad = gl
        self.opt.step()
        with torch.no_grad():
            torch._foreach_lerp_(list(self.tp.values()),
                                 [v.detach() for v in self.cp.values()], 0.02)


def main() -> None:
    torch.set_num_threads(1)
    for h, b in ((64, 64), (256, 128)):
        agents = _agents(SACConfig(hidden_sizes=(h, h), batch_size=b))
        n = 200 if h == 64 else 40
        single = _ms(lambda: [a.update(1) for a in agents], n)
        gens = [torch.Generator().manual_seed(s) for s in range(SEEDS)]
        batch = SeedBatch(agents, gens)
        due = np.ones(SEEDS, np.int64)
        batched = _ms(lambda: batch.update(due), n)
        vm = VmapSAC(agents)

        def vmap_step():
            rows = [torch.randint(a.replay.size, (b,), generator=g) for a, g in zip(agents, gens)]
            f = {k: torch.stack([a.replay.data[k][i] for a, i in zip(agents, rows)])
                 for k in agents[0].replay.data}
            vm.step((f["obs"], f["action"], f["reward"] * 0.1, f["next_obs"], f["terminated"],
                     torch.randn(SEEDS, b, 1), torch.randn(SEEDS, b, 1)))

        vmapped = _ms(vmap_step, max(n // 4, 10))
        print(f"{h}x{h} / batch {b}, {SEEDS} seeds: {SEEDS} single fast updates {single:.2f} "
              f"ms, SeedBatch {batched:.2f} ms ({single / batched:.2f}x), vmap + autograd "
              f"{vmapped:.2f} ms ({single / vmapped:.2f}x)", flush=True)


if __name__ == "__main__":
    main()
