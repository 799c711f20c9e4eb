"""bench-core's step-time measurement: its raw side replays the env's own simulation, and every
row runs (tiny budgets; no timing is asserted)."""
import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401
from experiments import bench_core


def test_raw_replay_is_the_envs_own_trajectory():
    for make, plants_of in ((lambda: gym.make("dacph/Arm2-v1"), lambda e: [e.unwrapped.plant]),
                            (lambda: gym.make_vec("dacph/Arm2-v1", num_envs=3),
                             lambda e: e.unwrapped.plants.plants)):
        env = make()
        _, info = env.reset(seed=4)
        plants = plants_of(env)
        twins = [(p.model, d, d.ctrl) for p in plants for d in (mujoco.MjData(p.model),)]
        for p, (m, d, _) in zip(plants, twins):
            mujoco.mj_copyData(d, m, p.data)
        controls = []
        for _ in range(5):
            _, _, _, _, info = env.step(info["next_u_lhs"])
            controls.append(np.reshape(info["u"], (len(plants), -1)))
        bench_core._replay(twins, controls, plants[0].substeps)
        for p, (_, d, _) in zip(plants, twins):
            np.testing.assert_array_equal(d.qpos, p.data.qpos)
            np.testing.assert_array_equal(d.qvel, p.data.qvel)


def test_every_step_time_row_runs():
    rows = [bench_core.env_vs_raw("dacph/Pendulum-v1", blocks=2, block_steps=3),
            bench_core.minimal_step_vs_raw("dacph/Arm2-v1", blocks=2, block_steps=3),
            bench_core.vector_vs_raw("dacph/Arm2-v1", 3, blocks=2, block_steps=2)]
    assert [r["substeps"] for r in rows] == [50, 10, 10]
    for r in rows:
        assert np.isfinite([r["env_us"], r["raw_us"], r["ratio"], r["median_block_ratio"]]).all()
        assert r["env_us"] > 0 and r["raw_us"] > 0
