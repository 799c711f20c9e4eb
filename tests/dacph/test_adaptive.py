"""The inertial regressor against RNEA, and the adaptation law converging on a real MuJoCo plant
whose bodies are heavier than the model's (H2 Case II)."""
import numpy as np
import pinocchio as pin
import pytest

from dacph import Friction, MechanicalPH
from dacph.adaptive import InertialRegressor, ScaleEstimator
from envs.models import model_path
from envs.plant import MujocoPlant


@pytest.mark.parametrize("system, n_links", [("pendulum", None), ("arm2", None), ("chain", 5),
                                             ("cartpole", None)])
def test_the_regressor_times_the_parameters_is_rnea(system, n_links):
    ph = MechanicalPH.from_mjcf(model_path(system, n_links=n_links))
    reg = InertialRegressor(ph)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, v, a = rng.normal(scale=2.0, size=(3, ph.n))
        tau = ph.inverse_dynamics(q, v, a)
        assert np.abs(reg(q, v, a) @ reg.pi - tau).max() <= 1e-9 * max(1.0, np.abs(tau).max())
    # a model whose bodies really are 1.5x heavier (Pinocchio inertias rebuilt): its RNEA is
    # the nominal regressor times 1.5 pi
    heavy = pin.Model(ph.model)
    for j in range(1, heavy.njoints):
        I = heavy.inertias[j]
        heavy.inertias[j] = pin.Inertia(1.5 * I.mass, I.lever, 1.5 * I.inertia)
    tau_heavy = pin.rnea(heavy, heavy.createData(), q, v, a)
    assert np.abs(reg(q, v, a) @ (1.5 * reg.pi) - tau_heavy).max() <= 1e-9 * np.abs(tau_heavy).max()


def _identify(system: str, Ts: float, seconds: float):
    path = model_path(system)
    ph = MechanicalPH.from_mjcf(path)
    plant = MujocoPlant(path, control_period=Ts, friction=Friction(viscous=0.1))
    plant.model.body_mass[1:] *= 1.5  # the plant's bodies: 1.5x the model's mass and inertia
    plant.model.body_inertia[1:] *= 1.5
    est = ScaleEstimator(ph)
    plant.reset(np.zeros(ph.n), np.zeros(ph.n))
    amp, t = 0.8 * plant.u_high, 0.0
    for _ in range(int(round(seconds / Ts))):
        u = amp * (0.5 * np.sin(2 * np.pi * 0.3 * t) + 0.3 * np.sin(2 * np.pi * 1.1 * t + 1)
                   + 0.2 * np.sin(2 * np.pi * 2.3 * t + 2))
        delivered = plant.apply(u)
        est.update(plant.qpos_view, plant.qvel_view, plant.qacc_view, delivered, Ts)
        assert plant.advance()
        t += Ts
    return est


@pytest.mark.parametrize("system, Ts", [("pendulum", 0.05), ("arm2", 0.01)])
def test_the_adaptation_converges_within_ten_seconds_of_excitation(system, Ts):
    est = _identify(system, Ts, 10.0)
    truth = np.concatenate([np.full(est.bodies, 1.5), np.full(est.n, 0.1)])
    assert np.linalg.norm(est.theta - truth) / np.linalg.norm(truth) <= 0.05
    assert np.allclose(est.scales, 1.5, rtol=0.01)


def test_without_excitation_nothing_is_learned_and_bad_gains_are_refused():
    ph = MechanicalPH.from_mjcf(model_path("pendulum"))
    est = ScaleEstimator(ph)
    for _ in range(100):  # at rest at the bottom: Phi = 0, the estimate cannot move
        est.update(np.array([np.pi]), np.zeros(1), np.zeros(1), np.zeros(1), 0.05)
    assert np.allclose(est.theta, [1.0, 0.0], atol=1e-9)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="gain"):
            ScaleEstimator(ph, gain=bad)


# ---------------------------------------------------------------------------- in the env
def _adaptive_rollout(task, seconds=10.0, **kw):
    import envs  # noqa: PLC0415

    env = envs.make(task, mass_scale=1.5, adaptive=True, fall="none", episode_seconds=seconds,
                    **kw).unwrapped
    _, info = env.reset(seed=10001)
    thetas = [info["theta_hat"]]  # at the reset: the nominal model
    for _ in range(env.max_steps):
        _, _, term, trunc, info = env.step(info["next_u_lhs"])
        thetas.append(info["theta_hat"])
        if term or trunc:
            break
    return env, np.array(thetas)


def test_the_adaptive_lhs_finds_the_plants_mass_within_five_percent_in_ten_seconds():
    """The issue's target: the pendulum's plant 1.5x the model, under excitation (H4's
    multisine); measured 0.1 % after 2 s (and 0.2 % without the excitation, the regulation
    transient and gravity alone)."""
    env, th = _adaptive_rollout("pendulum", excitation={"amplitude": 3.0, "band": [0.2, 2.0]})
    assert abs(th[-1, 0] - 1.5) / 1.5 <= 0.05
    assert th[0, 0] == 1.0  # it starts from the nominal model
    # the LHS's own model follows the estimate; the env's (the cost's, the oracle's) does not
    q = np.array([0.4])
    np.testing.assert_allclose(env.loop.lhs_models[0].gravity(q), th[-1, 0] * env.ph.gravity(q), rtol=1e-9)


def test_the_arms_bodies_are_found_too():
    """On the paper's scalar gains (-4, -4) with the integrator. Under the task's stiffer LQR
    gains the same excitation moves the arm less: 1.39 / 1.56 after 10 s, still converging."""
    _, th = _adaptive_rollout("arm2-reach", excitation={"amplitude": [3.0, 1.5], "band": [0.2, 3.0]},
                              gains=[-4.0, -4.0])
    np.testing.assert_allclose(th[-1], [1.5, 1.5], rtol=0.05)


def test_adaptation_rescues_the_lhs_from_a_heavier_plant():
    from agents import make_baseline  # noqa: PLC0415
    from experiments import evaluate as ev  # noqa: PLC0415

    cost = {}
    for name, kw in (("fixed", {"mass_scale": 1.5}), ("adaptive", {"mass_scale": 1.5, "adaptive": True})):
        env = ev.make_env("pendulum", "lhs", kw)
        cost[name] = ev.mean_cost(ev.evaluate(env, make_baseline("lhs"), ev.eval_seeds(3), batched=False))
    assert cost["adaptive"] < 0.5 * cost["fixed"], cost  # measured on 10 states: 139 against 2285


@pytest.mark.parametrize("kw, match", [
    ({"mass_scale": 0.0}, "mass_scale"),
    ({"mass_scale": [1.0, 2.0]}, "mass_scale"),
    ({"mass_scale": float("nan")}, "mass_scale"),
    ({"adaptive": "yes"}, "adaptive"),
    ({"adaptation_gain": 5.0}, "adaptation_gain applies"),
    ({"adaptive": True, "adaptation_gain": -1.0}, "adaptation_gain"),
])
def test_bad_mismatch_keywords_are_refused(kw, match):
    import gymnasium as gym  # noqa: PLC0415

    import envs  # noqa: F401, PLC0415

    with pytest.raises(ValueError, match=match):
        gym.make("dacph/Pendulum-v1", **kw)
    with pytest.raises(ValueError, match="adaptive applies"):
        gym.make("dacph/CartPole-v1", adaptive=True)
