"""The swing-up: the energy-shaping law (dacph.swingup), its switch state in the loop and the
swing-up tasks (task='swingup', lhs='energy')."""
import gymnasium as gym
import numpy as np
import pytest

import envs
from dacph import MechanicalPH, Reference
from dacph.swingup import BALANCE, PUMP, EnergyPump, wrap_angle
from envs.models import model_path


def _ref(n, N=1):
    z = np.zeros((N, n))
    return Reference(z, z, z)


def test_the_pump_drains_the_energy_error_along_the_collocated_velocity():
    """Pendulum: Pi_c = -sat(k_E (H - E*) qdot), so the power Pi_c qdot has the sign of
    E* - H: it adds energy below the upright's and takes it out above."""
    ph = MechanicalPH.from_mjcf(model_path("pendulum"))
    pump = EnergyPump(ph, pole=0, k_E=0.5, limit=10.0)
    assert pump.E_star == pytest.approx(9.81) and pump.E_span == pytest.approx(2 * 9.81)
    Q = np.array([[np.pi - 0.1], [2.0], [0.2], [0.05]])
    QD = np.array([[0.3], [-1.0], [3.0], [-6.0]])
    E = pump.energy_error(Q, QD)
    pi_c = pump.pi_c_batch(Q, None, _ref(1, 4), QD)
    power = (pi_c * QD).sum(axis=1)
    assert np.all(np.sign(power) == -np.sign(E)) and np.all(E != 0)
    assert np.all(np.abs(pi_c) <= 10.0) and np.abs(pi_c).max() == 10.0  # saturated on one row


def test_the_cartpole_pump_is_a_cart_force_that_gives_its_acceleration():
    """The pump's Pi_c is a force on the cart only (in range(B)), and on the conservative
    model it gives the cart the acceleration the law asks for."""
    ph = MechanicalPH.from_mjcf(model_path("cartpole"))
    pump = EnergyPump(ph, pole=1, k_E=1000.0, limit=10.0, cart_gains=(2.0, 3.0))
    q, qd = np.array([0.3, 2.5]), np.array([-0.4, 1.5])
    pi_c = pump.pi_c_batch(q[None], None, _ref(2), qd[None])[0]
    assert pi_c[1] == 0.0
    qdd = np.linalg.solve(ph.mass_matrix(q), pi_c - ph.bias(q, qd))
    M = ph.mass_matrix(q)
    e = pump.energy_error(q[None], qd[None])[0]
    want = np.clip(1000.0 * e * M[1, 0] * qd[1], -10, 10) - 2.0 * q[0] - 3.0 * qd[0]
    assert qdd[0] == pytest.approx(want, rel=1e-9)
    # the pole's energy in the cart's frame then changes at -M21 thetadot xddot: toward E*
    assert np.sign(-M[1, 0] * qd[1] * np.clip(1000.0 * e * M[1, 0] * qd[1], -10, 10)) == -np.sign(e)


def test_the_switch_has_hysteresis():
    law = envs.DACEnv("pendulum", task="swingup", lhs="energy").loop.cfg.lhs
    slow = np.zeros((3, 1))
    Q = np.array([[0.2], [0.5], [1.0]])  # inside enter (0.3), between, past exit (0.8)
    assert law.next_mode(np.full(3, PUMP), Q, slow).tolist() == [BALANCE, PUMP, PUMP]
    assert law.next_mode(np.full(3, BALANCE), Q, slow).tolist() == [BALANCE, BALANCE, PUMP]
    fast = np.full((3, 1), 6.0)  # near upright but far above its energy: keeps pumping
    assert law.next_mode(np.full(3, PUMP), Q, fast).tolist() == [PUMP, PUMP, PUMP]
    assert law.next_mode(np.full(1, PUMP), np.array([[2 * np.pi + 0.1]]), np.zeros((1, 1))
                         ).tolist() == [BALANCE]  # the angle is wrapped


def test_a_swingup_episode_starts_hanging_wraps_the_angle_and_reports_dm_controls_reward():
    env = gym.make("dacph/PendulumSwingup-v1")
    obs, info = env.reset(seed=0)
    assert abs(abs(info["qpos"][0]) - np.pi) <= 0.2 and info["qvel"][0] == 0.0
    assert info["swingup_mode"] == PUMP and "dmc_reward" not in info
    seen = set()
    for _ in range(200):
        obs, r, te, tr, info = env.step(info["next_u_lhs"])
        q = info["qpos"][0]
        assert -np.pi <= q < np.pi and info["e_q"][0] == q
        seen.add(info["swingup_mode"])
        # dm_control's pendulum.swingup: 1 within 8 degrees of upright, else 0
        assert info["dmc_reward"] == (1.0 if np.cos(q) >= np.cos(np.deg2rad(8)) else 0.0)
    assert seen == {PUMP, BALANCE} and not te and tr and abs(q) < 0.05  # up and held


def test_the_cartpoles_dm_control_reward_is_its_smooth_swingup_reward():
    env = envs.DACEnv("cartpole", task="swingup")
    task = env.task
    up = task.dmc_reward_batch(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 1)))
    hanging = task.dmc_reward_batch(np.array([[0.0, np.pi]]), np.zeros((1, 2)), np.zeros((1, 1)))
    assert up[0] == pytest.approx(1.0) and hanging[0] == pytest.approx(0.0)
    # full control costs a fifth of the reward; the cart 2 m out a little under half
    assert task.dmc_reward_batch(np.zeros((1, 2)), np.zeros((1, 2)), np.ones((1, 1)))[0] == \
        pytest.approx(0.8)
    assert task.dmc_reward_batch(np.array([[2.0, 0.0]]), np.zeros((1, 2)), np.zeros((1, 1)))[0] == \
        pytest.approx(0.55)


def test_rows_pump_and_balance_on_their_own_in_the_vector_env():
    """One row starts near upright (balancing), the others hanging (pumping): every row's
    Pi_c is its own mode's, as in single envs from the same states."""
    options = {"qpos": np.array([[0.0, 0.1], [0.0, np.pi], [0.5, 3.0]]), "qvel": np.zeros((3, 2))}
    vec = gym.make_vec("dacph/CartPoleSwingup-v1", num_envs=3)
    _, info = vec.reset(seed=1, options=options)
    singles = [gym.make("dacph/CartPoleSwingup-v1").unwrapped for _ in range(3)]
    infos = [s.reset(seed=1 + i, options={k: v[i] for k, v in options.items()})[1]
             for i, s in enumerate(singles)]
    assert info["swingup_mode"].tolist() == [BALANCE, PUMP, PUMP]
    for _ in range(30):
        _, _, _, _, info = vec.step(info["next_u_oracle"])
        for i, s in enumerate(singles):
            infos[i] = s.step(infos[i]["next_u_oracle"])[4]
            np.testing.assert_allclose(info["next_pi_c"][i], infos[i]["next_pi_c"], rtol=1e-9,
                                       atol=1e-9)
            assert info["swingup_mode"][i] == infos[i]["swingup_mode"]


def test_swingup_keywords_are_checked():
    with pytest.raises(ValueError, match="lhs='energy' .* applies to \\('pendulum', 'cartpole'\\)"):
        envs.DACEnv("arm2", lhs="energy")
    with pytest.raises(ValueError, match="integrator does not apply with lhs='energy'"):
        envs.DACEnv("pendulum", lhs="energy", integrator=True)
    with pytest.raises(ValueError, match="unknown pendulum task 'reach'; accepted: \\('balance', "
                                         "'swingup'\\)"):
        envs.DACEnv("pendulum", task="reach")
    with pytest.raises(ValueError, match="lhs='momentum' does not apply to the cartpole"):
        envs.DACEnv("cartpole", lhs="momentum")
    with pytest.raises(ValueError, match="unknown arm task 'swingup'"):
        envs.DACEnv("arm2", task="swingup")
    with pytest.raises(ValueError, match="gain_schedule applies .* not .* the energy-shaping"):
        envs.DACEnv("pendulum", lhs="energy", gain_schedule=[[-1, -2], [-4, -4]])
    with pytest.raises(ValueError, match="adaptive applies .* not the energy-shaping"):
        envs.DACEnv("pendulum", lhs="energy", adaptive=True)


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle([0.0, np.pi, -np.pi, 3 * np.pi / 2, 7.0]),
                               [0.0, -np.pi, -np.pi, -np.pi / 2, 7.0 - 2 * np.pi])
