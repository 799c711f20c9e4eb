"""S SAC agents of one configuration (S seeds of one task and method) trained in lockstep: one
batched update for all of them.

``SeedBatch`` holds S ordinary ``SACAgent``s (each built under its own seed, so each starts
from the parameters it would have alone) and trains them together:

- the parameters, target critics, evaluation averages, log-alphas and Adam moments of the S
  agents live in flat [S, ...] tensors, one per network (actor [S, P_actor]; critics
  [S, 2, P_critic], the twin pair of each seed side by side), so that an Adam step, a Polyak
  step or a gradient-norm clip is a handful of tensor operations for every seed at once;
- an update is agents/sac/fast.py's with a seed axis: the actors as batched matrix products
  over [S, out, in] weights, the 2S critics over [2S, out, in], every loss a mean over each
  seed's own minibatch, and the gradients written out by hand as there;
- each seed keeps what it has alone: its replay buffer (``agent.replay``), its counters
  (frames, updates, the update-to-data ratio's debt, the episode top-up), its observation
  statistics, and its own torch generator, from which its minibatches, the noise of its
  reparametrized samples and its exploration are drawn in the order the agent alone draws
  them from the global generator. A seed in a batch therefore makes the updates it would make
  alone, on the same minibatches with the same noise, to float rounding (a batch's matrix
  products round differently from one seed's).

Seeds need not make the same number of updates at a step (an episode that ended early gets
its top-up, a seed still in its random phase makes none): a step's updates run in rounds, and
a seed sits out the rounds it does not owe (its Adam, Polyak and averaging steps are masked,
and it draws nothing). ``sync(i)`` writes seed i's state back into ``agents[i]`` (its
networks, targets, log-alpha and optimizer state, in the agent's own layout), after which
``agents[i].state_dict()`` is the checkpoint the agent alone would write and ``agents[i].act``
its evaluation policy; ``load(i)`` reads an agent's state in again (after its
``load_state_dict``).

Adam is torch's fused kernel (the agents' own optimizer's) on each seed's flat rows, with a
step count per seed and network; gradient clipping is torch's ``clip_grad_norm_`` per seed
and network. The seeds' replay buffers are rows of one [S, capacity, ...] storage (each
agent's buffer a view of its row), so a round draws every seed's minibatch in one gather.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch

from agents.sac.agent import SACAgent
from agents.sac.fast import TANH_MAX, _buf

__all__ = ["SeedBatch"]

_LOSS_KEYS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")
_BETAS, _EPS = (0.9, 0.999), 1e-8  # torch.optim.Adam's defaults, which SACAgent uses


class _Flat:
    """One network of every seed as a flat tensor ``data`` [S, *pre, P] (``pre``: (2,) for the
    twin critics), with views of each parameter: ``views[k]`` [S*prod(pre), *shape]."""

    def __init__(self, S: int, pre: tuple[int, ...], shapes: Sequence[torch.Size]) -> None:
        self.S, self.pre, self.shapes = S, pre, [torch.Size(s) for s in shapes]
        self.sizes = [int(math.prod(s)) for s in self.shapes]
        self.offsets = np.cumsum([0] + self.sizes).tolist()
        self.data = torch.zeros(S, *pre, self.offsets[-1])
        self.views = self.split(self.data)

    def split(self, flat: torch.Tensor) -> list[torch.Tensor]:
        """Views of ``flat`` (laid out as ``data``) per parameter, the seed and ``pre`` axes
        merged into one leading axis."""
        rows = flat.view(-1, self.offsets[-1])
        return [rows[:, a:a + n].view(rows.shape[0], *s)
                for a, n, s in zip(self.offsets, self.sizes, self.shapes)]

    def zeros(self) -> torch.Tensor:
        return torch.zeros_like(self.data)

    def seed_views(self, flat: torch.Tensor, i: int) -> list[torch.Tensor]:
        """Seed i's parameters in ``flat``, each shaped as the agent holds it ([*pre, *shape])."""
        row = flat[i]
        return [row[..., a:a + n].reshape(*self.pre, *s) if self.pre else row[a:a + n].view(s)
                for a, n, s in zip(self.offsets, self.sizes, self.shapes)]

    def read(self, flat: torch.Tensor, i: int, tensors: Sequence[torch.Tensor]) -> None:
        for v, t in zip(self.seed_views(flat, i), tensors):
            v.copy_(t.detach().reshape(v.shape))

    def write(self, flat: torch.Tensor, i: int, tensors: Sequence[torch.Tensor]) -> None:
        with torch.no_grad():
            for v, t in zip(self.seed_views(flat, i), tensors):
                t.copy_(v.reshape(t.shape))


class _Adam:
    """torch's fused Adam (``torch._fused_adam_``, the kernel of the agents' own
    ``torch.optim.Adam(fused=True)``) over one network's flat parameters, a tensor and a step
    count per seed, stepping the seeds it is given."""

    def __init__(self, flat: _Flat) -> None:
        self.flat = flat
        self.m, self.v = flat.zeros(), flat.zeros()
        self.steps = [torch.zeros((), dtype=torch.float32) for _ in range(flat.S)]

    def update(self, grad: torch.Tensor, lr: list[float], seeds: Sequence[int],
               rows: Sequence[int]) -> None:
        """One Adam step of each seed ``seeds[j]`` with its learning rate ``lr[seeds[j]]`` and
        the gradient ``grad[rows[j]]``."""
        by_lr: dict[float, list[tuple[int, int]]] = {}
        for i, r in zip(seeds, rows):
            by_lr.setdefault(lr[i], []).append((int(i), int(r)))
        for rate, pairs in by_lr.items():
            part = [i for i, _ in pairs]
            steps = [self.steps[i] for i in part]
            torch._foreach_add_(steps, 1)
            torch._fused_adam_([self.flat.data[i] for i in part], [grad[r] for _, r in pairs],
                               [self.m[i] for i in part], [self.v[i] for i in part], [], steps,
                               amsgrad=False, lr=rate, beta1=_BETAS[0], beta2=_BETAS[1],
                               weight_decay=0.0, eps=_EPS, maximize=False)


class _Net:
    """The parameters an update computes with, flat ([S', ...] of actor, critics, target
    critics, log-alpha: the batch's own tensors, or a few seeds' gathered copies), their
    layers' views, and gradient buffers of the same layout."""

    def __init__(self, batch: "SeedBatch", actor: torch.Tensor, critic: torch.Tensor,
                 target: torch.Tensor, alpha: torch.Tensor) -> None:
        self.actor, self.critic, self.target, self.alpha = actor, critic, target, alpha
        a = batch.actor.split(actor)
        self.A = [a[k:k + 2] for k in range(0, len(a), 2)]  # [S', out, in], [S', out]
        self.C = batch._critic_params(batch.critic.split(critic))  # [2S', out, in], ...
        self.T = batch._critic_params(batch.target.split(target))
        self.grads = {"actor": torch.zeros_like(actor), "critic": torch.zeros_like(critic),
                      "alpha": torch.zeros_like(alpha)}
        self.gviews = {"actor": batch.actor.split(self.grads["actor"]),
                       "critic": batch.critic.split(self.grads["critic"])}


class SeedBatch:
    """S ``SACAgent``s of one configuration and one pair of spaces, trained in lockstep
    (module docstring); ``generators[i]`` is seed i's torch generator (its state: what the
    global generator's would be for that seed alone)."""

    def __init__(self, agents: Sequence[SACAgent], generators: Sequence[torch.Generator]) -> None:
        if not agents or len(agents) != len(generators):
            raise ValueError(f"a seed batch needs one generator per agent (and at least one "
                             f"agent), got {len(agents)} agents and {len(generators)} generators")
        a0 = agents[0]
        for a in agents[1:]:
            if (a.config != a0.config or a.obs_dim != a0.obs_dim or a.act_dim != a0.act_dim
                    or not torch.equal(a._a_half, a0._a_half)
                    or not torch.equal(a._a_mid, a0._a_mid)):
                raise ValueError("a seed batch trains agents of one configuration and one pair "
                                 "of observation and action spaces")
        if a0.config.implementation != "fast":
            raise ValueError("a seed batch runs the fast update (sac.implementation='fast'), "
                             f"got {a0.config.implementation!r}")
        self.agents, self.gens = list(agents), list(generators)
        self.S = S = len(agents)
        self.config = cfg = a0.config
        fast = a0._fast
        self._actor_layers = [act for _, _, act in fast.actor.layers]
        self._critic_layers = [(norm[2] if norm else None, act)
                               for _, _, norm, act in fast.critics.layers]
        self.scale_bias, self.scale_min = fast.actor.scale_bias, fast.actor.scale_min
        self.log_prob_const, self.target_entropy = fast.log_prob_const, fast.target_entropy
        self.gamma, self.act_dim, self.obs_dim = fast.gamma, a0.act_dim, a0.obs_dim
        self.min_log_alpha, self.max_log_alpha = fast.min_log_alpha, fast.max_log_alpha
        self.a_mid, self.a_half = a0._a_mid.clone(), a0._a_half.clone()
        self.ema = cfg.eval_ema is not None
        self._base_lr = {"actor": cfg.actor_lr, "critic": cfg.critic_lr, "alpha": cfg.alpha_lr}

        self.actor = _Flat(S, (), [p.shape for p in fast.actor.params])
        self.critic = _Flat(S, (2,), [p.shape[1:] for p in fast.critics.params])
        self.target = _Flat(S, (2,), [p.shape[1:] for p in fast.targets.params])
        self.eval = _Flat(S, (), [p.shape for p in a0._ema[0]]) if self.ema else None
        self.alpha = _Flat(S, (), [fast.log_alpha.shape])
        self.opt = {"actor": _Adam(self.actor), "critic": _Adam(self.critic),
                    "alpha": _Adam(self.alpha)}
        self._nets: dict[int, _Net] = {}  # the gathered parameters of rounds of k < S seeds
        self._full = _Net(self, self.actor.data, self.critic.data, self.target.data,
                          self.alpha.data)
        self.norm_loc = torch.zeros(S, 1, self.obs_dim)
        self.norm_scale = torch.ones(S, 1, self.obs_dim)
        self.norm_clip = [a.normalizer.module.clip for a in agents]
        self.norm_on = a0.normalizer.module.enabled
        self.ws: dict[tuple, torch.Tensor] = {}
        # each seed's minibatch, gathered from its replay buffer into [S, B, ...]
        B = cfg.batch_size
        self._batch = {"obs": torch.zeros(S, B, self.obs_dim),
                       "action": torch.zeros(S, B, self.act_dim), "reward": torch.zeros(S, B),
                       "next_obs": torch.zeros(S, B, self.obs_dim),
                       "terminated": torch.zeros(S, B)}
        self._eps = torch.zeros(2, S, B, self.act_dim)
        self._pending: dict[int, int] = {}  # seed -> updates kept for ``flush``
        self._idx = torch.zeros(S, B, dtype=torch.long)
        # the seeds' replay buffers side by side, [S, capacity, ...]: each agent's buffer
        # becomes its row (views: its own extend, load_state_dict and state_dict reach it), so
        # that a round's minibatches are one gather per field
        cap = a0.replay.capacity
        self._store = {k: torch.zeros(S, *v.shape, dtype=v.dtype) for k, v in
                       a0.replay.data.items()}
        self._row0 = (torch.arange(S) * cap).view(S, 1)
        for i, a in enumerate(agents):
            if a.replay.capacity != cap:
                raise ValueError("a seed batch needs replay buffers of one capacity")
            for k, store in self._store.items():
                store[i].copy_(a.replay.data[k])
                a.replay.data[k] = store[i]
        for i in range(S):
            self.load(i)

    def _flat(self, name: str) -> _Flat:
        return {"actor": self.actor, "critic": self.critic, "alpha": self.alpha}[name]

    def _subset(self, idx: torch.Tensor) -> "_Net":
        """The parameters of the seeds ``idx`` gathered into a net of their own (copies: a
        round of a few seeds computes on them alone; its gradients come back by row)."""
        k = len(idx)
        net = self._nets.get(k)
        if net is None:
            net = self._nets[k] = _Net(self, *(f.data[:k].clone() for f in (
                self.actor, self.critic, self.target, self.alpha)))
        for f, mine in ((self.actor, net.actor), (self.critic, net.critic),
                        (self.target, net.target), (self.alpha, net.alpha)):
            torch.index_select(f.data, 0, idx, out=mine)
        return net

    def _critic_params(self, views: list[torch.Tensor]) -> list[tuple]:
        out, k = [], 0
        for eps, _ in self._critic_layers:
            w, b = views[k], views[k + 1]
            k += 2
            norm = None
            if eps is not None:
                norm = (views[k], views[k + 1], eps)
                k += 2
            out.append((w, b, norm))
        return out

    # ------------------------------------------------------------------ agents <-> batch
    def _agent_tensors(self, a: SACAgent) -> dict[str, list[torch.Tensor]]:
        t = {"actor": a._fast.actor.params, "critic": a._fast.critics.params,
             "target": a._fast.targets.params, "alpha": [a.loss.log_alpha]}
        if self.ema:
            t["eval"] = a._ema[0]
        return t

    def _flats(self) -> dict[str, _Flat]:
        f = {"actor": self.actor, "critic": self.critic, "target": self.target,
             "alpha": self.alpha}
        if self.ema:
            f["eval"] = self.eval
        return f

    def load(self, i: int) -> None:
        """Read ``agents[i]``'s networks, log-alpha, optimizer state and observation
        statistics into the batch (after the agent's ``load_state_dict``)."""
        a = self.agents[i]
        tensors, flats = self._agent_tensors(a), self._flats()
        for k, f in flats.items():
            f.read(f.data, i, tensors[k])
        for g in a.optimizer.param_groups:
            opt, flat = self.opt[g["name"]], self._flat(g["name"])
            order = {id(p): j for j, p in enumerate(tensors[g["name"]])}
            states = [a.optimizer.state.get(p, {}) for p in g["params"]]
            steps = {float(s["step"]) for s in states if "step" in s}
            if len(steps) > 1:
                raise ValueError(f"the {g['name']} parameters of seed {i} have taken different "
                                 f"numbers of Adam steps {sorted(steps)}")
            opt.steps[i].fill_(steps.pop() if steps else 0.0)
            mv = ([torch.zeros_like(p) for p in tensors[g["name"]]],
                  [torch.zeros_like(p) for p in tensors[g["name"]]])
            for p, s in zip(g["params"], states):
                if s:
                    mv[0][order[id(p)]] = s["exp_avg"]
                    mv[1][order[id(p)]] = s["exp_avg_sq"]
            flat.read(opt.m, i, mv[0])
            flat.read(opt.v, i, mv[1])
        self._load_normalizer(i)

    def _load_normalizer(self, i: int) -> None:
        norm = self.agents[i].normalizer.module
        self.norm_loc[i, 0].copy_(norm.loc)
        self.norm_scale[i, 0].copy_(norm.scale)

    def sync(self, i: int) -> None:
        """Write seed i's state into ``agents[i]`` (networks, targets, evaluation average,
        log-alpha, optimizer state and learning rates in the agent's own layout)."""
        a = self.agents[i]
        tensors, flats = self._agent_tensors(a), self._flats()
        for k, f in flats.items():
            f.write(f.data, i, tensors[k])
        for g in a.optimizer.param_groups:
            opt, flat = self.opt[g["name"]], self._flat(g["name"])
            step = float(opt.steps[i])
            if step == 0:  # never stepped: torch's Adam holds no state for these yet
                for p in g["params"]:
                    a.optimizer.state.pop(p, None)
                continue
            ms, vs = flat.seed_views(opt.m, i), flat.seed_views(opt.v, i)
            order = {id(p): j for j, p in enumerate(tensors[g["name"]])}
            for p in g["params"]:
                j = order[id(p)]
                a.optimizer.state[p] = {"step": torch.tensor(step, dtype=torch.float32),
                                        "exp_avg": ms[j].reshape(p.shape).clone(),
                                        "exp_avg_sq": vs[j].reshape(p.shape).clone()}
            # the rate of the agent's last update (set before it, at updates - 1)
            g["lr"] = self._base_lr[g["name"]] * (
                1.0 if self.config.lr_half_life is None
                else 0.5 ** (max(a.updates - 1, 0) / self.config.lr_half_life))

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def explore(self, obs: np.ndarray, rows: Sequence[int]) -> np.ndarray:
        """The collection policy of seeds ``rows`` on their observations ``obs`` [len(rows),
        obs_dim]: ``SACAgent.explore`` of each, its noise drawn from its own generator."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(len(rows), 1, -1)
        out = torch.empty(len(rows), self.act_dim)
        rand = [k for k, i in enumerate(rows)
                if self.agents[i].frames < self.config.init_random_frames]
        for k in rand:
            out[k] = self.a_mid + self.a_half * (
                2 * torch.rand(self.act_dim, generator=self.gens[rows[k]]) - 1)
        pol = [k for k in range(len(rows)) if k not in set(rand)]
        if pol:
            which = [rows[k] for k in pol]
            idx = None if which == list(range(self.S)) else torch.tensor(which)
            loc, scale, _ = self._actor(self._normalize(x[pol], idx), idx=idx)
            noise = torch.stack([torch.empty(self.act_dim).normal_(generator=self.gens[rows[k]])
                                 for k in pol]).unsqueeze(1)
            pre = loc + scale * noise
            out[pol] = (self.a_mid + self.a_half * torch.tanh(pre).clamp(-TANH_MAX, TANH_MAX)
                        ).squeeze(1)
        return out.numpy()

    def _normalize(self, x: torch.Tensor, idx: torch.Tensor | None = None,
                   stats: tuple = (None, None)) -> torch.Tensor:
        if not self.norm_on:
            return x
        if stats[0] is not None:
            loc, scale = stats
        else:
            loc, scale = (self.norm_loc, self.norm_scale) if idx is None else (
                self.norm_loc[idx], self.norm_scale[idx])
        return ((x - loc) / scale).clamp(-self.norm_clip[0], self.norm_clip[0])

    # ------------------------------------------------------------------ learning
    def observe(self, rows: Sequence[int], obs, action, reward, next_obs, terminated, done,
                *, defer: bool = False) -> list[dict[str, float]]:
        """``SACAgent.observe`` of one transition for each seed in ``rows`` (arrays with one
        row per entry of ``rows``): store it and run the updates now due, every seed's at
        once. Returns each seed's mean losses of its updates (empty when it made none).

        ``defer``: a seed whose episode ends here (``done``) keeps its updates of this step
        (the episode's top-up among them) for ``flush``, which runs those of every seed
        waiting at once; its losses come from ``flush``. Nothing happens to a seed between
        its episode's last step and its next action, so when its updates run does not
        change them."""
        cfg = self.config
        n = len(rows)
        obs = torch.as_tensor(np.asarray(obs, np.float32)).reshape(n, self.obs_dim)
        act = torch.as_tensor(np.asarray(action, np.float32)).reshape(n, self.act_dim)
        rew = torch.as_tensor(np.asarray(reward, np.float32)).reshape(n)
        nxt = torch.as_tensor(np.asarray(next_obs, np.float32)).reshape(n, self.obs_dim)
        term = torch.as_tensor(np.asarray(terminated, np.float32)).reshape(n)
        done = np.asarray(done, bool).reshape(n)
        due = np.zeros(self.S, np.int64)
        pos = []
        for i in rows:  # Replay.extend of one transition per seed, written in one go below
            rep = self.agents[i].replay
            pos.append(rep.cursor)
            rep.cursor = (rep.cursor + 1) % rep.capacity
            rep.size = min(rep.size + 1, rep.capacity)
        at = (torch.as_tensor(list(rows)), torch.as_tensor(pos))
        for k, v in (("obs", obs), ("action", act), ("reward", rew), ("next_obs", nxt),
                     ("terminated", term)):
            self._store[k][at] = v
        for k, i in enumerate(rows):
            a = self.agents[i]
            a.frames += 1
            d = a.updates_due()
            a._utd_updates += d
            if done[k] and a.frames >= a.learning_starts:
                d = max(d, cfg.min_updates_per_episode - a.episode_updates)
            due[i] = d
        if defer:
            for k, i in enumerate(rows):
                if done[k]:
                    self._pending[int(i)] = int(due[i])
                    due[i] = 0
        sums = self.update(due)
        out = []
        for k, i in enumerate(rows):
            if done[k] and defer:
                out.append({})
                continue
            if done[k]:
                self.agents[i].episode_updates = 0
            out.append(dict(zip(_LOSS_KEYS, (sums[i] / due[i]).tolist())) if due[i] else {})
        return out

    def flush(self) -> dict[int, dict[str, float]]:
        """Run the updates ``observe(..., defer=True)`` kept, every waiting seed's at once;
        returns each waiting seed's mean losses of them (empty when it owed none)."""
        due = np.zeros(self.S, np.int64)
        for i, d in self._pending.items():
            due[i] = d
        sums = self.update(due)
        out = {}
        for i in self._pending:
            self.agents[i].episode_updates = 0
            out[i] = dict(zip(_LOSS_KEYS, (sums[i] / due[i]).tolist())) if due[i] else {}
        self._pending = {}
        return out

    def update(self, due: np.ndarray) -> torch.Tensor:
        """``due[i]`` gradient updates of seed i, in rounds of one update of every seed that
        still owes one; returns the summed losses [S, 5]."""
        sums = torch.zeros(self.S, 5)
        rounds = int(due.max(initial=0))
        if not rounds:
            return sums
        for i in np.flatnonzero(due):
            norm = self.agents[i].normalizer.module
            if len(self.agents[i].replay) == 0:
                raise RuntimeError("SeedBatch.update called with an empty replay buffer")
            if norm.enabled and not bool(norm.fitted):
                norm.fit(self.agents[i].replay.observations())
                self._load_normalizer(i)
        flush = self.config.flush_denormal
        if flush:
            torch.set_flush_denormal(True)
        try:
            for r in range(rounds):
                on = due > r
                sums += self._round(on)
        finally:
            if flush:
                torch.set_flush_denormal(False)
        return sums

    def _lr(self, name: str, updates: Sequence[int]) -> list[float]:
        """Each seed's learning rate of ``name`` before its update number ``updates[i]``
        (``SACAgent.update``'s)."""
        base, half = self._base_lr[name], self.config.lr_half_life
        return [base if half is None else base * 0.5 ** (u / half) for u in updates]

    def _round(self, on: np.ndarray) -> torch.Tensor:
        """One update of the seeds where ``on``; the others draw nothing and change nothing.
        A round of every seed computes on the batch's own tensors; a round of fewer (a seed's
        episode top-up) on their gathered copies, so that it costs what those seeds cost."""
        cfg, S, B = self.config, self.S, self.config.batch_size
        seeds = np.flatnonzero(on)
        b, idx = self._batch, self._idx
        for i in seeds:  # the agent's order of draws: the minibatch, then eps', then eps
            g = self.gens[i]
            torch.randint(self.agents[i].replay.size, (B,), generator=g, out=idx[i])
            self._eps[0, i].normal_(generator=g)
            self._eps[1, i].normal_(generator=g)
        every = len(seeds) == S
        sel = None if every else torch.as_tensor(seeds)
        rows = ((idx + self._row0) if every else (idx + self._row0)[sel]).view(-1)
        fields = {}
        for k, store in self._store.items():  # into the joint storage, seed-major
            out = b[k][:len(seeds)]
            torch.index_select(store.view(-1, *store.shape[2:]), 0, rows,
                               out=out.view(-1, *out.shape[2:]))
            fields[k] = out
        eps = self._eps if every else self._eps[:, sel]
        net = self._full if every else self._subset(sel)
        lo, hi = self.min_log_alpha, self.max_log_alpha
        if lo is not None or hi is not None:  # the agent clamps its log-alpha before a step
            if every:
                self.alpha.data.clamp_(lo, hi)
            else:
                self.alpha.data[sel] = self.alpha.data[sel].clamp(lo, hi)
            net.alpha.clamp_(lo, hi)
        norm = (None, None) if every else (self.norm_loc[sel], self.norm_scale[sel])
        obs_n = self._normalize(fields["obs"], stats=norm)
        next_n = self._normalize(fields["next_obs"], stats=norm)
        reward = fields["reward"] * cfg.reward_scale if cfg.reward_scale != 1.0 else (
            fields["reward"])
        out = self._step(net, obs_n, fields["action"], reward, next_n, fields["terminated"],
                         eps[0], eps[1])
        updates = [a.updates for a in self.agents]
        row = {int(i): j for j, i in enumerate(seeds)}  # a seed's row of ``net``
        warm = [i for i in seeds if updates[i] >= cfg.actor_warmup]  # critic burn-in first
        for name in ("critic", "actor", "alpha"):
            if name == "alpha" and cfg.fixed_alpha:
                continue
            if cfg.max_grad_norm is not None:
                self._clip(net.grads[name])
            stepping = seeds if name == "critic" else warm
            self.opt[name].update(net.grads[name], self._lr(name, updates), stepping,
                                  [row[int(i)] for i in stepping])
        with torch.no_grad():
            if every:
                self.target.data.lerp_(self.critic.data, cfg.tau)
                if self.ema:
                    self.eval.data.lerp_(self.actor.data, cfg.eval_ema)
            else:
                self.target.data[sel] = torch.lerp(self.target.data[sel], self.critic.data[sel],
                                                   cfg.tau)
                if self.ema:
                    self.eval.data[sel] = torch.lerp(self.eval.data[sel], self.actor.data[sel],
                                                     cfg.eval_ema)
        for i in seeds:
            self.agents[i].updates += 1
            self.agents[i].episode_updates += 1
        if every:
            return out
        full = torch.zeros(S, 5)
        full[sel] = out
        return full

    def _clip(self, grad: torch.Tensor) -> None:
        """torch's clip_grad_norm_ of each seed's gradient of one network (a row each)."""
        n = grad.shape[0]
        norm = grad.reshape(n, -1).norm(dim=1)
        coef = (self.config.max_grad_norm / (norm + 1e-6)).clamp(max=1.0)
        grad.mul_(coef.view((n,) + (1,) * (grad.dim() - 1)))

    # ------------------------------------------------------------------ the batched update
    def _actor(self, x: torch.Tensor, cache: list | None = None, tag: str | None = None,
               idx: torch.Tensor | None = None, net: "_Net | None" = None):
        """(loc, scale, softplus input) of each seed's actor on its rows ``x`` [S', B, in]
        (``net``'s seeds; ``idx``: the seeds of the S' rows among the batch's)."""
        net = net or self._full
        for k, ((w, b), act) in enumerate(zip(net.A, self._actor_layers)):
            if idx is not None:
                w, b = w[idx], b[idx]
            if cache is not None:
                cache.append(x)
            x = (torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2)) if tag is None else
                 torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2), out=_buf(
                     self.ws, (tag, k, x.shape[0]), (x.shape[0], x.shape[1], w.shape[1]))))
            if act is not None:
                x = act[0](x)
                if cache is not None:
                    cache.append(x)
        loc, s = x.chunk(2, -1)
        s = s + self.scale_bias
        return loc, torch.nn.functional.softplus(s) + self.scale_min, s

    def _actor_back(self, net: "_Net", cache: list, g: torch.Tensor) -> None:
        """The actor's gradients (into ``net.grads["actor"]``) from dL/d(output) ``g``
        [S', B, out]."""
        gv = net.gviews["actor"]
        i = len(cache)
        for k in range(len(net.A) - 1, -1, -1):
            w, _ = net.A[k]
            act = self._actor_layers[k]
            if act is not None:
                i -= 1
                g = act[1](g, cache[i])
            i -= 1
            torch.sum(g, 1, out=gv[2 * k + 1])
            torch.bmm(g.transpose(1, 2), cache[i], out=gv[2 * k])
            if k:
                g = torch.bmm(g, w, out=_buf(self.ws, ("ga", k, g.shape[0]),
                                             (g.shape[0], g.shape[1], w.shape[2])))

    def _critics(self, params: list[tuple], x: torch.Tensor, cache: list | None = None,
                 tag: str = "") -> torch.Tensor:
        """Q of both critics of every seed on its input ``x`` [S, B, in] -> [S, 2, B]."""
        S, B = x.shape[0], x.shape[1]
        h = x.transpose(1, 2).unsqueeze(1).expand(S, 2, x.shape[2], B).reshape(2 * S, -1, B)
        for k, ((w, b, norm), (_, act)) in enumerate(zip(params, self._critic_layers)):
            if cache is not None:
                cache.append(h)
            h = torch.baddbmm(b.unsqueeze(2), w, h,
                              out=_buf(self.ws, (tag, k, S), (2 * S, w.shape[1], B)))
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
        return h.view(S, 2, B)

    def _critics_back(self, net: "_Net", cache: list, g: torch.Tensor, *, weights: bool
                      ) -> torch.Tensor | None:
        """From dL/dQ ``g`` [S', 2, B]: the critics' gradients into ``net.grads["critic"]``
        (``weights``) or, without them, the gradient of each seed's input [S', B, in], summed
        over its two critics."""
        S = g.shape[0]
        g = g.reshape(2 * S, 1, -1)
        gv = net.gviews["critic"]
        # the views' order: per layer weight, bias [, norm weight, norm bias]
        slots, k = [], 0
        for eps, _ in self._critic_layers:
            slots.append((k, k + 1, (k + 2, k + 3) if eps is not None else None))
            k += 4 if eps is not None else 2
        i = len(cache)
        for k in range(len(net.C) - 1, -1, -1):
            w, _, norm = net.C[k]
            _, act = self._critic_layers[k]
            if act is not None:
                i -= 1
                g = act[1](g, cache[i])
            if norm is not None:
                y, rstd = cache[i - 2], cache[i - 1]
                i -= 2
                if weights:
                    torch.sum(g, 2, out=gv[slots[k][2][1]])
                    torch.sum(g * y, 2, out=gv[slots[k][2][0]])
                dy = g * norm[0].unsqueeze(2)
                g = rstd * (dy - dy.mean(1, keepdim=True) - y * (dy * y).mean(1, keepdim=True))
            i -= 1
            if weights:
                torch.sum(g, 2, out=gv[slots[k][1]])
                torch.bmm(g, cache[i].transpose(1, 2), out=gv[slots[k][0]])
            if k or not weights:
                g = torch.bmm(w.transpose(1, 2), g,
                              out=_buf(self.ws, ("gc", k, S), (2 * S, w.shape[2], g.shape[2])))
        return None if weights else g.view(S, 2, g.shape[1], g.shape[2]).sum(1).transpose(1, 2)

    def _sample(self, loc, scale, eps):
        pre = torch.addcmul(loc, scale, eps)
        tanh = torch.tanh(pre)
        log_prob = (2.0 * torch.logaddexp(pre, -pre) - scale.log() - 0.5 * eps.square()
                    ).sum(-1) + self.log_prob_const
        return tanh, log_prob

    @torch.no_grad()
    def _step(self, net: "_Net", obs_n, action, reward, next_n, terminated, eps_next, eps_cur
              ) -> torch.Tensor:
        """``FastSAC.step`` of each seed of ``net`` on its own minibatch ([S', B, ...]
        inputs): the gradients go to ``net.grads``; returns (actor, critic, alpha loss, alpha,
        entropy) [S', 5]."""
        S, n = obs_n.shape[0], obs_n.shape[1]
        alpha = net.alpha.reshape(S).exp()
        a_col = alpha.view(S, 1)
        loc, scale, _ = self._actor(next_n, tag="next", net=net)
        t_next, logp_next = self._sample(loc, scale, eps_next)
        q_next = self._critics(net.T, torch.cat(
            [next_n, t_next.clamp(-TANH_MAX, TANH_MAX)], -1), tag="target")
        target = reward + self.gamma * (1.0 - terminated) * (
            torch.minimum(q_next[:, 0], q_next[:, 1]) - a_col * logp_next)
        cache: list = []
        q = self._critics(net.C, torch.cat([obs_n, (action - self.a_mid) / self.a_half], -1),
                          cache, tag="q")
        diff = q - target.unsqueeze(1)
        loss_q = diff.square().sum(1).mean(-1)
        self._critics_back(net, cache, diff * (2.0 / n), weights=True)
        a_cache: list = []
        loc, scale, s = self._actor(obs_n, a_cache, tag="cur", net=net)
        tanh, logp = self._sample(loc, scale, eps_cur)
        p_cache: list = []
        q_pi = self._critics(net.C, torch.cat([obs_n, tanh.clamp(-TANH_MAX, TANH_MAX)], -1),
                             p_cache, tag="pi")
        first = q_pi[:, 0] <= q_pi[:, 1]
        loss_actor = (a_col * logp - torch.where(first, q_pi[:, 0], q_pi[:, 1])).mean(-1)
        g_min = torch.stack([first, ~first], 1).to(q_pi.dtype) * (-1.0 / n)
        d_input = self._critics_back(net, p_cache, g_min, weights=False)
        d_logp = (alpha / n).view(S, 1, 1)
        d_pre = d_input[..., -self.act_dim:] * (1.0 - tanh.square()) + (2.0 * d_logp) * tanh
        d_scale = d_pre * eps_cur - d_logp / scale
        self._actor_back(net, a_cache, torch.cat([d_pre, d_scale * torch.sigmoid(s)], -1))
        logp_err = logp + self.target_entropy
        loss_alpha = (-net.alpha.reshape(S, 1) * logp_err).mean(-1)
        net.grads["alpha"].copy_(-logp_err.mean(-1).view(net.grads["alpha"].shape))
        return torch.stack([loss_actor, loss_q, loss_alpha, alpha, -logp.mean(-1)], 1)
