"""The energy ledger (energy=True): info energy accounts for H along MuJoCo's own trajectory."""
import gymnasium as gym
import numpy as np
import pytest

import envs
from agents import make_baseline
from experiments import evaluate as ev

#: (task, seconds): every system, from a state away from its target
SYSTEMS = [("pendulum-swingup", 3.0), ("cartpole-swingup", 2.0), ("arm2-reach", 1.0),
           ("chain3-reach", 1.0)]
FRICTIONLESS = {"viscous": 0.0, "coulomb": 0.0}


def _ledger(task, extra, seconds, policy="oracle"):
    env = ev.make_env(task, policy, {"energy": True, "episode_seconds": seconds, **extra})
    act = make_baseline(policy)
    obs, info = env.reset(seed=10_003)
    assert info["energy"] == {"H": info["H"], "supplied": 0.0, "dissipated": 0.0,
                              "external": 0.0, "residual": 0.0}
    rows, done = [], False
    while not done:
        obs, _, te, tr, info = env.step(act.act(obs, info))
        rows.append(info["energy"])
        done = te or tr
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("task,seconds", SYSTEMS)
def test_the_ledger_closes_on_every_system(task, seconds):
    """Frictionless, H changes by the actuator's work alone (residual <= 1e-6 of max |H|: RK4's
    energy error at 1 ms); with the task's friction, by that work less what friction took
    (<= 1e-3: the dissipation's quadrature)."""
    for frictionless, bound in ((True, 1e-6), (False, 1e-3)):
        e = _ledger(task, {"friction": FRICTIONLESS} if frictionless else {}, seconds)
        scale = np.abs(e["H"]).max()
        assert np.abs(e["residual"]).max() <= bound * scale, (task, frictionless)
        assert np.abs(e["supplied"]).max() > 1e3 * np.abs(e["residual"]).max()  # a real check
        if not frictionless:
            assert np.all(np.diff(e["dissipated"]) >= -1e-12) and e["dissipated"][-1] > 0
        else:
            assert np.all(e["dissipated"] == 0.0)


def test_the_supplied_work_is_the_force_the_plant_applies_not_the_command():
    """With a -20 % gear error the supplied energy is 0.8 x the commanded force's work, and the
    ledger still closes; the work of the friction's bias and of pushes is external."""
    kw = {"friction": {"viscous": 0.0, "gear_error": -0.2, "bias": 0.3}, "impulse": (2.0, 0.2)}
    env = envs.make("pendulum-swingup", energy=True, episode_seconds=1.0, **kw)
    _, info = env.reset(seed=1)
    q0, commanded, done = info["qpos"][0], 0.0, False
    while not done:
        _, _, te, tr, info = env.step(info["next_u_lhs"])
        # u is constant over the period: its work is u times the period's displacement
        dq = info["qpos"][0] - q0
        commanded += float(info["u"][0]) * (dq - 2 * np.pi * np.round(dq / (2 * np.pi)))
        q0, done = info["qpos"][0], te or tr
    e = info["energy"]
    assert e["supplied"] == pytest.approx(0.8 * commanded, rel=1e-6)
    assert abs(e["external"]) > 0.1 and abs(e["residual"]) < 1e-6 * 9.81


def test_the_ledger_leaves_the_trajectory_as_it_is():
    """Substep by substep, the plant runs MuJoCo's trajectory bit for bit (single and vector)."""
    for env_id, kw in (("dacph/PendulumSwingup-v1", {"friction": {"coulomb": 0.5}}),
                       ("dacph/Arm2-v1", {"friction": {"actuator_lag": 0.02}})):
        a, b = gym.make(env_id, energy=True, **kw), gym.make(env_id, **kw)
        (_, ia), (_, ib) = a.reset(seed=2), b.reset(seed=2)
        for _ in range(40):
            ia, ib = a.step(ia["next_u_lhs"])[4], b.step(ib["next_u_lhs"])[4]
            assert np.array_equal(ia["x"], ib["x"]) and "energy" not in ib
        va, vb = (gym.make_vec(env_id, num_envs=2, energy=on, **kw) for on in (True, False))
        (_, ia), (_, ib) = va.reset(seed=2), vb.reset(seed=2)
        for _ in range(40):
            ia, ib = va.step(ia["next_u_lhs"])[4], vb.step(ib["next_u_lhs"])[4]
            assert np.array_equal(ia["x"], ib["x"])
        assert ia["energy"]["residual"].shape == (2,)


def test_energy_is_a_flag():
    with pytest.raises(ValueError, match="energy must be True or False .* got 'yes'"):
        envs.make("pendulum", energy="yes")
    assert "energy" not in envs.make("pendulum", energy=False).reset(seed=0)[1]


def test_the_evaluation_reports_the_ledger_and_dm_controls_score():
    """eval.csv's columns: the ledger's totals and residual, and the swing-up tasks' dm_control
    score and time to upright, batched as one after another."""
    rolls, oracle, _ = ev.evaluate_policy("pendulum-swingup", "lhs", make_baseline("lhs"),
                                          episodes=3)
    seq, _, _ = ev.evaluate_policy("pendulum-swingup", "lhs", make_baseline("lhs"), episodes=3,
                                   batched=False)
    for r, s in zip(rolls + oracle, seq + oracle):
        m = r.metrics
        assert m["energy_residual_rel"] < 1e-6 and m["energy_supplied"] > 19.0
        assert 0 < m["dmc_score"] < 1000 and m["upright_end"] and 0 < m["upright_s"] < 10
    for a, b in zip(rolls, seq):
        for k, v in a.metrics.items():
            assert b.metrics[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k


def test_the_ledger_is_a_rerun_panel(tmp_path):
    from experiments import recording  # noqa: PLC0415

    env = envs.make("pendulum-swingup", energy=True, episode_seconds=0.5)
    _, info = env.reset(seed=0)
    qpos, times, infos, done = [info["qpos"]], [info["time"]], [], False
    while not done:
        _, _, te, tr, info = env.step(info["next_u_lhs"])
        qpos.append(info["qpos"])
        times.append(info["time"])
        infos.append(info)
        done = te or tr
    path = recording.save_rollout(tmp_path / "r.rrd", env.unwrapped.mj_model,
                                  qpos=np.array(qpos), times=np.array(times), infos=infos)
    counts = recording.read_recording(path)
    for k in ("H", "supplied", "dissipated", "external", "residual"):
        assert counts[f"signals/energy/{k}"] == len(infos)
