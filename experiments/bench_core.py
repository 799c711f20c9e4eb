"""Numbers behind the foundation and environment layers, printed as one table.

    python -m experiments.bench_core      (or: dacph bench-core)

Parity of Pinocchio with MuJoCo, energy drift, port error, identified decay rates, the zero-
order-hold effect at the paper's Ts, the cost of one LHS evaluation against one mj_step, and the
environment step time against raw mj_step with the same substeps.
"""
from __future__ import annotations

import time

import gymnasium as gym
import mujoco
import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.linalg import logm

import dacph
from assets import Arm2, CartPole, Pendulum
import envs  # noqa: F401  (registers the dacph/ ids)
from envs.env import DACEnv
from envs.models import chain_path
from envs.plant import MujocoPlant


def parity_error() -> float:
    worst = 0.0
    paths = [Pendulum.path, CartPole.path, Arm2.path] + [chain_path(n) for n in range(2, 11)]
    rng = np.random.default_rng(0)
    for path in paths:
        ph = dacph.MechanicalPH.from_mjcf(path)
        m = mujoco.MjModel.from_xml_path(str(path))
        d = mujoco.MjData(m)
        for _ in range(50):
            d.qpos[:], d.qvel[:] = rng.uniform(-np.pi, np.pi, m.nq), rng.uniform(-3, 3, m.nv)
            mujoco.mj_forward(m, d)
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)
            worst = max(worst, np.abs(ph.mass_matrix(d.qpos) - M).max(),
                        np.abs(ph.bias(d.qpos, d.qvel) - d.qfrc_bias).max())
    return worst


def energy_drift(path, q0) -> float:
    ph = dacph.MechanicalPH.from_mjcf(path)
    m = mujoco.MjModel.from_xml_path(str(path))
    m.dof_damping[:] = 0
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    H0 = ph.hamiltonian(d.qpos, np.zeros(m.nv))
    worst = 0.0
    for _ in range(1000):
        mujoco.mj_step(m, d, nstep=10)
        worst = max(worst, abs(ph.hamiltonian(d.qpos, ph.momentum(d.qpos, d.qvel)) - H0))
    return worst / abs(H0)


def port_error(viscous: float) -> float:
    ph = dacph.MechanicalPH.from_mjcf(Arm2.path)
    plant = MujocoPlant(Arm2.path, control_period=0.01, friction=dacph.Friction(viscous=viscous))
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(50):
        plant.reset(rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2))
        u = plant.apply(rng.uniform(-10, 10, 2))
        pi = ph.measured_port(plant.q, plant.qdot, plant.qddot)
        worst = max(worst, np.abs(pi - (ph.B @ u - viscous * plant.qdot)).max())
    return worst


def pendulum_rollout(gains, Ts, seconds, q0=0.215):
    env = DACEnv("pendulum", gains=gains, control_period=Ts, episode_seconds=seconds)
    _, info = env.reset(seed=0, options={"qpos": [q0], "qvel": [0.0]})
    xs = [info["x"]]
    for _ in range(env.max_steps):
        _, _, _, _, info = env.step(info["next_u_oracle"])
        xs.append(info["x"])
    xs = np.array(xs)
    A_d = np.linalg.lstsq(xs[:-1], xs[1:], rcond=None)[0].T
    eig = np.linalg.eigvals(logm(A_d)) / Ts
    return xs, eig[np.argsort(eig.real)]


def time_call(fn, n=2000) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def lhs_vs_mj_step(path, lhs_factory):
    ph = dacph.MechanicalPH.from_mjcf(path)
    lhs = lhs_factory(ph)
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    q, p = rng.uniform(-0.5, 0.5, ph.n), rng.uniform(-0.5, 0.5, ph.n)
    ref = dacph.Reference.hold(np.zeros(ph.n))
    return time_call(lambda: lhs.pi_c(q, p, ref)), time_call(lambda: mujoco.mj_step(m, d))


def env_vs_raw(env_id: str, *, blocks: int = 100, block_steps: int = 40, seed: int = 0) -> dict:
    """env.step against raw ``mj_step(nstep=substeps)`` on a twin of the env's own MuJoCo model.

    The env (made by ``gymnasium.make``, wrappers included) is driven by its LHS input
    (``info["next_u_lhs"]``) so that episodes run to their time limit instead of falling.
    Blocks of ``block_steps`` env steps alternate with blocks of raw steps, so both see the same
    machine load; the 10th percentile of the per-step block times is reported for each (the
    least-disturbed blocks; a block that contains an env reset counts against the env).
    """
    env = gym.make(env_id)
    _, info = env.reset(seed=seed)
    plant = env.unwrapped.plant
    m = plant.model
    d = mujoco.MjData(m)
    d.qpos[:] = plant.q
    sub = plant.substeps
    t_env, t_raw = [], []
    for _ in range(blocks + 2):
        t0 = time.perf_counter()
        for _ in range(block_steps):
            _, _, term, trunc, info = env.step(info["next_u_lhs"])
            if term or trunc:
                _, info = env.reset()
        t1 = time.perf_counter()
        for _ in range(block_steps):
            mujoco.mj_step(m, d, nstep=sub)
        t2 = time.perf_counter()
        t_env.append((t1 - t0) / block_steps)
        t_raw.append((t2 - t1) / block_steps)
    env_s, raw_s = np.percentile(t_env[2:], 10), np.percentile(t_raw[2:], 10)  # 2 warm-up blocks
    return {"env": env_id, "substeps": sub, "env_us": env_s * 1e6, "raw_us": raw_s * 1e6,
            "ratio": env_s / raw_s, "median_block_ratio": float(np.median(np.divide(t_env, t_raw)))}


def vector_vs_raw(env_id: str, num_envs: int = 64, *, blocks: int = 100, block_steps: int = 2,
                  seed: int = 0) -> dict:
    """The vector env's step per sub-environment against raw ``mj_step(nstep=substeps)`` on a
    twin of each sub-environment's model, looped in Python (the cheapest way to step N plants
    one period on one thread). Same driving (LHS input), alternation and percentile as
    :func:`env_vs_raw`; times are per sub-environment."""
    env = gym.make_vec(env_id, num_envs=num_envs)
    _, info = env.reset(seed=seed)
    twins = []
    for plant in env.unwrapped.plants.plants:
        d = mujoco.MjData(plant.model)
        d.qpos[:] = plant.q
        twins.append((plant.model, d))
    sub = env.unwrapped.plants.substeps
    t_env, t_raw = [], []
    for _ in range(blocks + 2):
        t0 = time.perf_counter()
        for _ in range(block_steps):
            _, _, _, _, info = env.step(info["next_u_lhs"])
        t1 = time.perf_counter()
        for _ in range(block_steps):
            for m, d in twins:
                mujoco.mj_step(m, d, nstep=sub)
        t2 = time.perf_counter()
        t_env.append((t1 - t0) / block_steps / num_envs)
        t_raw.append((t2 - t1) / block_steps / num_envs)
    env_s, raw_s = np.percentile(t_env[2:], 10), np.percentile(t_raw[2:], 10)
    return {"env": f"{env_id} x{num_envs} (make_vec)", "substeps": sub, "env_us": env_s * 1e6,
            "raw_us": raw_s * 1e6, "ratio": env_s / raw_s,
            "median_block_ratio": float(np.median(np.divide(t_env, t_raw)))}


STEP_TARGET = 1.10  # issue #3: env.step within 10 % of raw mj_step with the same substeps


def step_time_table() -> Table:
    t = Table(title=f"env.step vs raw mj_step, same model and substeps (target <= {STEP_TARGET:.2f}x)")
    for col in ("env", "substeps", "env.step (us)", "raw mj_step (us)", "ratio", "median block ratio"):
        t.add_column(col, justify="right" if col != "env" else "left")
    rows = [env_vs_raw(env_id) for env_id in ("dacph/Pendulum-v0", "dacph/Arm2-v0")]
    rows += [vector_vs_raw(env_id, num_envs) for env_id, num_envs in
             (("dacph/Pendulum-v0", 16), ("dacph/Pendulum-v0", 64), ("dacph/Arm2-v0", 16),
              ("dacph/Arm2-v0", 64), ("dacph/Arm2-v0", 256))]
    for r in rows:
        t.add_row(r["env"], str(r["substeps"]), f"{r['env_us']:.1f}", f"{r['raw_us']:.1f}",
                  f"{r['ratio']:.3f}x", f"{r['median_block_ratio']:.3f}x")
    return t


def main(step_time_only: bool = False) -> None:
    c = Console()
    if step_time_only:
        c.print(step_time_table())
        return
    t = Table(title="dacph core and environment numbers")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    t.add_row("parity max |M, C qdot + g| Pinocchio - MuJoCo (12 models x 50 states)", f"{parity_error():.2e}")
    t.add_row("energy drift, pendulum, RK4 1 ms, 10 s (relative)", f"{energy_drift(Pendulum.path, [0.5]):.2e}")
    t.add_row("energy drift, arm2, RK4 1 ms, 10 s (relative)", f"{energy_drift(Arm2.path, [0.4, -0.8]):.2e}")
    t.add_row("port error |Pi - B u|, no friction (arm2, N.m)", f"{port_error(0.0):.2e}")
    t.add_row("port error |Pi - (B u - c qdot)|, c = 0.3 (arm2, N.m)", f"{port_error(0.3):.2e}")
    for gains in (dacph.PAPER_GAINS, dacph.PAPER_GAINS_FAST):
        _, eig = pendulum_rollout(gains, 0.001, 4.0)
        t.add_row(f"identified eigenvalues, oracle, Ts = 1 ms, gains {gains}", np.array2string(eig, precision=4))
        xs, eig = pendulum_rollout(gains, 0.05, 10.0)
        t.add_row(f"identified eigenvalues, oracle, Ts = 50 ms, gains {gains}", np.array2string(eig, precision=4))
    xs, _ = pendulum_rollout(dacph.PAPER_GAINS, 0.05, 10.0)
    xs_c, _ = pendulum_rollout(dacph.PAPER_GAINS, 0.001, 10.0)
    t.add_row("q(10 s) from 0.215 rad: continuous law expm(K_s t)", f"{0.215 * (2 * np.exp(-5) - np.exp(-10)):+.3e}")
    t.add_row("q(10 s) from 0.215 rad: oracle at Ts = 1 ms", f"{xs_c[-1, 0]:+.3e}")
    t.add_row("q(10 s) from 0.215 rad: oracle at Ts = 50 ms (paper)", f"{xs[-1, 0]:+.3e}")
    for name, path, factory in (
        ("pendulum, momentum law", Pendulum.path, lambda ph: dacph.MomentumLHS(ph, *dacph.PAPER_GAINS)),
        ("chain n=10, computed torque", chain_path(10), lambda ph: dacph.ComputedTorqueLHS(ph, -16, -8)),
        ("chain n=10, momentum law", chain_path(10), lambda ph: dacph.MomentumLHS(ph, -4, -4)),
    ):
        t_lhs, t_step = lhs_vs_mj_step(path, factory)
        t.add_row(f"one LHS evaluation vs one mj_step (RK4), {name}",
                  f"{t_lhs * 1e6:.1f} us vs {t_step * 1e6:.1f} us")
    c.print(t)
    c.print(step_time_table())


if __name__ == "__main__":
    import sys

    main(step_time_only="--step-time-only" in sys.argv)
