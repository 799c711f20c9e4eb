"""Numbers behind the foundation and environment layers, printed as one table.

    python -m experiments.bench_core      (or: dacph bench-core)

Parity of Pinocchio with MuJoCo, energy drift, port error, identified decay rates, the zero-
order-hold effect at the paper's Ts, the cost of one LHS evaluation against one mj_step, and the
environment step time against raw mj_step with the same substeps.
"""
from __future__ import annotations

import time

import mujoco
import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.linalg import logm

import dacph
from assets import Arm2, CartPole, Pendulum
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


def env_vs_raw(system, n_steps=400):
    env = DACEnv(system)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    m, d = env.plant.model, mujoco.MjData(env.plant.model)
    sub = env.plant.substeps
    d.qpos[:] = env.plant.q

    def raw():
        mujoco.mj_step(m, d, nstep=sub)

    def step():
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset(seed=0)

    t_env, t_raw = [], []
    for _ in range(3):  # interleave to share machine noise
        t_env.append(time_call(step, n_steps))
        t_raw.append(time_call(raw, n_steps))
    return min(t_env), min(t_raw), sub


def main() -> None:
    c = Console()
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
    for system in ("pendulum", "arm2"):
        t_env, t_raw, sub = env_vs_raw(system)
        t.add_row(f"env.step vs raw mj_step x {sub}, {system}",
                  f"{t_env * 1e6:.0f} us vs {t_raw * 1e6:.0f} us = {t_env / t_raw:.3f}x")
    c.print(t)


if __name__ == "__main__":
    main()
