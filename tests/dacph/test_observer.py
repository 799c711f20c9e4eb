"""The momentum observer (H2 Case III): its gains, its convergence on MuJoCo trajectories, and
observe='q' in the env."""
import gymnasium as gym
import numpy as np
import pytest

import envs
from dacph.observer import MomentumObserver, observer_gains


@pytest.mark.parametrize("order", [2, 3])
@pytest.mark.parametrize("pole", [0.0, 0.2, 0.6])
def test_gains_put_every_pole_of_the_sampled_error_map_at_the_pole(order, pole):
    Ts = 0.05
    A = np.array([[1.0, Ts, Ts**2 / 2], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])[:order, :order]
    C = np.eye(order)[:1]
    k = observer_gains(Ts, pole, order)
    eig = np.linalg.eigvals((np.eye(order) - np.outer(k, C)) @ A)
    np.testing.assert_allclose(np.abs(eig - pole), 0.0, atol=2e-3 if pole else 1e-5)


def _observed_rollout(task, seconds=3.0, **kw):
    """The oracle's closed loop with observe='q' from a state with a large initial velocity:
    (times, true momenta, momentum errors, obs of the first step)."""
    env = envs.make(task, observe="q", episode_seconds=seconds, **kw).unwrapped
    n = env.n
    obs, info = env.reset(seed=1, options={"qpos": np.full(n, 0.3), "qvel": np.full(n, 2.0)})
    first = (obs.copy(), info["x"].copy())
    ts, ps, errs = [], [], []
    for k in range(env.max_steps):
        _, _, term, trunc, info = env.step(info["next_u_oracle"])
        ts.append((k + 1) * env.control_period)
        ps.append(info["x"][n:])
        errs.append(info["p_error"])
        if term or trunc:
            break
    return np.array(ts), np.array(ps), np.array(errs), first


@pytest.mark.parametrize("task", ["pendulum", "arm2-reach"])
def test_the_momentum_error_is_within_one_percent_of_its_range_after_one_second(task):
    t, p, err, _ = _observed_rollout(task)
    span = p.max(0) - p.min(0)
    assert (span > 0.05).all()
    assert (np.abs(err[t >= 1.0]).max(0) <= 0.01 * span).all(), np.abs(err[t >= 1.0]).max(0) / span
    assert (np.abs(err[0]) > 0.01 * span).any(), "the estimate must start off (p_hat = 0)"


def test_the_disturbance_state_removes_the_bias_of_unknown_friction():
    """pendulum-hard: Coulomb 0.5 N.m and a -20 % gear error, unknown to the model."""
    env = envs.make("pendulum-hard", episode_seconds=3.0).unwrapped
    _, info = env.reset(seed=1, options={"qpos": [0.3], "qvel": [2.0]})
    observers = {d: MomentumObserver(env.ph, env.control_period, disturbance=d) for d in (True, False)}
    for o in observers.values():
        o.reset(env.plant.q)
    worst, ps = {True: 0.0, False: 0.0}, []
    for k in range(env.max_steps):
        u = np.clip(info["next_u_oracle"], env.plant.u_low, env.plant.u_high)
        _, _, term, trunc, info = env.step(u)
        p_true = env.ph.momentum(env.plant.q, env.plant.qdot)
        ps.append(p_true[0])
        for d, o in observers.items():
            _, p_hat = o.update(env.plant.q, u)
            if (k + 1) * env.control_period >= 1.0:
                worst[d] = max(worst[d], abs(p_hat[0] - p_true[0]))
        if term or trunc:
            break
    span = np.ptp(ps)  # measured: 1.0 % of the range with the disturbance state, 7.1 % without
    assert worst[True] <= 0.02 * span and worst[False] > 3 * worst[True], (worst, span)


def test_observe_q_hides_the_velocity_from_the_controller():
    t, p, err, (obs, x) = _observed_rollout("pendulum", seconds=0.2)
    # dac observes (q, p, Pi_c): at reset p_hat = 0 though the true momentum is 2 kg m^2/s
    assert obs[1] == 0.0 and x[1] == pytest.approx(2.0, rel=1e-6)
    full = envs.make("pendulum").unwrapped
    f_obs, _ = full.reset(seed=1, options={"qpos": [0.3], "qvel": [2.0]})
    assert f_obs[1] == pytest.approx(2.0, rel=1e-6) and f_obs[2] != obs[2]  # Pi_c differs too


@pytest.mark.parametrize("kw, match", [
    ({"observe": "qdot"}, "observe"),
    ({"observe": "q", "observer_pole": 1.0}, "observer_pole"),
    ({"observe": "q", "observer_pole": -0.1}, "observer_pole"),
    ({"observe": "q", "observer_pole": True}, "observer_pole"),
    ({"observer_pole": 0.3}, "observer_pole applies"),
])
def test_bad_observer_keywords_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **kw)
