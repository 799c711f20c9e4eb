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


def _replay(twins, controls, substeps: int) -> float:
    """Seconds to run ``controls`` (steps x plants x nu) through bare mj_step on the twins."""
    step = mujoco.mj_step
    t0 = time.perf_counter()
    for u in controls:
        for (m, d, ctrl), u_i in zip(twins, u):  # ctrl: a view made once, as a lean loop would
            ctrl[:] = u_i
            step(m, d, nstep=substeps)
    return time.perf_counter() - t0


def _timed_against_raw(name, plants, run_block, *, blocks: int, block_steps: int, per: int) -> dict:
    """Alternate a block of the timed steps with bare mj_step replaying the same simulation.

    ``run_block(k)`` runs k steps and returns the inputs it applied (k x plants x nu). Before
    each block, a twin MjData of every plant copies that plant's state, so the raw block replays
    the same states and inputs (the same trajectory up to an episode reset inside the block)
    with mj_step(nstep=substeps) and a ctrl write per plant: what bare MuJoCo needs for the same
    simulation. The 10th percentile of each side's per-step block times is reported (the least
    disturbed blocks), with the median of the paired block ratios; times are per plant.
    """
    twins = [(p.model, d, d.ctrl) for p in plants for d in (mujoco.MjData(p.model),)]
    sub = plants[0].substeps
    t_env, t_raw = [], []
    for _ in range(blocks + 2):  # 2 warm-up blocks
        for p, (m, d, _) in zip(plants, twins):
            mujoco.mj_copyData(d, m, p.data)
        t0 = time.perf_counter()
        controls = run_block(block_steps)
        t1 = time.perf_counter()
        t_raw.append(_replay(twins, controls, sub) / block_steps / per)
        t_env.append((t1 - t0) / block_steps / per)
    env_s, raw_s = np.percentile(t_env[2:], 10), np.percentile(t_raw[2:], 10)
    return {"env": name, "substeps": sub, "env_us": env_s * 1e6, "raw_us": raw_s * 1e6,
            "ratio": env_s / raw_s, "median_block_ratio": float(np.median(np.divide(t_env[2:], t_raw[2:])))}


def env_vs_raw(env_id: str, *, blocks: int = 100, block_steps: int = 40, seed: int = 0) -> dict:
    """env.step (``gymnasium.make``, wrappers included) against bare mj_step on the same
    simulation (:func:`_timed_against_raw`). The env is driven by its LHS input
    (``info["next_u_lhs"]``), so episodes run to their time limit instead of falling; a block
    that contains an env reset counts against the env."""
    env = gym.make(env_id)
    state = {"info": env.reset(seed=seed)[1]}

    def run_block(k):
        us = []
        for _ in range(k):
            _, _, term, trunc, info = env.step(state["info"]["next_u_lhs"])
            us.append(info["u"][None])
            state["info"] = env.reset()[1] if term or trunc else info
        return us

    return _timed_against_raw(env_id, [env.unwrapped.plant], run_block, blocks=blocks,
                              block_steps=block_steps, per=1)


def vector_vs_raw(env_id: str, num_envs: int = 64, *, blocks: int = 100, block_steps: int = 2,
                  seed: int = 0) -> dict:
    """The vector env's step (``gymnasium.make_vec``) per sub-environment, against bare mj_step
    replaying the same simulation on a twin of every sub-environment's plant, looped in Python
    (the cheapest way to step N plants one period on one thread)."""
    env = gym.make_vec(env_id, num_envs=num_envs)
    state = {"info": env.reset(seed=seed)[1]}

    def run_block(k):
        us = []
        for _ in range(k):
            _, _, _, _, state["info"] = env.step(state["info"]["next_u_lhs"])
            us.append(state["info"]["u"])
        return us

    return _timed_against_raw(f"{env_id} x{num_envs}", env.unwrapped.plants.plants, run_block,
                              blocks=blocks, block_steps=block_steps, per=num_envs)


def minimal_step_vs_raw(env_id: str, *, blocks: int = 100, block_steps: int = 20) -> dict:
    """The least a Python step can do for the DAC contract, against bare mj_step: no env.

    Hand-inlined, on the env's own model: set ctrl, MuJoCo's step split (mj_forward,
    mj_checkAcc, the integrator, mj_step for the other substeps) to read qacc for the port,
    three RNEA passes (port, momentum, a computed-torque Pi_c), B^+ Pi_c clipped, the float32
    observation and a three-term reward. No info, no oracle, no checks: a lower bound on what
    any single-env implementation of the env's step costs."""
    import pinocchio as pin

    env = gym.make(env_id).unwrapped
    plant, ph = env.plant, env.ph
    m, d = plant.model, plant.data
    sub, n = plant.substeps, ph.n
    env.reset(seed=0)
    ph.momentum(d.qpos, d.qvel)  # builds the gravity-free model
    pm, pd, wm, wd = ph.model, ph.data, ph._weightless, ph._weightless_data
    zero, Kp, Kd = np.zeros(n), -16.0 * np.eye(n), -8.0 * np.eye(n)
    Bp, lo, hi = ph.actuation.B_pinv, ph.actuation.u_low, ph.actuation.u_high
    q_d = np.zeros(n)
    state = {"u": np.zeros(m.nu), "q": d.qpos.copy(), "v": d.qvel.copy()}
    forward, check_acc, step, rk4 = mujoco.mj_forward, mujoco.mj_checkAcc, mujoco.mj_step, mujoco.mj_RungeKutta

    def minimal():
        d.ctrl[:] = state["u"]
        forward(m, d)
        check_acc(m, d)
        qacc = d.qacc.copy()
        rk4(m, d, 4)
        step(m, d, sub - 1)
        q, v = d.qpos.copy(), d.qvel.copy()
        pin.rnea(pm, pd, state["q"], state["v"], qacc)  # the measured port
        p = pin.rnea(wm, wd, q, zero, v)
        e = q - q_d
        pi_c = pin.rnea(pm, pd, q, v, Kp @ e + Kd @ v)
        applied = state["u"]
        state["u"] = u = np.minimum(np.maximum(Bp @ pi_c, lo), hi)
        np.concatenate((q, p, pi_c), dtype=np.float32)
        state["q"], state["v"] = q, v
        return applied, -(e @ e + 0.1 * (p @ p) + 0.01 * (u @ u))

    def run_block(k):
        us = [minimal()[0][None] for _ in range(k)]
        if not np.isfinite(d.qpos).all() or np.abs(d.qpos).max() > 10:
            env.reset(seed=0)
            state.update(u=np.zeros(m.nu), q=d.qpos.copy(), v=d.qvel.copy())
        return us

    return _timed_against_raw(f"{env_id} floor", [plant], run_block, blocks=blocks,
                              block_steps=block_steps, per=1)


STEP_TARGET = 1.10  # the target: env.step within 10 % of raw mj_step with the same substeps


def step_time_table() -> Table:
    """Single env, the floor of any single env, and the vector env per sub-environment."""
    t = Table(title=f"env step vs raw mj_step, same model and substeps (target <= {STEP_TARGET:.2f}x)",
              caption="single: gymnasium.make, one env.step.  floor: the least Python a single-env "
                      "step needs (minimal_step_vs_raw).  vector xN: gymnasium.make_vec, one step of N "
                      "envs / N.  raw: bare mj_step replaying the same states and inputs.  Times: 10th "
                      "percentile of alternating blocks; the target is judged on the median of the "
                      "paired block ratios (adjacent blocks see the same machine load).")
    for col in ("env", "form", "substeps", "step (us)", "raw mj_step (us)", "p10 ratio",
                "paired median ratio", "target"):
        t.add_column(col, justify="left" if col in ("env", "form") else "right")
    ids = ("dacph/Pendulum-v1", "dacph/Arm2-v1")
    rows = [("single", env_vs_raw(i)) for i in ids]
    rows += [("floor", minimal_step_vs_raw(i)) for i in ids]
    rows += [(f"vector x{n}", vector_vs_raw(i, n)) for i, n in
             ((ids[0], 16), (ids[0], 64), (ids[1], 16), (ids[1], 64), (ids[1], 256))]
    for form, r in rows:
        env_id = r["env"].split()[0]
        t.add_row(env_id, form, str(r["substeps"]), f"{r['env_us']:.1f}", f"{r['raw_us']:.1f}",
                  f"{r['ratio']:.3f}x", f"{r['median_block_ratio']:.3f}x",
                  "met" if r["median_block_ratio"] <= STEP_TARGET else "missed")
    return t


def main(step_time_only: bool = False) -> None:
    c = Console(width=max(Console().width, 120))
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
