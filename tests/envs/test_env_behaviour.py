"""What a user of the environments notices: regulation, friction, errors, divergence."""
import gymnasium as gym
import numpy as np
import pytest

import envs


def _drive(env, key, seed=0, options=None):
    _, info = env.reset(seed=seed, options=options)
    ret, infos = 0.0, []
    while True:
        _, r, term, trunc, info = env.step(info[key])
        ret += r
        infos.append(info)
        if term or trunc:
            return ret, infos


def test_oracle_regulates_the_paper_pendulum():
    env = gym.make("dacph/Pendulum-v1", method="dac")
    for seed in range(3):
        _, infos = _drive(env, "next_u_oracle", seed)
        assert len(infos) == 200
        assert abs(infos[-1]["x"][0]) < 0.01


def test_with_coulomb_friction_the_lhs_alone_stalls_and_the_oracle_does_not():
    env = gym.make("dacph/Pendulum-v1", friction={"coulomb": 1.0})
    opts = {"qpos": [0.6], "qvel": [0.0]}
    _, lhs = _drive(env, "next_u_lhs", options=opts)
    _, oracle = _drive(env, "next_u_oracle", options=opts)
    assert abs(lhs[-1]["e_q"][0]) > 0.1  # stuck where Coulomb friction holds it
    assert abs(oracle[-1]["e_q"][0]) < 0.02


def test_friction_changes_the_trajectory_but_not_pi_c():
    a = gym.make("dacph/Pendulum-v1").unwrapped
    b = gym.make("dacph/Pendulum-v1", friction={"viscous": 1.0, "coulomb": 0.3}).unwrapped
    opts = {"qpos": [0.4], "qvel": [0.3]}
    _, ia = a.reset(seed=0, options=opts)
    _, ib = b.reset(seed=0, options=opts)
    np.testing.assert_array_equal(ia["pi_c"], ib["pi_c"])  # same state, same Pi_c
    _, _, _, _, ia = a.step(np.array([1.0], np.float32))
    _, _, _, _, ib = b.step(np.array([1.0], np.float32))
    assert not np.allclose(ia["x"], ib["x"])
    _, ib = b.reset(options={"qpos": a.plant.q, "qvel": a.plant.qdot})  # b in a's state
    np.testing.assert_allclose(ib["pi_c"], ia["next_pi_c"], atol=1e-12)  # Pi_c ignores friction


def test_residual_action_adds_to_the_lhs_input():
    env = gym.make("dacph/Pendulum-v1", method="residual")
    # a zero residual is the dac env driven by its own lhs input: the same inputs and states
    dac = gym.make("dacph/Pendulum-v1", method="dac")
    _, d_info = dac.reset(seed=1)
    env.reset(seed=1)
    for _ in range(5):
        _, _, _, _, r_step = env.step(np.zeros(1, np.float32))
        _, _, _, _, d_info = dac.step(d_info["next_u_lhs"])
        assert r_step["u"] == pytest.approx(d_info["u"], abs=1e-6)
        assert r_step["x"] == pytest.approx(d_info["x"], abs=1e-6)
    _, info = env.reset(seed=1)
    _, _, _, _, step = env.step(np.array([0.5], np.float32))
    assert step["u"][0] == pytest.approx(step["pi_c"][0] + 0.5, abs=1e-6)


def test_fall_terminates_and_charges_the_boundary_cost():
    env = gym.make("dacph/Pendulum-v1")
    env.reset(seed=0, options={"qpos": [1.5], "qvel": [3.0]})
    _, r, term, trunc, info = env.step(np.array([15.0], np.float32))
    assert term and not trunc and info["reward_terms"]["fall"] < -500
    env_none = gym.make("dacph/Pendulum-v1", fall="none")
    env_none.reset(seed=0, options={"qpos": [1.5], "qvel": [3.0]})
    _, _, term, _, _ = env_none.step(np.array([15.0], np.float32))
    assert not term


def test_diverging_simulation_ends_the_episode_and_is_flagged():
    env = gym.make("dacph/Arm2-v1")
    obs0, _ = env.reset(seed=0, options={"qpos": [0.0, 0.0], "qvel": [5e3, -5e3]})
    obs, reward, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert term and info["diverged"] and np.isfinite(obs).all() and np.isfinite(reward)


def test_out_of_range_actions_are_clipped_and_nan_is_refused():
    env = gym.make("dacph/Pendulum-v1")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1e6], np.float32))
    assert info["u"][0] == pytest.approx(15.0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([np.nan], np.float32))


@pytest.mark.parametrize("kwargs,match", [
    ({"method": "ppo"}, "unknown method 'ppo'; accepted"),
    ({"reward": "sparse"}, "unknown reward 'sparse'; accepted"),
    ({"friction": {"viscous": -1.0}}, "friction.viscous must be finite and >= 0"),
    ({"friction": {"stiction": 1.0}}, "unknown friction keys"),
    ({"gains": (1.0, -1.5)}, "unstable gains"),
    ({"control_period": 0.0125}, "control_period must be a positive multiple"),
    ({"randomize": {"mass": (0, 1)}}, "cannot randomize 'mass'"),
    ({"fall": "bounce"}, "unknown fall handling"),
    ({"friction_scale": -2.0}, "friction_scale must be a finite number >= 0"),
])
def test_bad_keywords_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **kwargs)


def test_unknown_task_lists_the_valid_ones():
    with pytest.raises(ValueError, match=r"unknown task 'hopper'; known tasks: pendulum, pendulum-hard, cartpole"):
        envs.make("hopper")
    with pytest.raises(ValueError, match="unknown arm task"):
        gym.make("dacph/Arm2-v1", task="juggle")


def test_randomized_friction_differs_between_episodes_and_reaches_the_oracle():
    env = gym.make("dacph/Pendulum-v1", randomize={"viscous": (0.0, 1.0)}).unwrapped
    seen = set()
    for seed in range(3):
        env.reset(seed=seed)
        seen.add(env.friction.viscous)
    assert len(seen) == 3
    _, info = env.reset(seed=0, options={"qpos": [0.2], "qvel": [1.0]})
    assert info["u_oracle"][0] == pytest.approx(info["pi_c"][0] + env.friction.viscous * 1.0, abs=1e-9)


def test_friction_scale_multiplies_viscous_friction():
    env = gym.make("dacph/Pendulum-v1", friction_scale=3.0).unwrapped
    env.reset(seed=0)
    assert env.plant.model.dof_damping[0] == pytest.approx(0.3)


def test_cartpole_reports_the_unattainable_port_error():
    env = gym.make("dacph/CartPole-v1")
    _, info = env.reset(seed=0, options={"qpos": [0.0, 0.1], "qvel": [0.0, 1.0]})
    _, _, _, _, info = env.step(info["next_u_oracle"])
    assert info["pi_c"][1] == 0.0
    # the pole has no input: its port force is the viscous friction on it at the period's start
    damping = env.unwrapped.plant.model.dof_damping[1]
    assert damping > 0
    assert info["unattainable_e_pi"] == pytest.approx(damping * 1.0, rel=0.05)


def test_arm_tracking_reference_moves():
    env = gym.make("dacph/Arm2-v1", task="track", method="e2e")
    obs, info = env.reset(seed=0)
    assert obs.shape == (12,)
    _, infos = _drive(env, "next_u_oracle")
    x_d = np.array([i["x_d"][:2] for i in infos])
    assert np.ptp(x_d[:, 0]) > 0.3
    err = np.array([np.abs(i["e_q"]).max() for i in infos[-100:]])
    assert err.max() < 0.02


def test_env_oracle_is_dacphs_oracle_map():
    import dacph

    friction = {"viscous": 0.2, "coulomb": 0.3, "bias": 0.1, "gear_error": 0.1}
    env = gym.make("dacph/Arm2-v1", friction=friction).unwrapped
    _, info = env.reset(seed=4, options={"qpos": [0.1, -0.2], "qvel": [0.5, -1.0]})
    qdot = env.plant.qdot
    expected = env.ph.actuation.B_pinv @ (info["pi_c"] - dacph.Friction(**friction).force(qdot)) / 1.1
    expected = np.clip(expected, env.ph.actuation.u_low, env.ph.actuation.u_high)
    np.testing.assert_allclose(info["u_oracle"], expected, atol=1e-12)


def test_the_oracle_input_respects_the_torque_limit_single_and_batched():
    """u_oracle is clipped to what the plant delivers (ctrlrange narrowed to torque_limit),
    not to the wider ctrlrange: from a state far from the target the law asks for more."""
    kw = dict(lhs="momentum", friction={"torque_limit": 4.0})
    single = gym.make("dacph/Arm2-v1", **kw).unwrapped
    _, info = single.reset(seed=0, options={"qpos": [1.5, -1.5]})
    wide = gym.make("dacph/Arm2-v1", lhs="momentum").unwrapped
    _, info_wide = wide.reset(seed=0, options={"qpos": [1.5, -1.5]})
    assert np.abs(info_wide["u_oracle"]).max() > 4.0  # the law's demand exceeds the limit
    np.testing.assert_allclose(info["u_oracle"], np.clip(info_wide["u_oracle"], -4, 4))
    vec = gym.make_vec("dacph/Arm2-v1", num_envs=2, **kw)
    _, vinfo = vec.reset(seed=0, options={"qpos": np.array([[1.5, -1.5], [1.5, -1.5]])})
    np.testing.assert_allclose(vinfo["u_oracle"][0], info["u_oracle"])


def test_an_episode_shorter_than_one_control_period_is_refused():
    with pytest.raises(ValueError, match=r"episode_seconds must be at least one control period \(0.05 s\)"):
        gym.make("dacph/Pendulum-v1", episode_seconds=0.01)
    assert gym.make("dacph/Pendulum-v1", episode_seconds=0.05).unwrapped.max_steps == 1
