"""agents/sac/fast.py where the mutation run (docs/mutation.md) found it unchecked: an action
box that is neither symmetric nor the same in every dimension, a lower bound on alpha that
holds, a batch size that changes between updates (each against TorchRL's SACLoss with
autograd), and the networks the fast update refuses."""
from __future__ import annotations

import pytest
import torch
from tensordict.nn import NormalParamExtractor
from torch import nn
from torchrl.data import Bounded, Unbounded

from agents import SACAgent, SACConfig
from agents.sac.fast import FunctionalActor

OBS_DIM = 4
LOW, HIGH = torch.tensor([-2.0, 0.5]), torch.tensor([6.0, 1.5])  # mid (2, 1), half (4, 0.5)


#: training runs on one torch thread (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_thread")


def _agent(**kw) -> SACAgent:
    torch.manual_seed(0)
    cfg = SACConfig(**{"hidden_sizes": (16, 16), "batch_size": 8, "init_random_frames": 4, **kw})
    return SACAgent(cfg, observation_spec=Unbounded(shape=(OBS_DIM,)),
                    action_spec=Bounded(low=LOW, high=HIGH, shape=(2,)))


def _batch(n: int, seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(n, OBS_DIM, generator=g) * 3,
            "action": LOW + torch.rand(n, 2, generator=g) * (HIGH - LOW),
            "reward": torch.randn(n, generator=g),
            "next_obs": torch.randn(n, OBS_DIM, generator=g) * 3,
            "terminated": (torch.rand(n, generator=g) < 0.3).float()}


def _params(agent: SACAgent) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in agent.loss.parameters()]
                     + [b.flatten() for b in agent.loss.buffers()])


@pytest.mark.parametrize("kw, sizes", [
    (dict(), (16, 16, 16)),
    # alpha starts below its floor: both clamp log-alpha before every update
    (dict(alpha_init=0.02, min_alpha=0.05, gamma=0.9, target_entropy=-0.5), (16, 16)),
    (dict(critic_layer_norm=True, activation="tanh"), (16, 8, 16)),  # buffers re-made, reused
    (dict(hidden_sizes=(8, 8, 8)), (16, 16)),  # two hidden layers of one shape: one buffer each
])
@pytest.mark.filterwarnings("error")  # e.g. torch's "an output ... was resized"
def test_fast_update_matches_torchrl_on_an_asymmetric_box(kw, sizes):
    out, params = {}, {}
    for impl in ("torchrl", "fast"):
        agent = _agent(implementation=impl, **kw)
        torch.manual_seed(5)
        out[impl] = torch.stack([agent.update_on(_batch(n, seed)) for seed, n in enumerate(sizes)])
        params[impl] = _params(agent)
    torch.testing.assert_close(out["fast"], out["torchrl"], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(params["fast"], params["torchrl"], rtol=1e-5, atol=1e-6)
    if "min_alpha" in kw:  # the floor held: alpha at 0.05, not at its start of 0.02
        assert out["fast"][0, 3].item() == pytest.approx(0.05, rel=1e-5)


def _actor(*mods: nn.Module, mapping: str = "biased_softplus_1.0") -> nn.Sequential:
    return nn.Sequential(nn.Sequential(nn.Linear(3, 4), *mods, nn.Linear(4, 2)),
                         NormalParamExtractor(scale_mapping=mapping, scale_lb=1e-4))


def test_the_fast_update_refuses_what_it_has_no_gradient_for():
    FunctionalActor(_actor(nn.ELU()))  # alpha = 1: accepted
    for mod in (nn.Sigmoid(), nn.ELU(alpha=0.5)):
        with pytest.raises(TypeError, match=rf"no gradient for {type(mod).__name__}\(.*\); use "
                                            "implementation='torchrl' or one of relu, tanh, elu"):
            FunctionalActor(_actor(mod))
    FunctionalActor(_actor(nn.ReLU(), mapping="biased_softplus_1.0_0.0001"))  # min_val = scale_lb
    with pytest.raises(TypeError, match=r"scale's lower clamp is inactive \(min_val 1e-05 >= "
                                        r"scale_lb 0.0001\)"):
        FunctionalActor(_actor(nn.ReLU(), mapping="biased_softplus_1.0_0.00001"))
