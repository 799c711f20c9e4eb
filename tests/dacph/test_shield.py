"""The CBF-QP safety shield (H3): correct QP solutions, hard limits kept under random inputs."""
from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from dacph.shield import CBFShield


def _random_episodes(env_id, episodes, *, seed=0, **kw):
    """Steps past the shield limit over ``episodes`` of uniformly random inputs, and the infos."""
    env = gym.make(env_id, fall="none", episode_seconds=2.0, **kw).unwrapped
    limit = kw.get("shield_limit", 1.0)
    rng = np.random.default_rng(seed)
    over, infos = 0, []
    for ep in range(episodes):
        env.reset(seed=ep)
        for _ in range(env.max_steps):
            _, _, _, _, info = env.step(rng.uniform(env.action_space.low,
                                                    env.action_space.high).astype(np.float32))
            over += int((np.abs(info["qpos"]) > limit).any())
            infos.append(info)
    return over, infos


@pytest.mark.parametrize("env_id, limit", [("dacph/Pendulum-v1", 1.0), ("dacph/Arm2-v1", 1.8)])
def test_random_inputs_break_the_limit_and_the_shield_keeps_it(env_id, limit):
    free, _ = _random_episodes(env_id, 5)
    assert free > 0, "random inputs never reached the limit: the test would prove nothing"
    shielded, infos = _random_episodes(env_id, 5, shield="cbf", shield_limit=limit)
    assert shielded == 0
    assert sum(i["shield_violation"] for i in infos) == 0
    assert np.mean([i["shield_intervened"] for i in infos]) > 0.5  # random inputs: mostly unsafe


def _mujoco_acceleration_map(mj_model, q, qdot) -> tuple[np.ndarray, np.ndarray]:
    """(G, d) with qddot = G u - d, from MuJoCo rather than the shield's Pinocchio model: the
    mass matrix M (``mj_fullM``), the bias forces (``qfrc_bias``: Coriolis, centrifugal and
    gravity; no friction, which the shield does not know either) and each input's generalized
    force (``qfrc_actuator`` at a unit control)."""
    data = mujoco.MjData(mj_model)
    data.qpos[:], data.qvel[:] = q, qdot
    mujoco.mj_forward(mj_model, data)
    M = np.zeros((mj_model.nv, mj_model.nv))
    mujoco.mj_fullM(mj_model, data, M)
    bias = data.qfrc_bias.copy()
    B = np.zeros((mj_model.nv, mj_model.nu))
    for j in range(mj_model.nu):
        data.ctrl[:] = 0.0
        data.ctrl[j] = 1.0
        mujoco.mj_forward(mj_model, data)
        B[:, j] = data.qfrc_actuator
    Minv = np.linalg.inv(M)
    return Minv @ B, Minv @ bias


def test_the_filtered_input_is_the_closest_safe_one_on_the_pendulum():
    """One input, so the safe set is an interval [lo, hi] of u: the high-order CBF's
    acceleration bounds (the module docstring's, written out here with a1 = a2 = 2 and a margin
    of 0.5 rad/s^2) through MuJoCo's own dynamics of the pendulum. The QP's answer must be
    u_pol clipped to it (and to the input box)."""
    env = gym.make("dacph/Pendulum-v1").unwrapped
    limit, a1, a2, margin = 0.8, 2.0, 2.0, 0.5
    sh = CBFShield(env.ph, limit, a1=a1, a2=a2, margin=margin, u_low=env.plant.u_low,
                   u_high=env.plant.u_high)
    rng = np.random.default_rng(3)
    feasible = changed = 0
    for _ in range(50):
        q, qdot = rng.uniform(-0.75, 0.75, 1), rng.uniform(-2, 2, 1)
        u_pol = rng.uniform(-15, 15, 1)
        G, d = _mujoco_acceleration_map(env.mj_model, q, qdot)
        assert G[0, 0] > 0
        # psi_1 = dh/dt + a1 h with h = limit -+ q; dpsi_1/dt + a2 psi_1 >= 0 (less the margin)
        acc_hi = a1 * a2 * (limit - q[0]) - (a1 + a2) * qdot[0] - margin
        acc_lo = -a1 * a2 * (limit + q[0]) - (a1 + a2) * qdot[0] + margin
        lo = max((acc_lo + d[0]) / G[0, 0], -15.0)
        hi = min((acc_hi + d[0]) / G[0, 0], 15.0)
        res = sh.filter(q, qdot, u_pol)
        if lo <= hi:  # feasible inside the box
            assert res.u[0] == pytest.approx(np.clip(u_pol[0], lo, hi), abs=1e-4)  # the slack's 1/rho
            assert res.slack < 1e-3
            assert res.intervened == (not lo <= u_pol[0] <= hi)
            feasible += 1
            changed += res.intervened
    assert feasible >= 40 and changed >= 10  # the checks above ran, on both kinds of input


def test_an_input_already_safe_passes_unchanged():
    env = gym.make("dacph/Arm2-v1").unwrapped
    sh = CBFShield(env.ph, 1.8, u_low=env.plant.u_low, u_high=env.plant.u_high)
    g = env.ph.gravity(np.zeros(2))  # holding still at the upright: far inside the limits
    res = sh.filter(np.zeros(2), np.zeros(2), g)
    assert not res.intervened and np.array_equal(res.u, g)


@pytest.mark.parametrize("kw, match", [
    ({"shield": "qp"}, "unknown shield 'qp'"),
    ({"shield_limit": 1.0}, "shield_limit applies with shield='cbf' only"),
    ({"shield": "cbf", "shield_limit": -1.0}, "shield_limit must be finite and > 0"),
    ({"shield": "cbf", "shield_limit": [1.0, 2.0]}, "shield_limit must be a scalar or 1"),
    ({"shield": "cbf", "shield_gains": (1.0,)}, "shield_gains must be a pair"),
    ({"shield": "cbf", "shield_margin": float("nan")}, "shield_margin must be a finite number"),
])
def test_bad_shield_keywords_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **kw)
    with pytest.raises(ValueError, match="fully actuated"):
        gym.make("dacph/CartPole-v1", shield="cbf")
