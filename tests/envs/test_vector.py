"""The vector env is N single envs, step for step: same observations, rewards, ends and info."""
import gymnasium as gym
import numpy as np
import pytest

import envs
from envs.vector import DACVectorEnv

N = 3
CONFIGS = [
    ("dacph/Pendulum-v1", dict(episode_seconds=1.0)),  # random torques: falls and time limits
    ("dacph/Pendulum-v1", dict(method="residual", integrator=True, reward="both", episode_seconds=0.6)),
    ("dacph/Arm2-v1", dict(method="e2e", task="track", fall="terminate", episode_seconds=0.3,
                           randomize={"viscous": (0.0, 0.3), "coulomb": (0.0, 0.2),
                                      "actuator_lag": (0.0, 0.02), "gear_error": (-0.1, 0.1)})),
    ("dacph/CartPole-v1", dict(reward="both", episode_seconds=0.4)),
    ("dacph/CartPole-v1", dict(reward="tolerance", friction={"coulomb": [0.5, 0.0]},
                               episode_seconds=0.4)),
    ("dacph/CartPole-v1", dict(method="residual", integrator=True, reward="tolerance_effort",
                               friction={"bias": [0.5, 0.0]}, episode_seconds=0.4)),
    ("dacph/Arm2-v1", dict(reward="tolerance", fall="terminate", fall_limit=0.9,
                           episode_seconds=0.3)),
    ("dacph/ArmN-v1", dict(n_links=3, lhs="momentum", friction={"bias": 0.05}, episode_seconds=0.2)),
    # the evaluation disturbances: each row draws from its own generator in the single env's
    # order, across resets that continue the stream (NEXT_STEP autoreset) too
    ("dacph/Pendulum-v1", dict(method="residual", integrator=True, obs_noise=(0.02, 0.2),
                               torque_noise=0.3, episode_seconds=0.6)),
    ("dacph/CartPole-v1", dict(delay=2, impulse=(3.0, 0.06), torque_noise=0.5,
                               obs_noise=0.01, episode_seconds=0.4)),
    ("dacph/Arm2-v1", dict(method="e2e", task="track", fall="terminate", obs_noise=(0.01, 0.1),
                           delay=1, impulse=(2.0, 0.05), episode_seconds=0.3)),
    ("dacph/CartPole-v1", dict(method="residual", integrator=True, delay=1, obs_noise=0.005,
                               episode_seconds=0.4)),
    # the controller-side features: per-row observers, excitation signals, R^PE windows, shield
    # QPs, adaptive models and scheduled designs, each row on its own
    ("dacph/Pendulum-v1", dict(observe="q", obs_noise=(0.01, 0.0), episode_seconds=0.6)),
    ("dacph/Arm2-v1", dict(observe="q", observer_pole=0.3, episode_seconds=0.2)),
    ("dacph/Pendulum-v1", dict(excitation={"amplitude": 1.5, "band": [0.1, 2.0]}, pe_weight=0.01,
                               episode_seconds=0.6)),
    ("dacph/Pendulum-v1", dict(excitation={"amplitude": 1.0, "kind": "prbs", "band": [0.2, 2.0]},
                               episode_seconds=0.6)),
    ("dacph/Pendulum-v1", dict(shield="cbf", episode_seconds=0.6)),
    ("dacph/Arm2-v1", dict(shield="cbf", shield_limit=0.6, episode_seconds=0.2)),
    ("dacph/Pendulum-v1", dict(mass_scale=1.5, adaptive=True, episode_seconds=0.6)),
    ("dacph/Arm2-v1", dict(lhs="computed_torque", mass_scale=[1.3, 0.8], adaptive=True,
                           episode_seconds=0.2)),
    ("dacph/Pendulum-v1", dict(gain_schedule=[[-0.5, -1.5], [-2.0, -5.0]], episode_seconds=0.6)),
    ("dacph/Pendulum-v1", dict(method="residual", mass_scale=1.2, adaptive=True, shield="cbf",
                               gain_schedule=[[-0.5, -1.5], [-2.0, -5.0]], observe="q",
                               excitation=1.0, pe_weight=0.01, delay=1, torque_noise=0.2,
                               randomize={"coulomb": (0.0, 0.3)}, episode_seconds=0.5)),
    # the swing-up (each row pumping or balancing on its own) and the energy ledger
    ("dacph/PendulumSwingup-v1", dict(energy=True, friction={"coulomb": 0.3}, impulse=(2.0, 0.2),
                                      episode_seconds=0.6)),
    ("dacph/CartPoleSwingup-v1", dict(method="residual", energy=True, certificate=True,
                                      episode_seconds=0.4)),
    ("dacph/Pendulum-v1", dict(certificate=True, gain_schedule=[[-0.5, -1.5], [-2.0, -5.0]],
                               episode_seconds=0.6)),
    # the LHS design drawn per episode, each row its own, with friction drawn before it
    ("dacph/Pendulum-v1", dict(method="residual", certificate=True, episode_seconds=0.6,
                               randomize={"coulomb": (0.0, 0.3), "gain_speed": (0.4, 2.5),
                                          "integrator": 0.5})),
    ("dacph/CartPole-v1", dict(randomize={"gain_speed": (0.5, 2.0), "integrator": 0.5},
                               episode_seconds=0.4)),
]
COMPARED = ("x", "x_d", "e_q", "pi", "u", "H", "constraint_violation", "diverged", "time",
            "next_pi_c", "next_u_lhs", "next_u_oracle", "pi_c", "u_oracle", "unattainable_e_pi",
            "cost", "p_error", "q_error", "theta_hat", "gain_design", "excitation",
            "shield_intervened", "shield_infeasible", "shield_violation", "swingup_mode",
            "dmc_reward", "lyapunov", "lyapunov_change")


def _close(a, b, what):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-9, atol=1e-9,
                               err_msg=what)


def _run_pair(env_id, kwargs, steps, seed=5, options=None, action_noise=1.0):
    vec = gym.make_vec(env_id, num_envs=N, **kwargs)
    singles = [gym.make(env_id, **kwargs).unwrapped for _ in range(N)]
    obs_v, info_v = vec.reset(seed=seed, options=options)
    outs = [s.reset(seed=seed + i, options=None if options is None else
                    {k: np.asarray(v)[i] for k, v in options.items()}) for i, s in enumerate(singles)]
    done = [False] * N
    rng = np.random.default_rng(seed)
    for i, (o, inf) in enumerate(outs):
        _close(obs_v[i], o, "reset obs")
        for k in COMPARED:
            if k in inf:
                _close(info_v[k][i], inf[k], f"reset info {k}")
    ends = 0
    for t in range(steps):
        low, high = vec.single_action_space.low, vec.single_action_space.high
        base = info_v["next_u_lhs"]
        if base.shape != vec.action_space.shape:  # a gain schedule's pick: drawn by the noise
            base = np.hstack([base, np.zeros((N, vec.action_space.shape[1] - base.shape[1]))])
        actions = np.clip(base + action_noise * rng.normal(size=vec.action_space.shape)
                          * (high - low) / 4, low, high).astype(np.float32)
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(actions)
        for i, env in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: this step is the reset
                o, inf = env.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, inf = env.step(actions[i])
            done[i] = te or tr
            ends += done[i]
            where = f"{env_id} step {t} env {i}"
            _close(obs_v[i], o, f"obs at {where}")
            assert rew_v[i] == pytest.approx(r, rel=1e-9, abs=1e-9), where
            assert (term_v[i], trunc_v[i]) == (te, tr), where
            for k in COMPARED:
                if k in inf:
                    _close(info_v[k][i], inf[k], f"info {k} at {where}")
            for group in ("energy", "lhs_design"):
                for k, v in inf.get(group, {}).items():
                    _close(info_v[group][k][i], v, f"info {group} {k} at {where}")
            if inf["reward_terms"]:  # a step, not an autoreset: batched terms against the single env's
                for k, v in info_v["reward_terms"].items():
                    assert v[i] == pytest.approx(inf["reward_terms"].get(k, 0.0), rel=1e-9, abs=1e-9), (where, k)
                assert set(inf["reward_terms"]) <= set(info_v["reward_terms"]), where
    return ends


@pytest.mark.parametrize("env_id,kwargs", CONFIGS, ids=[f"{c[0]}-{i}" for i, c in enumerate(CONFIGS)])
def test_vector_matches_single_envs(env_id, kwargs):
    ends = _run_pair(env_id, kwargs, steps=45)
    assert ends >= N, "the run must cover episode ends and autoresets"


def test_vector_diverged_row_ends_flagged_like_the_single_env():
    options = {"qpos": np.zeros((N, 1)), "qvel": np.array([[0.0], [5e3], [0.0]])}  # row 1 too fast
    vec = gym.make_vec("dacph/Pendulum-v1", num_envs=N)
    _, info = vec.reset(seed=0, options=options)
    _, reward, term, _, info = vec.step(info["next_u_lhs"])
    assert term.tolist() == [False, True, False] and info["diverged"].tolist() == [False, True, False]
    task = envs.DACEnv("pendulum").task  # the fall charge written out: the state cost at the fall limit
    q_fall = np.where(task.q_d > 0, -1.0, 1.0) * task.fall_limit
    f = float(np.sum(np.maximum(np.abs(q_fall) - task.soft_limit, 0.0) ** 2))
    charge = task.w.q * float((q_fall - task.q_d) @ (q_fall - task.q_d)) + task.w.constraint * f
    steps = vec.unwrapped.max_steps  # the diverged step and every step after it
    assert reward[1] == pytest.approx(-charge * steps, rel=1e-9) and charge > 0
    _run_pair("dacph/Pendulum-v1", {}, steps=3, seed=0, options=options)
    arm = {"qpos": np.zeros((N, 2)), "qvel": np.array([[0.0, 0.0], [0.0, 0.0], [4e3, 0.0]])}
    _run_pair("dacph/Arm2-v1", {"task": "track", "method": "e2e"}, steps=3, seed=0, options=arm)


def test_make_vec_uses_the_batched_env_and_checks_its_input():
    vec = gym.make_vec("dacph/Arm2-v1", num_envs=2)
    assert isinstance(vec.unwrapped, DACVectorEnv) and vec.observation_space.shape == (2, 10)
    with pytest.raises(gym.error.ResetNeeded):
        vec.step(np.zeros((2, 2), np.float32))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"sub-environments \[1\]"):
        vec.step(np.array([[0.0, 0.0], [np.nan, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros(3))
    with pytest.raises(ValueError, match="num_envs"):
        DACVectorEnv("arm2", num_envs=0)
    with pytest.raises(ValueError, match="unknown method"):
        gym.make_vec("dacph/Arm2-v1", num_envs=2, method="bogus")
    obs_list, _ = vec.reset(seed=[7, 3])  # one seed per sub-environment
    np.testing.assert_array_equal(obs_list[1], gym.make_vec("dacph/Arm2-v1", num_envs=2).reset(seed=2)[0][1])
    with pytest.raises(ValueError, match="2 seeds"):
        vec.reset(seed=[1, 2, 3])
    assert isinstance(envs.make_vec("pendulum", 2), DACVectorEnv)
    with pytest.raises(ValueError, match="unknown task 'bogus'"):
        envs.make_vec("bogus", 2)


def test_reset_mask_resets_only_the_masked_rows():
    vec = gym.make_vec("dacph/Arm2-v1", num_envs=N, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    obs0, info = vec.reset(seed=1)
    for _ in range(5):
        obs, _, _, _, info = vec.step(info["next_u_lhs"])
    single = gym.make("dacph/Arm2-v1").unwrapped
    first, _ = single.reset(seed=1 + 2)
    obs_r, info_r = vec.reset(seed=1, options={"reset_mask": np.array([False, False, True])})
    np.testing.assert_array_equal(obs_r[:2], obs[:2])
    _close(obs_r[2], first, "masked row = a fresh reset")
    assert info_r["reset_mask"].tolist() == [False, False, True]
    assert vec.unwrapped.steps.tolist() == [5, 5, 0]
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec("dacph/Arm2-v1", num_envs=2, autoreset_mode="SameStep")


def test_torchrl_wraps_the_vector_env_with_partial_resets():
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    vec = gym.make_vec("dacph/Pendulum-v1", num_envs=4, episode_seconds=0.5,
                       autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    env = GymWrapper(vec)
    assert tuple(env.batch_size) == (4,)
    import torch

    torch.manual_seed(0)
    env.set_seed(0)
    check_env_specs(env)
    td = env.rollout(25, break_when_any_done=False)
    done = td["next", "done"].squeeze(-1)
    # 0.5 s episodes last at most 10 steps: TorchRL reset the done rows, which went on
    assert done.shape == (4, 25) and (done.sum(1) >= 2).all()
    assert (vec.unwrapped.steps <= 10).all()


def test_disabled_autoreset_leaves_ended_rows_as_they_ended():
    """Without autoreset a row whose episode ended is not simulated until it is reset: its
    observation stays, reward and cost are 0, it does not end again; the other rows still
    match their single envs, and a masked reset starts the row afresh."""
    kwargs = dict(episode_seconds=2.0)  # 40 steps
    vec = gym.make_vec("dacph/Pendulum-v1", num_envs=N, autoreset_mode=gym.vector.AutoresetMode.DISABLED,
                       **kwargs)
    singles = [gym.make("dacph/Pendulum-v1", **kwargs).unwrapped for _ in range(N)]
    obs_v, info_v = vec.reset(seed=[3, 4, 5])
    outs = [s.reset(seed=3 + i) for i, s in enumerate(singles)]
    weight = np.array([[1.0], [0.0], [0.0]], np.float32)  # row 0 holds, rows 1 and 2 fall
    ended, ended_at, last_obs = np.zeros(N, bool), [None] * N, [None] * N
    for t in range(30):
        # an ended row's action (5 N.m) must be ignored
        action = np.where(ended[:, None], np.float32(5.0), info_v["next_u_lhs"] * weight)
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(action)
        for i, env in enumerate(singles):
            if ended[i]:
                np.testing.assert_array_equal(obs_v[i], last_obs[i])
                assert rew_v[i] == 0.0 and info_v["cost"][i] == 0.0 and not (term_v[i] or trunc_v[i])
                assert vec.unwrapped.steps[i] == ended_at[i]
                continue
            o, r, te, tr, inf = env.step(action[i])
            _close(obs_v[i], o, f"obs step {t} env {i}")
            assert rew_v[i] == pytest.approx(r, rel=1e-9, abs=1e-9) and (term_v[i], trunc_v[i]) == (te, tr)
            _close(info_v["cost"][i], inf["cost"], f"cost step {t} env {i}")
            if te or tr:
                ended[i], ended_at[i], last_obs[i] = True, t + 1, obs_v[i].copy()
    assert ended.tolist() == [False, True, True], ended  # rows 1, 2 fell, row 0 runs on
    mask = ended.copy()
    obs_r, _ = vec.reset(seed=[3, 4, 5], options={"reset_mask": mask})
    i = int(np.flatnonzero(mask)[0])
    _close(obs_r[i], singles[i].reset(seed=3 + i)[0], "a reset row starts afresh")
    assert vec.unwrapped.steps[i] == 0
    _, rew_v, _, _, info_v = vec.step(np.zeros((N, 1), np.float32))
    assert info_v["cost"][i] > 0.0, "a reset row is simulated again"
