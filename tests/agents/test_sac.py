"""SACAgent and the baselines, on synthetic transitions (no environment needed)."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.stats import kurtosis
from torchrl.data import Bounded, Unbounded

from agents import BASELINES, CheckpointMismatch, SACAgent, SACConfig, make_baseline

OBS_DIM, ACT_LOW, ACT_HIGH = 3, -15.0, 15.0


#: training runs on one torch thread (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("one_thread")


def _specs():
    return (Unbounded(shape=(OBS_DIM,)),
            Bounded(low=torch.full((1,), ACT_LOW), high=torch.full((1,), ACT_HIGH), shape=(1,)))


def _agent(**kw) -> SACAgent:
    torch.manual_seed(0)
    obs_spec, act_spec = _specs()
    cfg = SACConfig(**{"hidden_sizes": (16, 16), "batch_size": 8, "init_random_frames": 4, **kw})
    return SACAgent(cfg, observation_spec=obs_spec, action_spec=act_spec)


def _transitions(n: int, *, done_last: bool = False, seed: int = 0) -> dict[str, torch.Tensor]:
    """``n`` synthetic transitions, as keywords of ``SACAgent.observe``."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, OBS_DIM, generator=g) * torch.tensor([0.5, 2.0, 8.0])
    done = torch.zeros(n, dtype=torch.bool)
    if done_last:
        done[-1] = True
    return {"obs": obs, "action": torch.rand(n, 1, generator=g) * 30 - 15,
            "reward": -obs[:, 0] ** 2, "next_obs": obs + 0.1, "terminated": done.clone(),
            "done": done}


def test_config_rejects_bad_values_and_names_them():
    with pytest.raises(ValueError, match="gamma"):
        SACConfig(gamma=1.5)
    with pytest.raises(ValueError, match="hidden_sizes"):
        SACConfig(hidden_sizes=())
    with pytest.raises(ValueError, match="batch_size"):
        SACConfig(batch_size=10, buffer_size=5)
    with pytest.raises(ValueError, match="unknown SACConfig fields"):
        SACConfig.from_dict({"hidden": [8]})
    cfg = SACConfig(hidden_sizes=(64, 64))
    assert SACConfig.from_dict(cfg.to_dict()) == cfg


def test_deterministic_action_matches_torchrl_and_respects_the_bounds():
    agent = _agent()
    obs = np.random.default_rng(0).normal(size=(50, OBS_DIM)).astype(np.float32) * 20
    a = agent.act(obs)
    assert a.shape == (50, 1)
    assert np.array_equal(a, agent.act_tensordict(obs))  # the fast path against TorchRL's actor
    assert (a >= ACT_LOW).all() and (a <= ACT_HIGH).all()
    assert agent.act(obs[0]).shape == (1,)


def test_update_to_data_ratio_and_episode_top_up():
    agent = _agent(utd_ratio=0.5, min_updates_per_episode=10)
    assert agent.observe(**_transitions(3)) == {}          # before learning_starts (4 frames)
    assert agent.updates == 0
    losses = agent.observe(**_transitions(5))              # frames 4..8: 5 frames * 0.5 -> 2
    assert agent.updates == 2 and set(losses) >= {"loss_actor", "loss_qvalue", "alpha"}
    agent.observe(**_transitions(2, done_last=True))       # episode end: topped up to 10 in total
    assert agent.updates == 10
    agent.observe(**_transitions(4))                       # new episode: ratio only
    assert agent.updates == 10 + (5 - 3)                 # 14 frames: 5 owed, 3 of them done
    assert agent.normalizer.module.fitted  # observation statistics frozen at the first update


def test_updates_change_the_policy_and_its_average_follows():
    agent = _agent(eval_ema=0.1)
    obs = np.random.default_rng(1).normal(size=(20, OBS_DIM)).astype(np.float32)
    before = agent.act(obs).copy()
    agent.observe(**_transitions(64))
    agent.update(30)
    online, averaged = agent.act_online(obs), agent.act(obs)
    assert np.array_equal(online, agent.act_tensordict(obs))
    assert not np.array_equal(before, online) and not np.array_equal(online, averaged)
    # the average lies between where the actor started and where it is now (roughly)
    assert np.abs(averaged - online).mean() < np.abs(before - online).mean()
    plain = _agent(eval_ema=None)  # without an average, act follows the trained actor
    plain.observe(**_transitions(64))
    plain.update(30)
    assert np.array_equal(plain.act(obs), plain.act_tensordict(obs))
    assert not np.array_equal(plain.act(obs), before)


def test_state_dict_round_trip_continues_bit_for_bit():
    a = _agent(utd_ratio=1.0)
    a.observe(**_transitions(20))
    state = a.state_dict()
    rng = torch.get_rng_state()
    a.observe(**_transitions(10, seed=1))
    after_a = a.act(np.ones((4, OBS_DIM), np.float32))

    b = _agent(utd_ratio=1.0)
    torch.manual_seed(123)  # b's own init is overwritten by the load
    b.load_state_dict(state)
    assert len(b.replay) == 20 and b.updates == a.updates - 10
    torch.set_rng_state(rng)
    b.observe(**_transitions(10, seed=1))
    assert np.array_equal(after_a, b.act(np.ones((4, OBS_DIM), np.float32)))


def test_loading_a_differently_built_agent_says_what_differs():
    state = _agent().state_dict()
    other = _agent(hidden_sizes=(32, 32))
    with pytest.raises(CheckpointMismatch, match="hidden_sizes"):
        other.load_state_dict(state)


def test_baselines_read_their_action_from_info():
    info = {"next_u_lhs": np.array([1.5], np.float32), "next_u_oracle": np.array([2.0], np.float32)}
    assert make_baseline("lhs").act(np.zeros(3), info)[0] == 1.5
    assert make_baseline("oracle").act(np.zeros(3), info)[0] == 2.0
    assert set(BASELINES) == {"lhs", "oracle"}
    with pytest.raises(KeyError, match="next_u_oracle"):
        make_baseline("oracle").act(np.zeros(3), {})
    with pytest.raises(ValueError, match="known baselines"):
        make_baseline("pid")


def test_learning_rate_half_life_is_a_function_of_the_update_count():
    agent = _agent(lr_half_life=10, actor_lr=1e-3, critic_lr=2e-3)
    agent.observe(**_transitions(8))
    agent.update(20 - agent.updates)
    agent.update(1)  # the rate used by update number 20 is lr0 * 0.5 ** (20 / 10)
    lr = {g["name"]: g["lr"] for g in agent.optimizer.param_groups}
    assert lr["actor"] == pytest.approx(1e-3 / 4) and lr["critic"] == pytest.approx(2e-3 / 4)


def test_zero_initial_action_starts_the_residual_at_the_lhs_law():
    """residual (u = B^+ Pi_c + du) starts from du = 0 on any observation; without the zero
    output layer the first deterministic action is not zero."""
    import gymnasium as gym  # noqa: PLC0415
    from torchrl.envs import GymWrapper  # noqa: PLC0415

    import envs  # noqa: F401, PLC0415

    env = GymWrapper(gym.make("dacph/CartPole-v1", method="residual"))
    spec_o, spec_a = env.observation_spec["observation"], env.action_spec
    cfg = SACConfig(hidden_sizes=(16, 16), batch_size=16)
    obs = np.random.default_rng(0).normal(size=(32, spec_o.shape[-1])) * 5
    zero = SACAgent(cfg, observation_spec=spec_o, action_spec=spec_a, zero_initial_action=True)
    assert np.abs(zero.act(obs)).max() < 1e-6
    plain = SACAgent(cfg, observation_spec=spec_o, action_spec=spec_a)
    assert np.abs(plain.act(obs)).max() > 1e-3
    # the zero start must not freeze the output layer: updates move the action off zero
    g = torch.Generator().manual_seed(0)
    n, d = 64, spec_o.shape[-1]
    o = torch.randn(n, d, generator=g) * 5
    a = (torch.rand(n, spec_a.shape[-1], generator=g) * 2 - 1) * float(spec_a.high.max())
    zero.observe(obs=o, action=a, reward=-a[:, 0] ** 2 / 100 + o[:, 0], next_obs=o + 0.1,
                 terminated=torch.zeros(n, dtype=torch.bool), done=torch.zeros(n, dtype=torch.bool))
    zero.update(20)
    assert np.abs(zero.act(obs)).max() > 1e-4


def _fixed_batch(n: int = 16, seed: int = 1) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(n, OBS_DIM, generator=g) * 3,
            "action": torch.rand(n, 1, generator=g) * 30 - 15,
            "reward": torch.randn(n, generator=g),
            "next_obs": torch.randn(n, OBS_DIM, generator=g) * 3,
            "terminated": (torch.rand(n, generator=g) < 0.3).float()}


def _params(agent: SACAgent) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in agent.loss.parameters()]
                     + [b.flatten() for b in agent.loss.buffers()])


@pytest.mark.parametrize("kw", [dict(critic_layer_norm=True), dict(critic_layer_norm=False),
                                dict(activation="tanh", fixed_alpha=True),
                                dict(activation="elu", hidden_sizes=(16, 8, 8))])
def test_fast_update_matches_torchrl_sacloss(kw):
    """The hand-written gradients of the fast path against TorchRL's SACLoss with autograd:
    same losses, same parameters (actor, both critics, targets, log-alpha) after 3 updates on
    a fixed batch, from the same initial weights and noise."""
    batch = _fixed_batch()
    out, params = {}, {}
    for impl in ("torchrl", "fast"):
        agent = _agent(implementation=impl, batch_size=16, **kw)
        before = _params(agent)
        torch.manual_seed(5)
        out[impl] = torch.stack([agent.update_on(batch) for _ in range(3)])
        params[impl] = _params(agent)
        assert (params[impl] - before).abs().max() > 1e-4  # the updates moved the weights
    torch.testing.assert_close(out["fast"], out["torchrl"], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(params["fast"], params["torchrl"], rtol=1e-5, atol=1e-6)


def test_compiled_update_matches_eager():
    batch = _fixed_batch()
    out, params = {}, {}
    for compiled in (False, True):
        agent = _agent(compile=compiled, batch_size=16)
        torch.manual_seed(5)
        out[compiled] = torch.stack([agent.update_on(batch) for _ in range(2)])
        params[compiled] = _params(agent)
    torch.testing.assert_close(out[True], out[False], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(params[True], params[False], rtol=1e-5, atol=1e-6)


def test_config_refuses_compile_without_the_fast_path():
    with pytest.raises(ValueError, match="compile applies to implementation='fast'"):
        SACConfig(implementation="torchrl", compile=True)
    with pytest.raises(ValueError, match="implementation must be"):
        SACConfig(implementation="jax")


def test_replay_wraps_around_and_samples_only_stored_rows():
    from agents.sac.replay import Replay  # noqa: PLC0415

    rb = Replay(5, obs_dim=2, act_dim=1)
    rows = lambda lo, hi: {  # noqa: E731 - transition i has obs (i, -i), reward i
        "obs": torch.tensor([[i, -i] for i in range(lo, hi)], dtype=torch.float32),
        "action": torch.zeros(hi - lo, 1), "reward": torch.arange(lo, hi, dtype=torch.float32),
        "next_obs": torch.zeros(hi - lo, 2), "terminated": torch.zeros(hi - lo)}
    rb.extend(**rows(0, 3))
    assert len(rb) == 3 and set(rb.sample(200)["reward"].tolist()) == {0.0, 1.0, 2.0}
    rb.extend(**rows(3, 7))  # 7 transitions in 5 rows: 0 and 1 are overwritten
    assert len(rb) == 5 and sorted(rb.observations()[:, 0].tolist()) == [2, 3, 4, 5, 6]
    s = rb.sample(500)
    assert set(s["reward"].tolist()) == {2.0, 3.0, 4.0, 5.0, 6.0}
    assert torch.equal(s["obs"][:, 0], s["reward"]) and torch.equal(s["obs"][:, 1], -s["reward"])
    copy = Replay(5, obs_dim=2, act_dim=1)
    copy.load_state_dict(rb.state_dict())
    torch.manual_seed(3)
    a = rb.sample(8)
    torch.manual_seed(3)
    assert all(torch.equal(a[k], v) for k, v in copy.sample(8).items())
    with pytest.raises(ValueError, match="exactly the fields"):
        rb.extend(obs=torch.zeros(1, 2))


def test_explore_is_uniform_first_then_samples_the_actor_within_bounds():
    agent = _agent(init_random_frames=4)
    obs = np.zeros((2000, OBS_DIM), np.float32)
    random = agent.explore(obs)
    assert random.shape == (2000, 1) and (np.abs(random) <= ACT_HIGH).all()
    assert abs(random.std() - 30 / np.sqrt(12)) < 0.5  # uniform on [-15, 15]
    agent.observe(**_transitions(4))
    sampled = agent.explore(obs)
    assert (np.abs(sampled) <= ACT_HIGH).all()
    mean = agent.act_online(obs[:1])[0, 0]
    # the actor's squashed Gaussian: its median is the deterministic action, and the sample
    # before the squashing, atanh(a / 15), is normal (excess kurtosis 0 +- 0.11 at 2000
    # samples). A uniform fallback's would be logistic (atanh of U(-1, 1)): excess kurtosis 1.2
    pre = np.arctanh(np.clip(sampled[:, 0].astype(float) / ACT_HIGH, -1 + 1e-7, 1 - 1e-7))
    assert abs(kurtosis(pre)) < 0.5, kurtosis(pre)
    assert abs(np.median(sampled) - mean) < 1.5
    # and the samples follow the actor from one observation to the next (a uniform fallback's
    # correlation with the deterministic action is 0 +- 0.02 here)
    varied = (np.random.default_rng(0).normal(size=(2000, OBS_DIM)) * [3, 12, 48]).astype(np.float32)
    follow = np.corrcoef(agent.explore(varied)[:, 0], agent.act_online(varied)[:, 0])[0, 1]
    assert follow > 0.25, follow


@pytest.mark.parametrize("units, same", [("normalized", True), ("physical", False)])
def test_entropy_target_in_normalized_units_does_not_depend_on_the_input_unit(units, same):
    """The same policy with the input in N.m (range +-15) or in units of 15 N.m (range +-1):
    with the entropy target in normalized units the alpha tuning sees the same entropy gap
    (the same alpha loss), whatever the unit; in physical units the gap moves by log 15."""
    batch = _fixed_batch()
    unit = dict(batch, action=batch["action"] / 15.0)
    losses = []
    for b, half in ((batch, 15.0), (unit, 1.0)):
        torch.manual_seed(0)
        spec = Bounded(low=torch.full((1,), -half), high=torch.full((1,), half), shape=(1,))
        agent = SACAgent(SACConfig(hidden_sizes=(16, 16), batch_size=16, entropy_units=units),
                         observation_spec=Unbounded(shape=(OBS_DIM,)), action_spec=spec)
        torch.manual_seed(5)
        losses.append(float(agent.update_on(b)[2]))  # the first update's alpha loss
    gap = abs(losses[0] - losses[1])
    assert (gap < 1e-5) == same, losses
    if not same:  # -log(alpha) * log(15): the shift of the physical entropy
        assert gap == pytest.approx(-np.log(0.1) * np.log(15.0), rel=1e-4)


@pytest.mark.parametrize("implementation", ["fast", "torchrl"])
def test_actor_warmup_trains_the_critics_alone_first(implementation):
    agent = _agent(actor_warmup=5, implementation=implementation, utd_ratio=0.0)

    def params(td):  # the parameters only (the actor's also holds the normalizer's buffers)
        return [p.detach().clone() for p in td.values(True, True) if p.requires_grad]

    actor0, critic0 = params(agent.loss.actor_network_params), params(agent.loss.qvalue_network_params)
    alpha0 = float(agent.loss.log_alpha.detach())
    agent.observe(**_transitions(64))
    agent.update(5)
    # five critic-only steps: the actor and alpha are where they started, the critics moved
    assert all(torch.equal(a, b) for a, b in zip(actor0, params(agent.loss.actor_network_params)))
    assert float(agent.loss.log_alpha.detach()) == alpha0
    assert not all(torch.equal(a, b) for a, b in
                   zip(critic0, params(agent.loss.qvalue_network_params)))
    agent.update(1)  # the sixth update trains the actor and alpha too
    assert not all(torch.equal(a, b) for a, b in
                   zip(actor0, params(agent.loss.actor_network_params)))
    assert float(agent.loss.log_alpha.detach()) != alpha0
    with pytest.raises(ValueError, match="actor_warmup"):
        SACConfig(actor_warmup=-1)


def test_subnormals_are_flushed_during_updates_only_and_change_nothing_else():
    subnormal = torch.tensor([1e-39])
    assert (subnormal * 1.0).item() != 0.0  # this thread keeps subnormals
    agents = {flag: _agent(flush_denormal=flag) for flag in (True, False)}
    for flag, agent in agents.items():
        torch.manual_seed(3)
        for i in range(len(_transitions(40)["obs"])):
            agent.observe(**{k: v[i] for k, v in _transitions(40).items()})
        seen, inner = [], agent.update_on

        def watched(batch, inner=inner):  # what a subnormal becomes inside each update
            seen.append((subnormal * 1.0).item())
            return inner(batch)

        agent.update_on = watched
        agent.update(25)
        assert len(seen) == 25 and all((v == 0.0) == flag for v in seen)  # flushed iff on
        # off again after the update: environment steps never run with flush-to-zero
        assert (subnormal * 1.0).item() != 0.0
    a, b = (_params(agents[f]) for f in (True, False))
    assert torch.allclose(a, b, rtol=1e-5, atol=1e-7) and not torch.equal(a, _params(_agent()))
