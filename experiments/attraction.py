"""``dacph attraction``: the empirical region of attraction of each policy on a task.

Every policy runs one episode (the task's length) from each state of a grid of initial states,
all of them as one batch on the vector env (reset options ``qpos``/``qvel`` per row). The grid
(:func:`grid_spec`) spans the pole's angle and its velocity, everything else at rest at 0 (the
cart at the rail's centre):

- the swing-up tasks: angle in [-pi, pi] (upright at 0, hanging at +-pi), velocity in
  [-6, 6] rad/s;
- the balancing tasks (pendulum, cart-pole): angle within the pole's fall limit, velocity in
  [-3, 3] rad/s.

An episode **reaches** the target when it runs to its end (no fall, no rail end) and the
pole stays within ``UPRIGHT_BAND`` (0.2 rad, the swing-up tasks' upright band,
``experiments.evaluate.swingup_metrics``) of upright over the episode's last ``HOLD_S``
(1 s). The region of attraction's share is the fraction of the grid's states that reach it.
Policies: the baselines named in ``--methods`` (lhs, oracle) and the trained runs of
``--runs``. Writes ``attraction.csv`` (one row per policy: its share), ``grid.csv`` (one row
per policy and state: reached or not), ``summary.json`` and ``figures/attraction.png`` (one
panel per policy, the grid coloured by success) into ``--out``. The arms have no such grid
(their targets vary) and are refused.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from experiments import evaluate as ev
from experiments import rundirs as rd
from experiments.files import atomic_write_text, write_csv, write_json

#: the band around upright an episode must keep the pole in over its last HOLD_S (rad)
UPRIGHT_BAND = ev.UPRIGHT_BAND
HOLD_S = 1.0
GRID_POINTS = 21


def grid_spec(task: str) -> dict[str, Any]:
    """The task's grid: the pole's dof index, the angle and velocity ranges (module
    docstring)."""
    env = ev.make_env(task, "oracle").unwrapped
    if env.system not in ("pendulum", "cartpole"):
        raise ValueError(f"attraction's grid spans a pole's angle and velocity: it applies to the "
                         f"pendulum and cart-pole tasks, got {task!r} (the {env.system})")
    pole = env.n - 1
    if getattr(env.task, "TASK", None) == "swingup":
        return {"pole": pole, "angle": (-math.pi, math.pi), "velocity": (-6.0, 6.0)}
    limit = float(np.atleast_1d(env.task.fall_limit)[pole])
    return {"pole": pole, "angle": (-limit, limit), "velocity": (-3.0, 3.0)}


def grid_states(task: str, points: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(angles, velocities, qpos [K, n], qvel [K, n]) of the ``points`` x ``points`` grid,
    angle-major (state k = (angles[k // points], velocities[k % points]))."""
    spec = grid_spec(task)
    n = ev.make_env(task, "oracle").unwrapped.n
    angles = np.linspace(*spec["angle"], points)
    vels = np.linspace(*spec["velocity"], points)
    A, V = np.meshgrid(angles, vels, indexing="ij")
    Q, QD = np.zeros((A.size, n)), np.zeros((A.size, n))
    Q[:, spec["pole"]], QD[:, spec["pole"]] = A.ravel(), V.ravel()
    return angles, vels, Q, QD


def reached(env_id: str, env_kwargs: dict[str, Any], policy, qpos: np.ndarray,
            qvel: np.ndarray, *, pole: int) -> np.ndarray:
    """Whether each episode from (qpos[k], qvel[k]) reaches the target (module docstring): one
    batch on a vector env of ``env_id`` with ``env_kwargs``."""
    K = len(qpos)
    vec = gym.make_vec(env_id, num_envs=K, **env_kwargs,
                       autoreset_mode=gym.vector.AutoresetMode.DISABLED).unwrapped
    obs, info = vec.reset(seed=ev.eval_seeds(K), options={"qpos": qpos, "qvel": qvel})
    length, ended = np.zeros(K, np.int64), np.zeros(K, bool)
    hold = max(1, int(round(HOLD_S / vec.Ts)))
    recent = np.zeros((hold, K))  # |pole error| of the last `hold` steps of each row
    for _, term, _, info, live in ev.live_steps(vec, policy, obs, info):
        err = np.abs(np.asarray(info["e_q"], float)[:, pole])
        rows = np.flatnonzero(live)
        recent[length[rows] % hold, rows] = err[rows]
        length += live
        ended |= live & term
    vec.close()
    full = (length == vec.max_steps) & ~ended
    return full & (recent < UPRIGHT_BAND).all(axis=0)


@dataclass(frozen=True)
class AttractionConfig:
    """``dacph attraction``: each policy's share of a grid of initial states from which it
    reaches the target (the empirical region of attraction)."""

    task: str = "pendulum-swingup"
    """The task (pendulum and cart-pole tasks: balancing and swing-up)."""
    methods: tuple[str, ...] = ("lhs", "oracle")
    """Baselines to run (lhs, oracle)."""
    runs: tuple[Path, ...] = ()
    """Trained run directories of the task to run too (their final policy)."""
    points: int = GRID_POINTS
    """Grid points per axis (angle and velocity): points^2 initial states."""
    out: Path = Path("runs/attraction")
    """Output folder: attraction.csv, grid.csv, summary.json, figures/attraction.png."""

    def validate(self) -> None:
        ev.check_task(self.task)
        grid_spec(self.task)
        bad = [m for m in self.methods if m not in ev.BASELINE_METHODS]
        if bad:
            raise ValueError(f"--methods takes the baselines {ev.BASELINE_METHODS}, got {bad} "
                             "(trained policies: --runs RUN_DIR ...)")
        if not self.methods and not self.runs:
            raise ValueError("give --methods or --runs (no policy to run)")
        if isinstance(self.points, bool) or not isinstance(self.points, int) or not (
                2 <= self.points <= 101):
            raise ValueError(f"--points must be a whole number in [2, 101], got {self.points!r}")
        for run in self.runs:
            task = rd.read_config(rd.require_run_dir(Path(run)))["task"]
            if task != self.task:
                raise ValueError(f"--runs {run}: a run of {task!r}, not of --task {self.task!r}")


def _policies(cfg: AttractionConfig) -> list[tuple[str, str, dict[str, Any], Any]]:
    """(label, method, env keywords, policy) of every policy to run."""
    from agents import make_baseline  # noqa: PLC0415
    from experiments.protocols.evaluate import load_run_policy  # noqa: PLC0415
    from experiments.protocols.train import TrainConfig  # noqa: PLC0415

    out = [(m, m, {}, make_baseline(m)) for m in cfg.methods]
    for run in cfg.runs:
        tc = TrainConfig.from_dict(rd.read_config(Path(run)))
        policy, _ = load_run_policy(Path(run))
        out.append((f"{tc.method} seed {tc.seed}", tc.method, tc.env_kwargs(), policy))
    return out


def run_attraction(cfg: AttractionConfig) -> Path:
    """Every policy over the grid; writes the files (module docstring), returns attraction.csv."""
    cfg.validate()
    t0 = time.perf_counter()
    spec = grid_spec(cfg.task)
    angles, vels, Q, QD = grid_states(cfg.task, cfg.points)
    env_id = ev.task_table()[cfg.task].env_id
    results, grid_rows = [], []
    for label, method, kw, policy in _policies(cfg):
        env_kwargs = ev.resolved_env_kwargs(cfg.task, method, {k: v for k, v in kw.items()
                                                               if k != "randomize"})
        ok = reached(env_id, env_kwargs, policy, Q, QD, pole=spec["pole"])
        results.append({"task": cfg.task, "policy": label, "share": float(ok.mean()),
                        "reached": int(ok.sum()), "states": len(ok)})
        grid_rows += [{"policy": label, "angle": float(q[spec["pole"]]),
                       "velocity": float(qd[spec["pole"]]), "reached": bool(r)}
                      for q, qd, r in zip(Q, QD, ok)]
        results[-1]["_map"] = ok.reshape(len(angles), len(vels))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    start = getattr(ev.make_env(cfg.task, "oracle").unwrapped.task, "hanging_offset", None)
    fig = attraction_figure(cfg.task, angles, vels, results, out / rd.FIGURES / "attraction.png",
                            start=start)
    table = [{k: v for k, v in r.items() if k != "_map"} for r in results]
    write_csv(out / "attraction.csv", table)
    write_csv(out / "grid.csv", grid_rows)
    write_json(out / rd.SUMMARY, {
        "task": cfg.task, "grid": {"points": cfg.points, "angle_rad": list(spec["angle"]),
                                   "velocity_rad_s": list(spec["velocity"]),
                                   "pole_dof": spec["pole"]},
        "reached": {"upright_band_rad": UPRIGHT_BAND, "hold_s": HOLD_S},
        "policies": table, "figure": str(fig), "wall_time_s": time.perf_counter() - t0})
    lines = [f"{r['policy']}: {r['share']:.3f} ({r['reached']} of {r['states']} states)"
             for r in table]
    atomic_write_text(out / "attraction.txt", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return out / "attraction.csv"


def attraction_figure(task: str, angles, vels, results, path: Path, *,
                      start: float | None = None) -> Path:
    """One panel per policy: the grid's states, green where the episode reached the target;
    the target (a star) and, with ``start`` (the swing-up's hanging offset, rad), the task's
    own starting states (black bars at velocity 0 around hanging)."""
    from matplotlib.colors import ListedColormap  # noqa: PLC0415

    from experiments.plots import _pyplot, _save  # noqa: PLC0415

    n = len(results)
    fig, axes = _pyplot().subplots(1, n, figsize=(3.6 * n, 3.4), squeeze=False)
    cmap = ListedColormap(["#d62728", "#2ca02c"])
    da, dv = (angles[1] - angles[0]) / 2, (vels[1] - vels[0]) / 2
    for ax, r in zip(axes[0], results):
        ax.imshow(r["_map"].T.astype(float), origin="lower", cmap=cmap, vmin=0, vmax=1,
                  aspect="auto", interpolation="nearest",
                  extent=(angles[0] - da, angles[-1] + da, vels[0] - dv, vels[-1] + dv))
        ax.plot([0.0], [0.0], marker="*", color="white", mec="black", ms=9, ls="none")
        if start is not None:  # the task's own starting states (hanging, at rest)
            for a, b in ((-np.pi, -np.pi + start), (np.pi - start, np.pi)):
                ax.plot([a, b], [0.0, 0.0], color="black", lw=3, solid_capstyle="butt")
        ax.set_title(f"{r['policy']}: {100 * r['share']:.0f} % reach", fontsize=9)
        ax.set_xlabel("pole angle (rad, upright 0)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("pole velocity (rad/s)", fontsize=8)
    fig.suptitle(f"{task}: region of attraction (green: within {UPRIGHT_BAND:g} rad of upright "
                 f"over the last {HOLD_S:g} s; star: the target"
                 + ("; black: the task's starting states" if start is not None else "") + ")",
                 fontsize=9)
    fig.tight_layout()
    return _save(fig, path)
