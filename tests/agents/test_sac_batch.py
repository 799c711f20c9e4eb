"""SeedBatch: S agents' updates as one batched update, against each agent updated alone."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.data import Bounded, Unbounded

from agents import SACAgent, SACConfig
from agents.sac.batch import SeedBatch

OBS_DIM, SEEDS, STEPS = 3, (0, 1, 2), 40
#: each seed's episode ends (the top-up to min_updates_per_episode differs by seed)
ENDS = {0: (19, 39), 1: (9, 39), 2: (39,)}


#: training runs on one torch thread (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_thread")


def _agent(cfg: SACConfig, seed: int) -> SACAgent:
    torch.manual_seed(seed)
    return SACAgent(cfg, observation_spec=Unbounded(shape=(OBS_DIM,)),
                    action_spec=Bounded(low=torch.full((1,), -15.0), high=torch.full((1,), 15.0),
                                        shape=(1,)))


def _observations(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(100 + seed)
    return torch.randn(STEPS + 1, OBS_DIM, generator=g) * torch.tensor([0.5, 2.0, 8.0])


def _compare(a, b, path="") -> list[str]:
    """Where two state dicts differ (floats beyond 1e-5 of their scale, anything else at
    all)."""
    if isinstance(a, dict):
        return [d for k in a for d in _compare(a[k], b[k], f"{path}/{k}")] + (
            [f"{path}: keys {sorted(map(str, a))} vs {sorted(map(str, b))}"] if set(a) != set(b)
            else [])
    if isinstance(a, (list, tuple)):
        return [d for k, (u, v) in enumerate(zip(a, b)) for d in _compare(u, v, f"{path}[{k}]")]
    if torch.is_tensor(a):
        if a.dtype.is_floating_point:
            err = (a - b).abs().max().item() if a.numel() else 0.0
            scale = max(1.0, a.abs().max().item() if a.numel() else 0.0)
            return [f"{path}: {err:.2e}"] if err > 1e-5 * scale else []
        return [] if torch.equal(a, b) else [f"{path}: differs"]
    return [] if a == b else [f"{path}: {a!r} vs {b!r}"]


@pytest.mark.parametrize("kw", [
    {},
    {"actor_warmup": 15, "max_grad_norm": 0.5, "lr_half_life": 20},
    {"eval_ema": None, "fixed_alpha": True, "activation": "tanh", "critic_layer_norm": False},
    {"activation": "elu", "min_alpha": 0.05, "utd_ratio": 0.5, "normalize_observations": False},
], ids=["defaults", "warmup-clip-decay", "no-ema-fixed-alpha-tanh", "elu-clamp-utd"])
def test_a_seed_in_a_batch_makes_the_updates_it_makes_alone(kw):
    """Three seeds with different episode ends (so different numbers of updates at a step):
    after 40 steps each batched agent's whole state (networks, targets, evaluation average,
    optimizer moments and step counts, counters) is the agent's trained alone on the same
    transitions from the global generator, to float rounding."""
    cfg = SACConfig(**{"hidden_sizes": (16, 16), "batch_size": 8, "init_random_frames": 4,
                       "utd_ratio": 1.0, "min_updates_per_episode": 10, **kw})
    alone = []
    for s in SEEDS:
        a, obs = _agent(cfg, s), _observations(s)
        for t in range(STEPS):
            a.observe(obs[t].numpy(), a.explore(obs[t].numpy()), -float(obs[t, 0] ** 2),
                      obs[t + 1].numpy(), False, t in ENDS[s])
        alone.append(a)
    agents, gens = [], []
    for s in SEEDS:
        agents.append(_agent(cfg, s))
        gens.append(torch.Generator())
        gens[-1].set_state(torch.get_rng_state())
    batch = SeedBatch(agents, gens)
    obs = [_observations(s) for s in SEEDS]
    rows = list(range(len(SEEDS)))
    for t in range(STEPS):
        o = np.stack([x[t].numpy() for x in obs])
        batch.observe(rows, o, batch.explore(o, rows), [-float(x[t, 0] ** 2) for x in obs],
                      np.stack([x[t + 1].numpy() for x in obs]), [False] * 3,
                      [t in ENDS[s] for s in SEEDS])
    updates = set()
    for i, s in enumerate(SEEDS):
        batch.sync(i)
        updates.add(agents[i].updates)
        assert agents[i].updates == alone[i].updates > 0
        assert _compare(alone[i].state_dict(), agents[i].state_dict()) == []
        # the generator is where the agent alone left the global one: the same draws next
        assert torch.equal(gens[i].get_state(), _global_after(alone, i, cfg))
    assert len(updates) > 1  # the seeds did not all make the same number of updates


def _global_after(alone, i, cfg):
    """The global generator's state after seed i's run alone, replayed."""
    a, obs = _agent(cfg, SEEDS[i]), _observations(SEEDS[i])
    for t in range(STEPS):
        a.observe(obs[t].numpy(), a.explore(obs[t].numpy()), -float(obs[t, 0] ** 2),
                  obs[t + 1].numpy(), False, t in ENDS[SEEDS[i]])
    return torch.get_rng_state()


def test_a_loaded_agent_continues_in_a_batch_as_it_would_alone():
    """``load`` reads an agent's state (after its load_state_dict) into the batch: a seed
    checkpointed alone and continued in a batch makes the updates it makes alone."""
    cfg = SACConfig(hidden_sizes=(16, 16), batch_size=8, init_random_frames=4)
    obs = _observations(0)
    a = _agent(cfg, 0)
    for t in range(20):
        a.observe(obs[t].numpy(), a.explore(obs[t].numpy()), -1.0, obs[t + 1].numpy(), False,
                  False)
    state, rng = a.state_dict(), torch.get_rng_state()
    for t in range(20, STEPS):
        a.observe(obs[t].numpy(), a.explore(obs[t].numpy()), -1.0, obs[t + 1].numpy(), False,
                  False)
    b = _agent(cfg, 5)  # another initialization, overwritten by the load
    b.load_state_dict(state)
    g = torch.Generator()
    g.set_state(rng)
    batch = SeedBatch([b], [g])
    for t in range(20, STEPS):
        o = obs[t].numpy()[None]
        batch.observe([0], o, batch.explore(o, [0]), [-1.0], obs[t + 1].numpy()[None], [False],
                      [False])
    batch.sync(0)
    assert b.updates == a.updates
    assert _compare(a.state_dict(), b.state_dict()) == []


def test_a_batch_refuses_agents_of_different_configurations():
    a = _agent(SACConfig(hidden_sizes=(16, 16)), 0)
    b = _agent(SACConfig(hidden_sizes=(8, 8)), 1)
    with pytest.raises(ValueError, match="one configuration"):
        SeedBatch([a, b], [torch.Generator(), torch.Generator()])
    with pytest.raises(ValueError, match="one generator per agent"):
        SeedBatch([a], [])
    c = _agent(SACConfig(hidden_sizes=(16, 16), implementation="torchrl"), 0)
    with pytest.raises(ValueError, match="fast update"):
        SeedBatch([c], [torch.Generator()])
