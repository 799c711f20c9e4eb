"""H4's persistent excitation: delta_u (multisine, PRBS) and the R^PE reward term."""
import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from dacph.adaptive import ScaleEstimator
from experiments import evaluate as ev


def _run(task, steps, seed=0, **kw):
    env = envs.make(task, fall="none", **kw).unwrapped
    _, info = env.reset(seed=seed)
    infos = []
    for _ in range(steps):
        _, _, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        infos.append(info)
        if term or trunc:
            break
    return env, infos


def test_the_multisine_is_bounded_in_band_and_new_each_episode():
    spec = {"amplitude": 2.0, "band": [0.2, 1.0], "components": 4}
    env, infos = _run("pendulum", 200, excitation=spec, episode_seconds=10.0)
    d = np.array([i["excitation"][0] for i in infos])
    assert np.abs(d).max() <= 2.0 and d.std() > 0.2
    power = np.abs(np.fft.rfft(d)) ** 2
    f = np.fft.rfftfreq(len(d), env.control_period)
    share = power[(f >= 0.15) & (f <= 1.1)].sum() / power[1:].sum()
    assert share > 0.9, share  # the energy lies in the band (with a little leakage)
    _, other = _run("pendulum", 200, seed=1, excitation=spec, episode_seconds=10.0)
    assert not np.allclose(d, [i["excitation"][0] for i in other])  # new tones and phases


def test_the_decay_envelope_shrinks_the_excitation():
    _, infos = _run("pendulum", 200, excitation={"amplitude": 2.0, "decay": 2.0},
                    episode_seconds=10.0)
    d = np.abs([i["excitation"][0] for i in infos])
    assert d[-40:].max() < 0.05 * 2.0 and d[:40].max() > 0.5


def test_the_prbs_switches_sign_on_its_clock_only():
    env, infos = _run("arm2-reach", 300, excitation={"amplitude": [1.0, 0.5], "kind": "prbs",
                                                      "band": [0.1, 5.0]})
    d = np.array([i["excitation"] for i in infos])
    np.testing.assert_allclose(np.abs(d), np.broadcast_to([1.0, 0.5], d.shape))
    clock = round(0.44 / 5.0 / env.control_period)
    switches = np.flatnonzero((np.diff(np.sign(d), axis=0) != 0).any(axis=1)) + 1
    assert len(switches) > 3 and (switches % clock == 0).all()


def test_the_excitation_reaches_the_plant_as_part_of_the_input():
    env, infos = _run("pendulum", 40, excitation={"amplitude": 3.0})
    for i in infos:  # the action is 0: the plant's input is delta_u (clipped to the range)
        np.testing.assert_allclose(i["u"], np.clip(i["excitation"], env.plant.u_low,
                                                   env.plant.u_high), atol=1e-12)


def test_the_pe_reward_is_the_window_mean_of_the_regressors_energy():
    env = envs.make("pendulum", pe_weight=0.5, pe_window=0.25).unwrapped
    _, info = env.reset(seed=3)
    model = mujoco.MjModel.from_xml_path(str(env.model_path))
    data = mujoco.MjData(model)
    model.dof_damping[:] = env.plant.model.dof_damping  # the plant's friction, the plant's model
    phi = ScaleEstimator(env.ph).regressor
    energies = []
    for k in range(12):
        u = np.clip(info["next_u_lhs"], env.plant.u_low, env.plant.u_high)
        data.qpos[:], data.qvel[:], data.ctrl[:] = env.plant.q, env.plant.qdot, u
        mujoco.mj_forward(model, data)  # this period's acceleration, from a separate MjData
        P = phi(env.plant.q, env.plant.qdot, data.qacc)
        energies.append(float(np.sum(P * P)))
        _, _, _, _, info = env.step(u)
        window = energies[-5:]  # 0.25 s of 0.05 s periods
        assert info["reward_terms"]["pe"] == pytest.approx(0.5 * np.mean(window), rel=1e-6), k


def test_training_aids_are_training_only():
    kw = {"excitation": 1.0, "pe_weight": 0.1}
    assert set(kw) <= set(ev.resolved_env_kwargs("pendulum", "dac", kw, training=True))
    assert not set(kw) & set(ev.resolved_env_kwargs("pendulum", "dac", kw, training=False))


@pytest.mark.parametrize("kw, match", [
    ({"excitation": float("nan")}, "amplitude"),
    ({"excitation": 0.0}, "amplitude"),
    ({"excitation": True}, "amplitude"),
    ({"excitation": {"band": [0.1, 1]}}, "needs an amplitude"),
    ({"excitation": {"amplitude": 1, "band": [2, 1]}}, "band"),
    ({"excitation": {"amplitude": 1, "band": [0.1, 20]}}, "Nyquist"),
    ({"excitation": {"amplitude": 1, "kind": "chirp"}}, "chirp"),
    ({"excitation": {"amplitude": 1, "components": 0}}, "components"),
    ({"excitation": {"amplitude": 1, "decay": -1}}, "decay"),
    ({"excitation": {"amplitude": 1, "wat": 1}}, "wat"),
    ({"pe_weight": -1.0}, "pe_weight"),
    ({"pe_weight": 0.1, "pe_window": 0.0}, "pe_window"),
    ({"pe_window": 1.0}, "pe_window applies"),
])
def test_bad_excitation_keywords_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **kw)
