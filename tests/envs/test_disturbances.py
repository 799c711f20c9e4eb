"""The evaluation disturbances (obs_noise, torque_noise, delay, impulse) and unseen arm targets:
each reaches the plant or the controller as stated, and each refuses bad values."""
import gymnasium as gym
import numpy as np
import pytest

import envs


def _rollout(steps=20, seed=3, action=None, **kw):
    env = gym.make("dacph/Pendulum-v1", **kw)
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for k in range(steps):
        a = info["next_u_lhs"] if action is None else action(k)
        obs, _, term, trunc, info = env.step(a)
        out.append((obs, info))
        if term or trunc:
            break
    return out


def test_measurement_noise_reaches_the_observation_and_pi_c_but_not_the_true_state():
    clean = _rollout(steps=1)
    noisy = _rollout(steps=1, obs_noise=(0.05, 0.0))
    (o0, i0), (n0, j0) = clean[0], noisy[0]
    assert np.array_equal(i0["x"], j0["x"])  # the plant's state: the same reset
    assert abs(n0[0] - o0[0]) > 1e-4  # the observed q is off by the noise
    assert not np.allclose(i0["pi_c"], j0["pi_c"])  # Pi_c from the measured q
    # on the arm (M depends on q) the observed q and p both differ from the true state's, by
    # about the stated spread over many resets, while the true state is the noise-free one
    kw = dict(obs_noise=(0.05, 0.0))
    noisy, clean = gym.make("dacph/Arm2-v1", **kw), gym.make("dacph/Arm2-v1")
    dq, dp = [], []
    moving = {"qvel": [1.0, -0.5]}  # p = M(q) qdot: at rest it is 0 whatever q is measured
    for s in range(200):
        obs, info = noisy.reset(seed=s, options=moving)
        assert np.array_equal(info["x"], clean.reset(seed=s, options=moving)[1]["x"])
        dq.append(obs[:2] - info["x"][:2])
        dp.append(obs[2:4] - info["x"][2:4])
    assert 0.04 < np.std(dq) < 0.06 and np.abs(np.mean(dq)) < 0.01
    assert np.abs(dp).max() > 1e-4  # p from the measured q (qdot noise is off)


def test_a_one_period_delay_applies_each_command_one_step_late():
    cmds = [0.3 * np.sin(k) for k in range(8)]
    rows = _rollout(steps=8, action=lambda k: np.array([cmds[k]], np.float32), delay=1)
    applied = [float(info["u"][0]) for _, info in rows[1:]]
    assert applied[0] == 0.0  # nothing commanded yet
    assert applied[1:] == pytest.approx([float(np.float32(c)) for c in cmds[:-1]], abs=1e-6)


def test_torque_noise_perturbs_the_delivered_input_with_the_stated_spread():
    rows = _rollout(steps=150, action=lambda k: np.zeros(1, np.float32), torque_noise=0.2,
                    fall="none")
    assert len(rows) == 151
    u = np.array([info["u"][0] for _, info in rows[1:]])
    assert abs(u.mean()) < 0.06 and 0.15 < u.std() < 0.25


def test_an_impulse_pushes_the_plant_at_its_interval_only():
    hold = lambda k: np.zeros(1, np.float32)  # noqa: E731
    plain = _rollout(steps=12, action=hold)
    pushed = _rollout(steps=12, action=hold, impulse=(2.0, 0.25))  # every 5 periods of 50 ms
    q0 = [float(i["x"][0]) for _, i in plain]
    q1 = [float(i["x"][0]) for _, i in pushed]
    assert q1[:5] == q0[:5]  # the first push acts during period 5 (steps 4 -> 5)
    assert abs(q1[5] - q0[5]) > 1e-3


@pytest.mark.parametrize("task", ["pendulum", "cartpole-hard"])
def test_evaluation_under_disturbances_runs_batched_and_gives_the_sequential_numbers(task):
    """The vector env runs the disturbances row by row from each episode's own generator, so
    the batched evaluation (one vector rollout) equals the episode-by-episode one on the single
    env: bit for bit on the baselines, with every disturbance of the generalize grid at once."""
    from agents import make_baseline
    from experiments import evaluate as ev

    env0 = ev.make_env(task, "oracle")
    half = float(np.min(env0.unwrapped.plant.u_high))
    kw = {"obs_noise": (0.02, 0.2), "torque_noise": 0.1 * half, "delay": 1,
          "impulse": (0.5 * half, 2.0)}
    seeds = ev.eval_seeds(2)
    for method in ("lhs", "oracle"):
        env = ev.make_env(task, method, kw)
        assert ev.vector_like(env, 2) is not None
        batched = ev.evaluate(env, make_baseline(method), seeds)
        one_by_one = ev.evaluate(env, make_baseline(method), seeds, batched=False)
        for a, b in zip(batched, one_by_one):
            assert a.metrics == pytest.approx(b.metrics, rel=1e-9, abs=1e-12), (task, method)
        clean = ev.evaluate(ev.make_env(task, method), make_baseline(method), seeds)
        assert all(a.metrics["cost"] != c.metrics["cost"] for a, c in zip(batched, clean))


def test_unseen_arm_targets_lie_in_the_stated_band():
    env = gym.make("dacph/Arm2-v1", target_range=(0.8, 1.2))
    for s in range(20):
        q_d = env.reset(seed=s)[1]["x_d"][:2]
        assert np.all((np.abs(q_d) >= 0.8) & (np.abs(q_d) <= 1.2))
    default = gym.make("dacph/Arm2-v1")
    assert max(np.abs(default.reset(seed=s)[1]["x_d"][:2]).max() for s in range(20)) <= np.pi / 4


@pytest.mark.parametrize("kw, message", [
    ({"obs_noise": -0.1}, "obs_noise"), ({"obs_noise": (0.1, float("nan"))}, "obs_noise"),
    ({"torque_noise": "loud"}, "torque_noise"), ({"delay": 0.5}, "delay"),
    ({"delay": True}, "delay"), ({"delay": -1}, "delay"), ({"impulse": 2.0}, "impulse"),
    ({"impulse": (1.0, 0.01)}, "at least one control period"), ({"impulse": (-1, 1)}, "impulse"),
    ({"target_range": 0.5}, "arms"),
])
def test_bad_disturbances_are_refused_with_the_keyword_named(kw, message):
    with pytest.raises(ValueError, match=message):
        gym.make("dacph/Pendulum-v1", **kw)


def test_bad_target_ranges_are_refused_on_the_arms():
    for bad in ((1.2, 0.8), (-0.1, 0.5), 0.0, "wide"):
        with pytest.raises(ValueError, match="target_range"):
            gym.make("dacph/Arm2-v1", target_range=bad)


def test_the_keywords_are_listed():
    for k in ("obs_noise", "torque_noise", "delay", "impulse", "target_range"):
        assert k in envs.KEYWORDS
