"""Record the single environment's golden trajectories (tests/envs/test_golden.py replays them).

    .venv/bin/python tests/envs/golden/make_golden.py      # writes tests/envs/golden/golden.npz
    .venv/bin/python tests/envs/golden/make_golden.py --new   # adds the configurations it lacks

Every feature of the environment alone, and in the combinations the experiments use, on the
pendulum, the cart-pole, arm2 and a chain: a few short episodes each, through falls, time limits
and resets (the first seeded, the second with ``qpos``/``qvel`` options, the others continuing
the generator's stream). Actions are the LHS input plus clipped Gaussian noise, stored with the
trajectory so that a replay applies exactly the same inputs.

Per configuration the file holds the actions, the observations, rewards and ends, and every info
entry (``reward_terms`` flattened to ``reward_terms.<term>``, ``energy`` to ``energy.<entry>``) as a float array with a mask of the
records that carry it, plus each key's Python type: the info contract. Regenerate it only when a
change is meant to move the trajectories, and say so in CHANGELOG.md.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

import envs  # noqa: E402  (registers the ids)
from envs.registry import TASKS  # noqa: E402

#: the info entries whose values are timings, not results: only their presence is compared
UNTIMED = ("shield_solve_time_s",)

_SCHEDULE = [[-0.5, -1.5], [-2.0, -5.0]]
_EXC = {"amplitude": 1.5, "band": [0.1, 2.0]}
_DIST = dict(obs_noise=(0.01, 0.1), torque_noise=0.3, delay=1, impulse=(2.0, 0.25))

#: name -> (Gymnasium id or registry task, keywords, steps, action noise)
CONFIGS: dict[str, tuple[str, dict, int, float]] = {
    # each system, each method, falls and time limits
    "pendulum": ("dacph/Pendulum-v1", dict(episode_seconds=1.0), 70, 4.0),
    "pendulum-e2e": ("dacph/Pendulum-v1", dict(method="e2e", episode_seconds=1.0), 60, 4.0),
    "pendulum-residual-int": ("dacph/Pendulum-v1", dict(method="residual", integrator=True,
                                                        reward="both", episode_seconds=0.6), 50, 1.0),
    "pendulum-ct": ("dacph/Pendulum-v1", dict(lhs="computed_torque", reward="alive",
                                              episode_seconds=0.5), 40, 0.5),
    "pendulum-lqr-int": ("dacph/Pendulum-v1", dict(gains="lqr", integrator=True, reward="port",
                                                   episode_seconds=0.5), 40, 0.5),
    "pendulum-diverges": ("dacph/Pendulum-v1", dict(_reset={"qpos": [0.0], "qvel": [5e3]},
                                                    episode_seconds=0.3), 12, 0.5),
    "arm2-track-e2e-diverges": ("dacph/Arm2-v1", dict(task="track", method="e2e",
                                                      _reset={"qpos": [0.0, 0.0], "qvel": [4e3, 0.0]},
                                                      episode_seconds=0.1), 15, 0.5),
    "cartpole": ("dacph/CartPole-v1", dict(reward="both", episode_seconds=0.4), 60, 4.0),
    "cartpole-e2e-tol": ("dacph/CartPole-v1", dict(method="e2e", reward="tolerance",
                                                   friction={"coulomb": [0.5, 0.0]},
                                                   episode_seconds=0.4), 50, 1.0),
    "cartpole-residual-int": ("dacph/CartPole-v1", dict(method="residual", integrator=True,
                                                        reward="tolerance_effort",
                                                        friction={"bias": [0.5, 0.0]},
                                                        episode_seconds=0.4), 50, 1.0),
    "arm2": ("dacph/Arm2-v1", dict(reward="tolerance", fall="terminate", fall_limit=0.9,
                                   episode_seconds=0.3), 70, 1.0),
    "arm2-track-e2e": ("dacph/Arm2-v1", dict(method="e2e", task="track", fall="terminate",
                                             episode_seconds=0.3), 70, 1.0),
    "arm2-track-dac": ("dacph/Arm2-v1", dict(task="track", episode_seconds=0.2,
                                             target_range=(0.3, 0.6)), 45, 0.5),
    "chain3-momentum": ("dacph/ArmN-v1", dict(n_links=3, lhs="momentum", friction={"bias": 0.05},
                                              episode_seconds=0.2), 45, 1.0),
    "chain4-residual": ("dacph/ArmN-v1", dict(n_links=4, method="residual", residual_scale=0.3,
                                              episode_seconds=0.15), 35, 1.0),
    # the registry's designs (the combinations every protocol runs)
    **{f"task:{name}": (name, {}, 60, 0.3) for name in TASKS},
    **{f"task:{name}:training": (name, {"_training": True}, 40, 0.3)
       for name in ("pendulum-hard", "arm2-reach", "cartpole-hard")},
    # the evaluation disturbances, alone and together
    "pendulum-obs_noise": ("dacph/Pendulum-v1", dict(obs_noise=(0.02, 0.2), episode_seconds=0.6), 40, 0.5),
    "pendulum-torque_noise": ("dacph/Pendulum-v1", dict(torque_noise=0.3, episode_seconds=0.6), 40, 0.5),
    "pendulum-delay": ("dacph/Pendulum-v1", dict(delay=2, episode_seconds=0.6), 40, 0.5),
    "pendulum-impulse": ("dacph/Pendulum-v1", dict(impulse=(3.0, 0.15), episode_seconds=0.6), 40, 0.5),
    "pendulum-disturbed": ("dacph/Pendulum-v1", dict(method="residual", integrator=True,
                                                     episode_seconds=0.6, **_DIST), 50, 4.0),
    "cartpole-disturbed": ("dacph/CartPole-v1", dict(delay=2, impulse=(3.0, 0.06), torque_noise=0.5,
                                                     obs_noise=0.01, episode_seconds=0.4), 50, 4.0),
    "arm2-disturbed": ("dacph/Arm2-v1", dict(method="e2e", task="track", fall="terminate",
                                             obs_noise=(0.01, 0.1), delay=1, impulse=(2.0, 0.05),
                                             episode_seconds=0.3), 50, 1.0),
    # randomization
    "pendulum-randomize": ("dacph/Pendulum-v1", dict(randomize={"coulomb": (0.0, 0.5),
                                                                "gear_error": (-0.3, 0.0)},
                                                     episode_seconds=0.5), 50, 4.0),
    "arm2-randomize": ("dacph/Arm2-v1", dict(method="e2e", task="track", fall="terminate",
                                             episode_seconds=0.3,
                                             randomize={"viscous": (0.0, 0.3), "coulomb": (0.0, 0.2),
                                                        "actuator_lag": (0.0, 0.02),
                                                        "gear_error": (-0.1, 0.1), "bias": (0.0, 0.1)}),
                       50, 1.0),
    # the controller-side features
    "pendulum-observer": ("dacph/Pendulum-v1", dict(observe="q", episode_seconds=0.6), 40, 4.0),
    "arm2-observer": ("dacph/Arm2-v1", dict(observe="q", observer_pole=0.3, episode_seconds=0.2), 40, 0.5),
    "pendulum-hard-observer": ("pendulum-hard", dict(observe="q"), 40, 0.5),
    "pendulum-observer-noise-delay": ("dacph/Pendulum-v1", dict(observe="q", obs_noise=(0.01, 0.0),
                                                                delay=1, episode_seconds=0.5), 40, 0.5),
    "pendulum-excitation": ("dacph/Pendulum-v1", dict(excitation=_EXC, episode_seconds=0.6), 40, 0.5),
    "pendulum-hard-excitation-pe": ("pendulum-hard", dict(excitation=_EXC, pe_weight=0.01,
                                                          _training=True), 40, 0.5),
    "pendulum-excitation-prbs": ("dacph/Pendulum-v1", dict(
        excitation={"amplitude": 1.0, "kind": "prbs", "band": [0.2, 2.0]}, pe_weight=0.05,
        pe_window=0.5, episode_seconds=0.6), 40, 0.5),
    "pendulum-shield": ("dacph/Pendulum-v1", dict(shield="cbf", episode_seconds=1.0), 60, 4.0),
    "arm2-shield": ("dacph/Arm2-v1", dict(shield="cbf", shield_limit=0.6, episode_seconds=0.2), 40, 1.0),
    "pendulum-shield-excitation": ("dacph/Pendulum-v1", dict(shield="cbf", excitation=_EXC,
                                                             episode_seconds=0.6), 40, 1.0),
    "pendulum-mass": ("dacph/Pendulum-v1", dict(mass_scale=1.5, episode_seconds=0.6), 40, 0.5),
    "pendulum-adaptive": ("dacph/Pendulum-v1", dict(mass_scale=1.5, adaptive=True,
                                                    episode_seconds=0.6), 50, 4.0),
    "arm2-adaptive-ct": ("dacph/Arm2-v1", dict(lhs="computed_torque", mass_scale=[1.3, 0.8],
                                               adaptive=True, adaptation_gain=10.0,
                                               episode_seconds=0.2), 40, 0.5),
    "pendulum-schedule": ("dacph/Pendulum-v1", dict(gain_schedule=_SCHEDULE, episode_seconds=0.6), 40, 4.0),
    "pendulum-schedule-residual": ("dacph/Pendulum-v1", dict(method="residual", gain_schedule=_SCHEDULE,
                                                             switch_penalty=0.5,
                                                             episode_seconds=0.5), 40, 0.5),
    "pendulum-adaptive-schedule": ("dacph/Pendulum-v1", dict(mass_scale=1.2, adaptive=True,
                                                             gain_schedule=_SCHEDULE,
                                                             episode_seconds=0.5), 40, 0.5),
    # the energy ledger: with Coulomb friction and the impulse's external work; a swing-up
    "pendulum-energy": ("dacph/Pendulum-v1", dict(energy=True, friction={"coulomb": 0.3},
                                                  impulse=(2.0, 0.2), episode_seconds=0.6), 40, 1.0),
    "cartpole-swingup-hard-energy": ("cartpole-swingup-hard", dict(energy=True, method="e2e",
                                                                   episode_seconds=0.5), 40, 0.3),
    "pendulum-everything": ("dacph/Pendulum-v1", dict(observe="q", excitation=_EXC, pe_weight=0.01,
                                                      shield="cbf", mass_scale=1.2, adaptive=True,
                                                      gain_schedule=_SCHEDULE, **_DIST,
                                                      randomize={"coulomb": (0.0, 0.3)},
                                                      episode_seconds=0.5), 50, 4.0),
}


def make_env(target: str, kwargs: dict):
    """The single env of a configuration: a Gymnasium id, or a registry task's design
    (``_training``: its training design) with the keywords on top."""
    kwargs = dict(kwargs)
    training = kwargs.pop("_training", False)
    kwargs.pop("_reset", None)
    if target in TASKS:
        spec = TASKS[target]
        return gym.make(spec.env_id, **spec.env_kwargs(kwargs, training=training)).unwrapped
    return gym.make(target, **kwargs).unwrapped


def _flat(info: dict) -> dict:
    out = {}
    for k, v in info.items():
        if isinstance(v, dict):  # reward_terms, energy
            out.update({f"{k}.{t}": x for t, x in v.items()})
        else:
            out[k] = v
    return out


def run(name: str, actions=None):
    """:func:`rollout` of configuration ``name`` (stored ``actions`` replayed if given)."""
    target, kwargs, steps, noise = CONFIGS[name]
    return rollout(make_env(target, kwargs), steps, noise, actions=actions,
                   first_options=kwargs.get("_reset"))


def rollout(env, steps: int, noise: float, *, seed: int = 3, actions=None, first_options=None):
    """(actions, records): each record is (kind, obs, reward, terminated, truncated, flat info),
    kind 0 for a reset and 1 for a step. ``actions`` replays stored ones; otherwise they are
    drawn: the LHS input plus noise, and a random pick for a gain schedule."""
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    obs, info = env.reset(seed=seed, options=first_options)
    records = [(0, obs, 0.0, False, False, _flat(info))]
    resets, drawn = 1, []
    for t in range(steps):
        if actions is None:
            a = np.asarray(info["next_u_lhs"], float)
            if a.size < low.size:  # the gain schedule's pick
                a = np.append(a, 0.0)
            a = a + noise * rng.normal(size=low.shape) * (high - low) / 4
            if a.size > info["next_u_lhs"].size:
                a[-1] = rng.uniform(-1.0, 1.0)
            a = np.clip(a, low, high).astype(np.float32)
        else:
            a = actions[t]
        drawn.append(a)
        obs, r, te, tr, info = env.step(a)
        records.append((1, obs, r, te, tr, _flat(info)))
        if te or tr:
            options = None
            if resets == 1:  # the second episode from a given state
                options = {"qpos": info["qpos"] * 0.5, "qvel": info["qvel"] * 0.1}
            obs, info = env.reset(options=options)
            records.append((0, obs, 0.0, False, False, _flat(info)))
            resets += 1
    return np.array(drawn), records


def pack(actions, records) -> dict[str, np.ndarray]:
    """The arrays of one configuration (module docstring)."""
    out = {"actions": actions,
           "kind": np.array([r[0] for r in records], np.int8),
           "obs": np.array([r[1] for r in records], np.float64),
           "reward": np.array([r[2] for r in records], float),
           "terminated": np.array([r[3] for r in records], bool),
           "truncated": np.array([r[4] for r in records], bool)}
    keys = sorted({k for r in records for k in r[5]})
    types = {}
    for k in keys:
        present = np.array([k in r[5] for r in records])
        vals = [np.ravel(np.asarray(r[5][k], float)) for r in records if k in r[5]]
        size = max(v.size for v in vals)
        arr = np.full((len(records), size), np.nan)
        arr[present] = [v if v.size == size else np.full(size, np.nan) for v in vals]
        if k in UNTIMED:
            arr[:] = np.nan
        out[f"info/{k}"], out[f"mask/{k}"] = arr, present
        types[k] = sorted({type(r[5][k]).__name__ + (f":{r[5][k].dtype}" if hasattr(r[5][k], "dtype")
                                                      else "") for r in records if k in r[5]})
    out["types"] = np.array(json.dumps(types))
    return out


def main(new_only: bool = False) -> None:
    """Record every configuration; ``new_only``: keep the file's and record those it lacks."""
    arrays = {}
    if new_only:
        with np.load(HERE / "golden.npz") as old:
            arrays = {k: old[k] for k in old.files}
    have = {k.split("|", 1)[0] for k in arrays}
    for name, (target, kwargs, steps, noise) in CONFIGS.items():
        if name in have:
            continue
        actions, records = run(name)
        ends = sum(r[3] or r[4] for r in records)
        falls = sum(r[3] for r in records)
        print(f"{name}: {len(records)} records, {ends} ends ({falls} terminations)")
        arrays.update({f"{name}|{k}": v for k, v in pack(actions, records).items()})
    np.savez_compressed(HERE / "golden.npz", **arrays)
    print(f"wrote {HERE / 'golden.npz'} ({(HERE / 'golden.npz').stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main(new_only="--new" in sys.argv[1:])
