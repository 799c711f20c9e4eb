"""``dacph paper``: regenerate Sec. 4 of the paper (the pendulum) with its parameters.

Trains one DAC policy (SAC on (q, p, Pi_c) -> tau; 45 episodes, the paper's budget), then reuses
that same policy, with no retraining, in the paper's experiments:

  (a) 10 rollouts from q0 ~ U[-pi/4, pi/4], p0 = 0, gains (k21, k2) = (-0.5, -1.5), no integrator;
  (b) the same initial states with the paper's integrator K_I (env keyword ``integrator=True``);
  (c) the same with gains (-2, -5);
  (d) the integrator's effect on Pi_c and tau, side by side, for one initial state;
  (e) the moving-average training return (window 20) with its 95 % confidence band.

The policy observes (q, p, Pi_c). With the integrator on, Pi_c contains K_I z, so the policy it
was trained without sees only a different Pi_c and needs no retraining (paper Sec. 4.3).

Writes into ``out``: ``report.md``, ``summary.json``, ``rollouts.csv``, ``figures/*.png``,
``rollouts/*.rrd`` and the training run ``runs/pendulum__dac__{seed}/``. An existing finished
training run there with the same configuration is reused (an interrupted one is resumed).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents import SACConfig, make_baseline
from dacph import PAPER_GAINS, PAPER_GAINS_FAST
from experiments import evaluate as ev
from experiments import plots
from experiments import rundirs as rd
from experiments import stats
from experiments.checks import check_fields
from experiments.files import atomic_write_text, read_csv, write_csv, write_json
from experiments.protocols.compare import DEFAULT_SAC, QUICK_TRAIN, SAC_REASONS, quick_sac
from experiments.protocols.evaluate import load_run_policy
from experiments.protocols.train import TrainConfig, parse_env_kwargs, train_or_reuse
from experiments.report import (env_description, fall_text, fmt_range, jsonable, md_row,
                                sac_changes)

TASK = "pendulum"
#: what the paper states (Sec. 4), for the report's comparison column
PAPER_EIGENVALUES = {"(-0.5, -1.5)": (-0.5, -1.0), "(-2, -5)": (-0.4384, -4.5616)}
PAPER_PI_C_SHIFT = 1.0  # N.m, "Pi_c increases by around 1 N.m"


@dataclass(frozen=True)
class PaperConfig:
    """``dacph paper``: the paper's Sec. 4 on the pendulum, one DAC policy reused everywhere."""

    out: Path = Path("runs/paper")
    """Output folder (report.md, summary.json, rollouts.csv, figures/, rollouts/, runs/)."""
    quick: bool = False
    """Fewer training episodes and the smaller quick SAC of ``dacph compare --quick``."""
    episodes: int | None = None
    """Training episodes of the DAC policy (None: the paper's 45; 30 with --quick)."""
    seed: int = 0
    """Seed of the training run (network init, exploration, training initial states)."""
    rollouts: int = 10
    """Rollouts per experiment (a), (b), (c) from the fixed evaluation states (the paper: 10)."""
    rollout_seconds: float | None = None
    """Length of the rollouts (a)-(d) in s (None: the episode length of training, 10 s as in the
    paper). Longer rollouts let the integrator loop settle."""
    record: int | None = None
    """Rollouts per experiment saved as Rerun .rrd files (None: all of them)."""
    gains: tuple[float, float] = PAPER_GAINS
    """(k21, k2) of experiments (a), (b) and of training (the paper: -0.5, -1.5)."""
    gains_alt: tuple[float, float] = PAPER_GAINS_FAST
    """(k21, k2) of experiment (c) (the paper: -2, -5)."""
    window: int = 20
    """Moving-average window of the training-return curve (e), in episodes (the paper: 20)."""
    integrator_rollout: int = 0
    """Index of the rollout shown in the integrator-effect figure (d)."""
    env: tuple[str, ...] = ()
    """Extra environment keywords KEY=VALUE for training and every rollout, e.g. ``fall=none``
    or ``episode_seconds=5`` (gains and integrator are set by the experiments)."""
    sac: SACConfig = field(default_factory=lambda: DEFAULT_SAC)
    """SAC hyperparameters (default: SACConfig(), the paper's 256x256 networks; --quick makes
    the networks 64x64, the batch 64 and the updates UTD 1 unless set here, as compare --quick
    does)."""
    policy_run: Path | None = None
    """Use the DAC policy of this finished run directory instead of training one."""
    progress: bool = True
    """Show progress bars."""
    reuse_stale: bool = False
    """Reuse finished runs (and resume interrupted ones) in --out even when they were made by
    other code or under another task design (their provenance.json differs); by default such a
    run is refused with the difference named."""

    def resolved_episodes(self) -> int:
        return self.episodes if self.episodes is not None else (30 if self.quick else 45)

    def resolved_sac(self) -> SACConfig:
        return quick_sac(self.sac) if self.quick else self.sac

    def validate(self) -> None:
        """Every argument checked before anything is written."""
        check_fields(self, {"episodes": 1, "seed": 0, "rollouts": 1, "record": 0,
                            "window": 1, "integrator_rollout": 0})
        if self.integrator_rollout >= self.rollouts:
            raise ValueError(f"--integrator-rollout must be below --rollouts ({self.rollouts}), "
                             f"got {self.integrator_rollout}")
        if self.rollout_seconds is not None and not (
                isinstance(self.rollout_seconds, (int, float)) and math.isfinite(self.rollout_seconds)
                and self.rollout_seconds > 0):
            raise ValueError(f"--rollout-seconds must be a finite number > 0, got "
                             f"{self.rollout_seconds!r}")
        if self.policy_run is not None and not Path(self.policy_run).is_dir():
            raise ValueError(f"--policy-run {self.policy_run}: no such run directory")
        kw = self.env_kwargs()
        for flag, gains in (("--gains", self.gains), ("--gains-alt", self.gains_alt)):
            try:  # the env's own checks: finite, a pair, a Hurwitz closed loop
                ev.make_env("pendulum", "dac", {**kw, "gains": list(gains)}).close()
            except ValueError as e:
                raise ValueError(f"{flag} {tuple(gains)}: {e}") from None

    def env_kwargs(self) -> dict[str, Any]:
        kw = parse_env_kwargs(self.env)
        for k in ("gains", "integrator", "method"):
            if k in kw:
                raise ValueError(f"--env {k}=... is set by the paper's experiments; use "
                                 f"--gains / --gains-alt instead (got {k}={kw[k]!r})")
        return kw


# ---------------------------------------------------------------------------- measurements
def settling_time(t: np.ndarray, y: np.ndarray, frac: float = 0.05) -> float:
    """First time (s) after which |y - y_end| stays within ``frac`` of the largest excursion
    max |y - y_end| (y_end: mean of the last 10 % of samples); nan if it never settles."""
    y = np.asarray(y, float)
    n = max(1, math.ceil(0.1 * y.size))
    dev = np.abs(y - y[-n:].mean())
    band = max(frac * float(dev.max()), 1e-9)
    outside = np.flatnonzero(dev > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] >= y.size - n:
        return math.nan
    return float(t[outside[-1] + 1])


def trace_metrics(tr: plots.Trace) -> dict[str, float]:
    """Per-rollout numbers the paper talks about (end = mean over the last 10 % of the steps)."""
    n = max(1, math.ceil(0.1 * tr.tau.size))
    k = max(1, math.ceil(0.1 * tr.q.size))
    return {
        "q0": float(tr.q[0]),
        "x1_end": float(tr.q[-k:].mean()),
        "x2_end": float(tr.p[-k:].mean()),
        "pi_c_end": float(tr.pi_c[-n:].mean()),
        "tau_end": float(tr.tau[-n:].mean()),
        "tau_star_end": float(tr.tau_star[-n:].mean()),
        "rms_tau_star": float(np.sqrt(np.mean(tr.tau_star ** 2))),
        "x1_settling_s": settling_time(tr.t, tr.q),
        "x2_settling_s": settling_time(tr.t, tr.p),
        "x2_peak_time_s": float(tr.t[int(np.nanargmax(np.abs(tr.p)))]),
    }


def _integral_term_end(tr: plots.Trace, lhs, ph) -> float:
    """K_I,p z at the end (N.m): the part of Pi_c,2 that the integrator supplies, i.e. Pi_c,2
    minus the state-feedback law dH/dq + k21 x1 + k2 x2 at the same (pre-step) states. 0 without
    integrator. The pendulum's target is x = 0, so e_q = q, e_p = p."""
    if lhs.K_Ip is None:
        return 0.0
    q, p = tr.q[:-1], tr.p[:-1]
    law = np.array([float(ph.dH_dq(np.array([a]), np.array([b]))[0] + lhs.K21[0, 0] * a
                          + lhs.K22[0, 0] * b) for a, b in zip(q, p)])
    n = max(1, math.ceil(0.1 * law.size))
    return float(np.mean((tr.pi_c - law)[-n:]))


def _nanmean(values) -> float:
    v = np.asarray(list(values), float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def _scenario(env_kwargs: dict[str, Any], policy, seeds: list[int], name: str
              ) -> dict[str, Any]:
    """Roll ``policy`` (and the oracle, as a reference) out on ``seeds`` in one env variant."""
    env = ev.make_env(TASK, "dac", env_kwargs)
    rolls = ev.evaluate(env, policy, seeds, keep_traces=len(seeds))
    # the oracle's metrics only (no trace): its episodes run as one batch
    oracle = ev.evaluate(ev.make_env(TASK, "oracle", env_kwargs), make_baseline("oracle"), seeds)
    traces = [plots.Trace.from_rollout(r) for r in rolls]
    lhs, ph = env.unwrapped.lhs, env.unwrapped.ph
    rows = []
    for r, tr, o in zip(rolls, traces, oracle):
        rows.append({"experiment": name, "seed": r.seed, **r.metrics, **trace_metrics(tr),
                     "integral_term_end": _integral_term_end(tr, lhs, ph),
                     "oracle_cost": o.metrics["cost"],
                     "oracle_steady_state_error": o.metrics["steady_state_error"]})
    eig = getattr(lhs, "eigenvalues_integrator", None) if lhs.K_Ip is not None else None
    return {"env": env, "rolls": rolls, "oracle": oracle, "traces": traces, "rows": rows,
            "eig_Ks": np.asarray(lhs.eigenvalues), "eig_int": None if eig is None else np.asarray(eig)}


def _mean(rows: list[dict], key: str) -> float:
    return _nanmean(r[key] for r in rows)


def _summary(s: dict[str, Any]) -> dict[str, Any]:
    rows = s["rows"]
    keys = ("cost", "steady_state_error", "rms_u_minus_oracle", "rms_e_pi", "x1_end", "pi_c_end",
            "integral_term_end",
            "tau_end", "tau_star_end", "rms_tau_star", "x1_settling_s", "x2_settling_s",
            "x2_peak_time_s", "oracle_cost", "oracle_steady_state_error")
    out = {k: _mean(rows, k) for k in keys}
    out["abs_x1_end"] = _nanmean(abs(r["x1_end"]) for r in rows)
    out["abs_tau_end"] = _nanmean(abs(r["tau_end"]) for r in rows)
    out["falls"] = int(sum(bool(r["hard_violation"]) for r in rows))
    out["diverged"] = int(sum(bool(r["diverged"]) for r in rows))
    out["tracking_ratio"] = (out["rms_u_minus_oracle"] / out["rms_tau_star"]
                             if out["rms_tau_star"] > 0 else math.nan)
    out["eig_Ks"] = [complex(e) for e in s["eig_Ks"]]
    out["eig_integrator"] = None if s["eig_int"] is None else [complex(e) for e in s["eig_int"]]
    return out


# ---------------------------------------------------------------------------- the command
def run_paper(cfg: PaperConfig) -> Path:
    """Run the paper's experiments into ``cfg.out``; returns the path of ``report.md``."""
    import torch  # noqa: PLC0415

    torch.set_num_threads(1)
    t_start = time.perf_counter()
    cfg.validate()
    with rd.folder_lock(cfg.out, "paper"):  # one protocol a folder (rd.folder_lock)
        return _run_paper(cfg, t_start)


def _run_paper(cfg: PaperConfig, t_start: float) -> Path:
    out = Path(cfg.out)
    (out / rd.FIGURES).mkdir(parents=True, exist_ok=True)
    (out / rd.ROLLOUTS).mkdir(parents=True, exist_ok=True)
    base_kw = cfg.env_kwargs()

    # --- the one DAC policy
    if cfg.policy_run is not None:
        run = rd.require_run_dir(cfg.policy_run)
        tcfg = TrainConfig.from_dict(rd.read_config(run))
        if tcfg.method != "dac" or tcfg.task != TASK:
            raise ValueError(f"--policy-run must be a pendulum dac run, got {tcfg.task}/{tcfg.method}")
    else:
        tcfg = TrainConfig(task=TASK, method="dac", seed=cfg.seed, episodes=cfg.resolved_episodes(),
                           out=out / "runs", name=f"{TASK}__dac__{cfg.seed}",
                           env=tuple(cfg.env) + (f"gains={list(cfg.gains)}",),
                           sac=cfg.resolved_sac(), progress=cfg.progress,
                           reuse_stale=cfg.reuse_stale, select="last",  # the paper's protocol
                           **(QUICK_TRAIN if cfg.quick else {}))
        run = train_or_reuse(tcfg)
    t_train = time.perf_counter() - t_start
    policy, ckpt_episode = load_run_policy(run)
    metrics_rows = read_csv(run / rd.METRICS)

    # --- (a), (b), (c): the same policy, the same initial states
    seeds = ev.eval_seeds(cfg.rollouts)
    if cfg.rollout_seconds is not None:
        base_kw = {**base_kw, "episode_seconds": float(cfg.rollout_seconds)}
    variants = {
        "a_no_integrator": {**base_kw, "gains": list(cfg.gains), "integrator": False},
        "b_integrator": {**base_kw, "gains": list(cfg.gains), "integrator": True},
        "c_gains_alt": {**base_kw, "gains": list(cfg.gains_alt), "integrator": False},
    }
    sc = {name: _scenario(kw, policy, seeds, name) for name, kw in variants.items()}
    summ = {name: _summary(s) for name, s in sc.items()}

    # --- recordings
    n_rec = cfg.rollouts if cfg.record is None else min(cfg.record, cfg.rollouts)
    rrd = []
    if n_rec:
        from experiments.recording import log_training_curve, save_rollout  # noqa: PLC0415

        for name, s in sc.items():
            mj = s["env"].unwrapped.mj_model
            for i, r in enumerate(s["rolls"][:n_rec]):
                rrd.append(save_rollout(out / rd.ROLLOUTS / f"{name}_{i:02d}_seed{r.seed}.rrd", mj,
                                        qpos=r.qpos, times=r.times, infos=r.infos, episode=i,
                                        reset_info=r.reset_info))
        rrd.append(log_training_curve(out / rd.ROLLOUTS / "training_curve.rrd", metrics_rows))

    # --- figures
    figs = _figures(cfg, out, sc, metrics_rows)

    # --- numbers, report
    returns = np.array([float(r["return"]) for r in metrics_rows])
    ma, lo, hi = stats.moving_average_band(returns, cfg.window)
    training = {
        "episodes": len(returns), "window": cfg.window, "return_first": float(returns[0]),
        "return_last": float(returns[-1]), "moving_avg_first": float(ma[0]),
        "moving_avg_last": float(ma[-1]), "moving_avg_best": float(ma.max()),
        "moving_avg_nondecreasing_fraction": stats.monotonic_fraction(ma),
        "moving_avg_monotonic": bool(stats.monotonic_fraction(ma) == 1.0),
        "falls": rd.training_falls(metrics_rows),
        "checkpoint_episode": ckpt_episode,
    }
    ra, rb = sc["a_no_integrator"]["rows"], sc["b_integrator"]["rows"]
    shifts = [b["pi_c_end"] - a["pi_c_end"] for a, b in zip(ra, rb)]
    integrator = {"pi_c_shift_mean": _nanmean(shifts), "pi_c_shift_min": float(np.min(shifts)),
                  "pi_c_shift_max": float(np.max(shifts))}
    summary = {"task": TASK, "train_run": str(run), "train_config": tcfg.to_dict(),
               "env": env_description(variants["a_no_integrator"]), "seeds": seeds,
               "experiments": summ, "integrator": integrator, "training": training,
               "wall_time_s": {"train": t_train, "total": time.perf_counter() - t_start},
               "files": {"figures": [str(p) for p in figs], "rollouts": [str(p) for p in rrd]}}
    write_json(out / "summary.json", jsonable(summary))
    write_csv(out / "rollouts.csv", [r for s in sc.values() for r in s["rows"]])
    report = out / rd.REPORT
    atomic_write_text(report, _report(cfg, tcfg, summary, figs))
    return report


def _figures(cfg: PaperConfig, out: Path, sc: dict, metrics_rows: list[dict]) -> list[Path]:
    fdir = out / rd.FIGURES
    g, ga = tuple(cfg.gains), tuple(cfg.gains_alt)
    figs = [
        plots.rollouts_figure(sc["a_no_integrator"]["traces"], fdir / "a_rollouts_no_integrator.png",
                              title=f"(a) DAC-pH pendulum, {cfg.rollouts} random $q_0$, no integrator, "
                                    f"$(k_{{21}}, k_2)$ = {g}"),
        plots.rollouts_figure(sc["b_integrator"]["traces"], fdir / "b_rollouts_integrator.png",
                              title=f"(b) the same policy with the integrator $K_I$, "
                                    f"$(k_{{21}}, k_2)$ = {g}"),
        plots.gains_figure({f"$(k_{{21}}, k_2)$ = {g}": sc["a_no_integrator"]["traces"],
                            f"$(k_{{21}}, k_2)$ = {ga}": sc["c_gains_alt"]["traces"]},
                           fdir / "c_gains.png", title="(c) effect of the state-feedback gains "
                                                        "(same policy, no retraining)"),
    ]
    i = min(cfg.integrator_rollout, cfg.rollouts - 1)
    figs.append(plots.integrator_figure(
        sc["a_no_integrator"]["traces"][i], sc["b_integrator"]["traces"][i],
        fdir / "d_integrator_effect.png",
        title=f"(d) effect of the LHS integrator, $q_0$ = {sc['a_no_integrator']['traces'][i].q[0]:+.3f} rad"))
    returns = np.array([float(r["return"]) for r in metrics_rows])
    eps = np.array([int(r["episode"]) for r in metrics_rows])
    ma, lo, hi = stats.moving_average_band(returns, cfg.window)
    figs.append(plots.moving_reward_figure(eps, returns, ma, lo, hi, fdir / "e_moving_reward.png",
                                           window=cfg.window,
                                           title="(e) DAC training return: moving average and 95 % band"))
    return figs


# ---------------------------------------------------------------------------- report
def _c(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.4f}" if abs(z.imag) < 1e-9 else f"{z.real:.4f}{z.imag:+.4f}j"


def _f(v, spec=".4f") -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{spec}}"


def _verdict(ok: bool | None) -> str:
    return "n/a" if ok is None else ("agrees" if ok else "**differs**")


def _report(cfg: PaperConfig, tcfg: TrainConfig, s: dict, figs: list[Path]) -> str:
    A, B, C = (s["experiments"][k] for k in ("a_no_integrator", "b_integrator", "c_gains_alt"))
    tr, integ = s["training"], s["integrator"]
    g, ga = tuple(cfg.gains), tuple(cfg.gains_alt)
    env = s["env"]
    L = ["# DAC-pH pendulum: the paper's Sec. 4 regenerated", ""]
    L += [f"One DAC policy (SAC on (q, p, Pi_c) -> tau) trained for {tr['episodes']} episodes "
          f"(seed {tcfg.seed}, run `{s['train_run']}`, checkpoint of episode "
          f"{tr['checkpoint_episode']}), then reused without retraining in (a)-(d). "
          f"{cfg.rollouts} rollouts per experiment from the fixed evaluation states "
          f"(reset seeds {s['seeds'][0]}..{s['seeds'][-1]}, q0 ~ U[-pi/4, pi/4], p0 = 0); the same "
          f"initial states in (a), (b), (c).", ""]
    L += ["## Setup", "",
          f"- Plant: MuJoCo pendulum, m = 1 kg, l = 1 m, viscous friction c = {env['viscous']} N.m.s "
          f"(unknown to the LHS), Ts = {env['control_period']} s, rollouts of {env['episode_seconds']} s, "
          f"torque range {fmt_range(env['u_low'], env['u_high'])} N.m.",
          f"- Reward: `{env['reward']}` (the paper's), weights (w1..w4) = {env['weights']}.",
          "- Fall handling: "
          + fall_text(env, otherwise="no termination, the pendulum may fall and spin."),
          f"- SAC: {tcfg.sac.to_dict()}",
          *sac_changes(tcfg.sac.to_dict(), SAC_REASONS if cfg.quick else {}),
          f"- Gains: (k21, k2) = {g} in training, (a), (b); {ga} in (c). K_I = [[-2, -1.5], "
          "[-1.5, -2]] in (b): only its p-row acts (no input produces a q-row force).", ""]

    L += ["## Closed-loop eigenvalues", "",
          "| LHS | ours | paper |", "|---|---|---|",
          f"| K_s, (k21, k2) = {g} | {', '.join(_c(e) for e in A['eig_Ks'])} | -0.5, -1 |",
          f"| K_s, (k21, k2) = {ga} | {', '.join(_c(e) for e in C['eig_Ks'])} | -0.4384, -4.5616 |",
          f"| K_s + K_I (augmented, (e_q, e_p, z)) | {', '.join(_c(e) for e in B['eig_integrator'])} | "
          "not stated |", "",
          "The zero eigenvalue of the augmented loop is structural: z_p integrates p = M qdot, so "
          "z_p - M e_q is conserved; it does not move e_q.", ""]

    L += ["## Results per experiment", "",
          "Means over the rollouts; *end* = mean over the last 10 % of the episode; steady-state "
          "error = mean |e_q| over the last 10 % (rad); tau* = Pi_c + c x2 is the oracle input.", "",
          "| quantity | (a) no integrator | (b) with K_I | (c) gains " + f"{ga} |", "|---|---|---|---|"]
    rows = [("cost (the task's)", "cost", ".3f"), ("oracle cost, same states", "oracle_cost", ".3f"),
            ("steady-state error [rad]", "steady_state_error", ".5f"),
            ("oracle steady-state error [rad]", "oracle_steady_state_error", ".5f"),
            ("x1 at the end [rad]", "x1_end", "+.5f"), ("|x1| at the end [rad]", "abs_x1_end", ".5f"),
            ("Pi_c,2 at the end [N.m]", "pi_c_end", "+.4f"),
            ("of it K_I z (integrator) [N.m]", "integral_term_end", "+.4f"),
            ("tau at the end [N.m]", "tau_end", "+.4f"),
            ("tau* at the end [N.m]", "tau_star_end", "+.4f"),
            ("RMS |tau - tau*| [N.m]", "rms_u_minus_oracle", ".4f"),
            ("RMS tau* [N.m]", "rms_tau_star", ".4f"),
            ("RMS |tau - tau*| / RMS tau*", "tracking_ratio", ".3f"),
            ("RMS |Pi - Pi_c| [N.m]", "rms_e_pi", ".4f"),
            ("x1 settling time (5 %) [s]", "x1_settling_s", ".2f"),
            ("x2 settling time (5 %) [s]", "x2_settling_s", ".2f"),
            ("x2 peak time [s]", "x2_peak_time_s", ".2f"), ("falls (|q| > limit)", "falls", "d")]
    for label, key, spec in rows:
        L.append(md_row([label] + [_f(X[key], spec) for X in (A, B, C)]))
    L += ["", f"Integrator: Pi_c,2 at the end shifts by {integ['pi_c_shift_mean']:+.4f} N.m "
              f"(per rollout {integ['pi_c_shift_min']:+.4f} .. {integ['pi_c_shift_max']:+.4f}); "
              f"|tau| at the end goes from {A['abs_tau_end']:.4f} to {B['abs_tau_end']:.4f} N.m.", ""]

    # --- claims
    sse_a, sse_b = A["steady_state_error"], B["steady_state_error"]
    claim1 = sse_a > max(5e-3, 3 * A["oracle_steady_state_error"]) if math.isfinite(sse_a) else None
    claim2 = (sse_b < 0.2 * sse_a or sse_b < 2e-3) if math.isfinite(sse_b) and math.isfinite(sse_a) else None
    shift = integ["pi_c_shift_mean"]
    kiz = B["integral_term_end"]
    claim3a = (0.5 <= shift <= 1.5) if math.isfinite(shift) else None
    claim3k = (0.5 <= abs(kiz) <= 1.5) if math.isfinite(kiz) else None
    claim3b = (B["abs_tau_end"] < 0.5 * A["abs_tau_end"]) if math.isfinite(B["abs_tau_end"]) else None
    x1a, x1c, x2a, x2c = A["x1_settling_s"], C["x1_settling_s"], A["x2_peak_time_s"], C["x2_peak_time_s"]
    claim4 = (x1c >= x1a and x2c < 0.7 * x2a) if all(map(math.isfinite, (x1a, x1c, x2a, x2c))) else None
    claim5 = tr["moving_avg_monotonic"]
    ratio = A["tracking_ratio"]
    track = "n/a" if not math.isfinite(ratio) else (
        "agrees" if ratio < 0.2 else "partly (20-50 %)" if ratio < 0.5 else "**differs**")
    claims = [
        ("without integrator the residual RHS error e_Pi leaves a steady-state position error",
         f"steady-state error {_f(sse_a, '.5f')} rad (oracle {_f(A['oracle_steady_state_error'], '.5f')}); "
         f"RMS |Pi - Pi_c| {_f(A['rms_e_pi'])} N.m", _verdict(claim1)),
        ("the integrator drives the position error to zero",
         f"steady-state error {_f(sse_a, '.5f')} -> {_f(sse_b, '.5f')} rad", _verdict(claim2)),
        ("with the integrator Pi_c increases by around 1 N.m (read as: Pi_c,2 with K_I minus "
         "Pi_c,2 without)", f"shift of Pi_c,2 at the end {shift:+.4f} N.m", _verdict(claim3a)),
        ("... (read as: the integrator's own contribution K_I z to Pi_c,2)",
         f"K_I z at the end {kiz:+.4f} N.m", _verdict(claim3k) + " (in magnitude)"),
        ("... which drives tau to zero",
         f"|tau| at the end {A['abs_tau_end']:.4f} -> {B['abs_tau_end']:.4f} N.m", _verdict(claim3b)),
        ("(-2, -5): slightly slower x1, much faster x2",
         f"x1 settling {_f(x1a, '.2f')} -> {_f(x1c, '.2f')} s; x2 peak at {_f(x2a, '.2f')} -> "
         f"{_f(x2c, '.2f')} s; x2 settling {_f(A['x2_settling_s'], '.2f')} -> "
         f"{_f(C['x2_settling_s'], '.2f')} s", _verdict(claim4)),
        ("the policy tracks tau* = Pi_c + c x2",
         f"RMS |tau - tau*| = {_f(A['rms_u_minus_oracle'])} N.m, {_f(100 * ratio, '.1f')} % of RMS tau*",
         track),
        ("monotonic decrease of the penalties over 45 episodes (moving average, window 20)",
         f"moving average {tr['moving_avg_first']:.2f} -> {tr['moving_avg_last']:.2f} over "
         f"{tr['episodes']} episodes, non-decreasing in "
         f"{100 * tr['moving_avg_nondecreasing_fraction']:.0f} % of the steps; {tr['falls']} "
         "training episodes ended in a fall", _verdict(claim5)),
    ]
    L += ["## The paper's claims against our numbers", "",
          md_row(["paper (Sec. 4)", "ours", "verdict"]), "|---|---|---|",
          *(md_row(c) for c in claims), "",
          "Verdict criteria (ours, stated so they can be argued with): a steady-state error is "
          "'left' when it exceeds 0.005 rad and 3x the oracle's; 'driven to zero' when it drops "
          "below 20 % of the no-integrator value or below 0.002 rad; 'around 1 N.m' is 0.5-1.5 "
          "N.m; tau is 'driven to zero' when |tau| at the end halves; (-2, -5) is 'slower x1, "
          "much faster x2' when the x1 settling time does not decrease and the x2 peak comes at "
          "least 30 % earlier; the policy 'tracks' tau* when RMS |tau - tau*| is below 20 % of "
          "RMS tau* (partly below 50 %); 'monotonic' means the moving average never decreases.",
          ""]
    notes = []
    if not claim1 and claim1 is not None:
        notes.append("- The steady-state error without integrator is small: this policy's e_Pi at "
                     "the target is near zero, so there is little for the integrator to remove.")
    slow = max((complex(e).real for e in B["eig_integrator"] if abs(complex(e)) > 1e-9), default=None)
    if slow is not None:
        T = env["episode_seconds"]
        notes.append(f"- The integrator loop's slowest decaying mode has real part {slow:.4f} 1/s: "
                     f"after the {T:g} s rollout a transient decays only to exp({slow:.3f} x {T:g}) = "
                     f"{math.exp(slow * T):.3f} of its start, so the 'end' values of (b) are not yet "
                     f"the equilibrium (the oracle's own steady-state error with K_I is "
                     f"{B['oracle_steady_state_error']:.5f} rad); --rollout-seconds lengthens them.")
    notes.append("- Without integrator the offset of Pi_c,2 comes from the gravity and position "
                 "terms at the offset position x1*; with it, K_I z supplies Pi_c,2 at x1 -> 0, "
                 "where the policy outputs tau -> 0. The shift of Pi_c is therefore the difference "
                 "between two offsets of the same policy bias, and its sign follows that bias.")
    if A["falls"] or B["falls"] or C["falls"]:
        notes.append(f"- Falls in the rollouts: (a) {A['falls']}, (b) {B['falls']}, (c) {C['falls']} "
                     f"of {cfg.rollouts}; the means above include them.")
    if tr["episodes"] < 45:
        notes.append(f"- Trained for {tr['episodes']} episodes, fewer than the paper's 45 (--quick or "
                     "--episodes): the policy and the curve (e) are those of a shorter budget.")
    notes.append("- Under the paper's state reward tau* is not the reward-optimal input (it pays "
                 "torque the reward penalizes), so a policy may beat the oracle's cost; RMS "
                 "|tau - tau*| measures how well the RHS map was learned, not the cost.")
    L += ["Notes:", "", *notes, ""]
    L += ["## Files", ""] + [f"- `{Path(p).relative_to(cfg.out)}`" for p in figs] + [
          "- `summary.json` (every number above), `rollouts.csv` (one row per rollout)",
          "- `rollouts/*.rrd`: Rerun recordings (`dacph view FILE`), training curve in "
          "`rollouts/training_curve.rrd`", f"- training run: `{s['train_run']}`", "",
          f"Wall time: training {s['wall_time_s']['train']:.0f} s, total "
          f"{s['wall_time_s']['total']:.0f} s.", ""]
    return "\n".join(L)


def main() -> None:
    """``python -m experiments.protocols.paper [--quick] --out DIR`` (also ``dacph paper``)."""
    import tyro  # noqa: PLC0415

    print(run_paper(tyro.cli(PaperConfig)))


if __name__ == "__main__":
    main()
