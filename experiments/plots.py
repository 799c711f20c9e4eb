"""Matplotlib figures of ``dacph train``, ``dacph paper``, ``dacph compare`` and ``dacph suite``
(Agg backend, PNG files).

Every figure takes plain arrays (or :class:`Trace`, or rows) and a path; nothing here runs a
policy or reads a run directory. Units: q in rad, p in kg.m^2/s, tau and Pi_c in N.m, time in s.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from experiments.files import atomic_write_bytes

DPI = 130
#: one color per method, fixed so every figure agrees
METHOD_COLORS = {"dac": "tab:blue", "e2e": "tab:orange", "residual": "tab:green",
                 "lhs": "tab:gray", "oracle": "black", "dac+rand": "tab:purple",
                 "pd": "tab:brown", "lqr": "tab:red"}
Q_LABEL = r"$x_1 = q$ [rad]"
P_LABEL = r"$x_2 = p$ [kg$\cdot$m$^2$/s]"
TAU_LABEL = r"$\tau$ [N$\cdot$m]"
PIC_LABEL = r"$\Pi_{c,2}$ [N$\cdot$m]"


_PLT = None


def _pyplot():
    """matplotlib.pyplot on the Agg backend, imported with the first figure (about 1 s) rather
    than with this module, which the CLI's parsing imports."""
    global _PLT
    if _PLT is None:
        import matplotlib  # noqa: PLC0415

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415

        _PLT = plt
    return _PLT


@dataclass
class Trace:
    """One rollout as arrays. ``t``, ``q``, ``p``: T+1 samples (the reset state first); ``tau``,
    ``tau_star``, ``pi_c``: the T held values of each control period, starting at ``t[:-1]``."""

    t: np.ndarray
    q: np.ndarray
    p: np.ndarray
    tau: np.ndarray
    tau_star: np.ndarray
    pi_c: np.ndarray

    @classmethod
    def from_rollout(cls, rollout: Any, dof: int = 0) -> "Trace":
        """From an ``experiments.evaluate.Rollout`` kept with ``keep_trace=True``."""
        if rollout.qpos is None:
            raise ValueError("rollout has no trace; evaluate it with keep_trace=True")
        infos, n = rollout.infos, rollout.qpos.shape[1]
        x0 = np.asarray(rollout.reset_info["x"]) if rollout.reset_info else None
        xs = np.array([np.asarray(i["x"]) for i in infos])
        p = np.concatenate([[x0[n + dof]] if x0 is not None else [np.nan], xs[:, n + dof]])
        col = lambda key: np.array([float(np.asarray(i[key]).reshape(-1)[dof]) for i in infos])  # noqa: E731
        return cls(t=np.asarray(rollout.times, float), q=np.asarray(rollout.qpos)[:, dof],
                   p=p, tau=col("u"), tau_star=col("u_oracle"), pi_c=col("pi_c"))


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=DPI, bbox_inches="tight")
    _pyplot().close(fig)
    tmp.replace(path)
    return path


def _held(ax, t, values, **kw):
    """Zero-order-hold values of each period as a step plot over t[:-1] .. t[-1]."""
    v = np.asarray(values, float)
    if v.size == 0:
        return None
    return ax.step(np.asarray(t)[: v.size + 1], np.append(v, v[-1]), where="post", **kw)


def _soft_band(ax, limit=np.pi / 4):
    for s in (-1, 1):
        ax.axhline(s * limit, color="tab:red", lw=0.8, ls=":", alpha=0.7)


# ---------------------------------------------------------------------------- a run's figure
def learning_curve_figure(rows: Sequence[Mapping[str, Any]], path: Path, *, title: str,
                          threshold: float, selected: int | None = None) -> Path:
    """A run's learning curve from its metrics.csv rows: training cost and the validation
    cost ratio per episode, the reported policy's episode marked (``selected``). Written like
    every file of a run directory (fsync'ed, renamed)."""
    train = [(r["episode"], r["cost"]) for r in rows if r.get("cost") is not None]
    fig, (a1, a2) = _pyplot().subplots(2, 1, figsize=(7, 6), sharex=True)
    if train:  # a baseline run has no training episodes
        a1.plot([e for e, _ in train], [max(c, 1e-9) for _, c in train], ".-",
                label="training episode cost")
    ev = [(r["episode"], r["eval_cost"], r["oracle_cost"]) for r in rows
          if r.get("eval_cost") is not None]
    if ev:
        a1.plot([e for e, _, _ in ev], [c for _, c, _ in ev], "o-", label="validation cost")
        a1.plot([e for e, _, _ in ev], [o for _, _, o in ev], "k--",
                label="oracle (validation states)")
        a2.plot([e for e, _, _ in ev], [c / o if o else float("nan") for _, c, o in ev], "o-")
        pick = [(e, c / o) for e, c, o in ev if e == selected and o]
        if pick:
            a2.plot(*pick[0], "*", color="tab:red", ms=14, label=f"reported policy (episode {selected})")
    a2.axhline(threshold, color="g", ls=":", label=f"{threshold:g} x oracle")
    a2.axhline(1.0, color="k", ls="--", lw=0.8)
    a1.set_yscale("log")
    a2.set_yscale("log")
    a1.set_ylabel("cost = -return")
    a2.set_ylabel("validation cost / oracle cost")
    a2.set_xlabel("training episode")
    a1.legend(fontsize=8)
    a2.legend(fontsize=8)
    a1.set_title(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    _pyplot().close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


# ---------------------------------------------------------------------------- paper figures
def _unwrapped_lines(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, q) with a gap (nan) wherever q jumps by more than pi between two samples: a wrapped
    angle (the swing-up tasks' pole, in [-pi, pi)) passing +-pi, drawn without a vertical line
    across the panel. Unchanged where there is no such jump."""
    t, q = np.asarray(t, float), np.asarray(q, float)
    jumps = np.flatnonzero(np.abs(np.diff(q)) > np.pi) + 1
    if not jumps.size:
        return t, q
    return np.insert(t, jumps, np.nan), np.insert(q, jumps, np.nan)


def rollouts_figure(traces: Sequence[Trace], path: Path, *, title: str) -> Path:
    """Paper Fig. 10 sims: x1, x2 and (tau, tau*) of every rollout over time."""
    fig, axes = _pyplot().subplots(3, 1, figsize=(7, 7.5), sharex=True)
    cmap = _pyplot().get_cmap("viridis")
    for k, tr in enumerate(traces):
        c = cmap(k / max(len(traces) - 1, 1))
        axes[0].plot(*_unwrapped_lines(tr.t, tr.q), color=c, lw=1.2)
        axes[1].plot(tr.t, tr.p, color=c, lw=1.2)
        _held(axes[2], tr.t, tr.tau, color=c, lw=1.2)
        _held(axes[2], tr.t, tr.tau_star, color=c, lw=0.9, ls="--", alpha=0.8)
    _soft_band(axes[0])
    axes[0].set_ylabel(Q_LABEL)
    axes[1].set_ylabel(P_LABEL)
    axes[2].set_ylabel(TAU_LABEL)
    axes[2].set_xlabel("time [s]")
    axes[2].plot([], [], color="k", lw=1.2, label=r"policy $\tau$")
    axes[2].plot([], [], color="k", lw=0.9, ls="--", label=r"$\tau^* = \Pi_c + c\,x_2$")
    axes[2].legend(loc="upper right", fontsize=8)
    axes[0].plot([], [], color="tab:red", ls=":", label=r"soft limit $|q| = \pi/4$")
    axes[0].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def gains_figure(groups: Mapping[str, Sequence[Trace]], path: Path, *, title: str) -> Path:
    """Paper 'effect of k21, k2': x1 and x2 of every rollout, one color per gain set."""
    fig, axes = _pyplot().subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for (label, traces), color in zip(groups.items(), ("tab:blue", "tab:orange", "tab:green")):
        for k, tr in enumerate(traces):
            kw = dict(color=color, lw=1.0, alpha=0.75, label=label if k == 0 else None)
            axes[0].plot(tr.t, tr.q, **kw)
            axes[1].plot(tr.t, tr.p, **kw)
    axes[0].set_ylabel(Q_LABEL)
    axes[1].set_ylabel(P_LABEL)
    axes[1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def integrator_figure(without: Trace, with_int: Trace, path: Path, *, title: str) -> Path:
    """Paper 'effect of LHS integrator': x1, Pi_c and tau without (left) and with (right) K_I."""
    fig, axes = _pyplot().subplots(3, 2, figsize=(10, 7), sharex=True, sharey="row")
    for col, (tr, name) in enumerate(((without, "without integrator"), (with_int, r"with integrator $K_I$"))):
        ax = axes[:, col]
        ax[0].plot(tr.t, tr.q, color="tab:blue", lw=1.4)
        ax[0].axhline(0, color="k", lw=0.6)
        _held(ax[1], tr.t, tr.pi_c, color="tab:purple", lw=1.4, label=r"$\Pi_{c,2}$")
        _held(ax[2], tr.t, tr.tau, color="tab:green", lw=1.4, label=r"policy $\tau$")
        _held(ax[2], tr.t, tr.tau_star, color="k", lw=1.0, ls="--", label=r"$\tau^*$")
        for a in ax:
            a.axhline(0, color="k", lw=0.5)
            a.grid(alpha=0.3)
        ax[0].set_title(name)
        ax[2].set_xlabel("time [s]")
        n = max(1, int(np.ceil(0.1 * tr.pi_c.size)))
        ax[1].annotate(f"end: {np.mean(tr.pi_c[-n:]):+.3f} N.m", xy=(0.98, 0.05),
                       xycoords="axes fraction", ha="right", fontsize=8)
        ax[2].annotate(f"end: {np.mean(tr.tau[-n:]):+.3f} N.m", xy=(0.98, 0.05),
                       xycoords="axes fraction", ha="right", fontsize=8)
    axes[0, 0].set_ylabel(Q_LABEL)
    axes[1, 0].set_ylabel(PIC_LABEL)
    axes[2, 0].set_ylabel(TAU_LABEL)
    axes[2, 1].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def moving_reward_figure(episodes: np.ndarray, returns: np.ndarray, mean: np.ndarray,
                         lo: np.ndarray, hi: np.ndarray, path: Path, *, window: int,
                         title: str, symlog: bool | None = None) -> Path:
    """Paper 'moving average reward': per-episode return, moving average and its 95 % band
    (symlog axis when ``symlog`` or, if None, when the returns span more than two decades)."""
    fig, ax = _pyplot().subplots(figsize=(7, 4))
    ax.plot(episodes, returns, "o", ms=3, color="tab:gray", alpha=0.6, label="episode return")
    ax.plot(episodes, mean, color="tab:blue", lw=1.8, label=f"moving average (window {window})")
    ax.fill_between(episodes, lo, hi, color="tab:blue", alpha=0.2, label="95 % confidence band")
    r = np.abs(np.asarray(returns, float))
    if symlog is None:  # symlog only when the returns span more than two decades
        symlog = r.size > 0 and r.max() > 100 * max(r.min(), 10.0)
    if symlog:
        ax.set_yscale("symlog", linthresh=10.0)
    ax.set_xlabel("training episode")
    ax.set_ylabel("return (sum of rewards)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8, framealpha=0.8)
    ax.set_title(title)
    return _save(fig, path)


# ---------------------------------------------------------------------------- compare figures
def learning_curves_figure(curves: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                           path: Path, *, ylabel: str, title: str, log: bool = True,
                           hlines: Mapping[str, float] | None = None, n_seeds: int | None = None
                           ) -> Path:
    """One line per method: ``curves[m] = (episodes, center, lo, hi)`` with a shaded band;
    ``hlines`` draws constant references (e.g. the oracle's and lhs's cost)."""
    fig, ax = _pyplot().subplots(figsize=(7.5, 4.5))
    for m, (x, c, lo, hi) in curves.items():
        color = METHOD_COLORS.get(m)
        ax.plot(x, c, color=color, lw=1.8, label=m, ls="--" if m == "oracle" else "-")
        ax.fill_between(x, lo, hi, color=color, alpha=0.2)
    for m, v in (hlines or {}).items():
        if np.isfinite(v):
            ax.axhline(v, color=METHOD_COLORS.get(m, "k"), ls="--", lw=1.2, label=f"{m} (no learning)")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("training episode")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best", framealpha=0.8)
    sub = f" ({n_seeds} seeds, IQM and 95 % bootstrap CI)" if n_seeds else ""
    ax.set_title(title + sub, fontsize=10)
    return _save(fig, path)


def interval_figure(table: Mapping[str, Mapping[str, Any]], metrics: Sequence[tuple[str, str]],
                    path: Path, *, title: str, log: set[str] | frozenset = frozenset()) -> Path:
    """rliable-style interval plot: one panel per metric, one row per method, IQM and 95 % CI.

    ``table[metric][method]`` is an ``experiments.stats.Estimate``; ``metrics`` = (key, label);
    metrics in ``log`` get a log axis (when all their values are positive)."""
    methods = list(dict.fromkeys(m for key, _ in metrics for m in table.get(key, {})))
    from matplotlib import ticker  # noqa: PLC0415

    fig, axes = _pyplot().subplots(1, len(metrics),
                                   figsize=(3.1 * len(metrics), 0.45 * len(methods) + 1.6),
                                   sharey=True, squeeze=False)
    for ax, (key, label) in zip(axes[0], metrics):
        for row, m in enumerate(methods):
            est = table.get(key, {}).get(m)
            if est is None or not np.isfinite(est.point):
                ax.text(0.5, row, "n/a", ha="center", va="center", fontsize=8,
                        transform=ax.get_yaxis_transform())
                continue
            color = METHOD_COLORS.get(m, "k")
            ax.barh(row, est.hi - est.lo, left=est.lo, height=0.6, color=color, alpha=0.35)
            ax.plot([est.point, est.point], [row - 0.3, row + 0.3], color=color, lw=2)
            ax.plot([est.point], [row], "o", color=color, ms=4)
        ax.set_yticks(range(len(methods)), methods)
        lows = [e.lo for e in table.get(key, {}).values() if np.isfinite(e.lo)]
        if key in log and lows and min(lows) > 0:
            ax.set_xscale("log")
            ax.xaxis.set_major_locator(ticker.LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(ticker.NullFormatter())
        ax.use_sticky_edges = False  # let the margin show intervals that sit at the axis limit
        ax.margins(x=0.08)
        ax.set_xlabel(label + (" (log)" if ax.get_xscale() == "log" else ""), fontsize=9)
        ax.grid(alpha=0.3, axis="x")
        ax.invert_yaxis() if ax is axes[0][0] else None
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def methods_rollout_figure(traces: Mapping[str, Trace], path: Path, *, title: str) -> Path:
    """One evaluation state, every method's final policy: x1, x2 and tau over time."""
    fig, axes = _pyplot().subplots(3, 1, figsize=(7, 7), sharex=True)
    for m, tr in traces.items():
        color = METHOD_COLORS.get(m)
        ls = "--" if m == "oracle" else "-"
        axes[0].plot(*_unwrapped_lines(tr.t, tr.q), color=color, ls=ls, lw=1.4, label=m)
        axes[1].plot(tr.t, tr.p, color=color, ls=ls, lw=1.4)
        _held(axes[2], tr.t, tr.tau, color=color, ls=ls, lw=1.2)
    _soft_band(axes[0])
    axes[0].set_ylabel(Q_LABEL)
    axes[1].set_ylabel(P_LABEL)
    axes[2].set_ylabel(TAU_LABEL)
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize=8, loc="upper right", ncol=len(traces))
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def performance_profile_figure(taus: np.ndarray, profiles: Mapping[str, np.ndarray], path: Path,
                               *, title: str, target: float | None = None) -> Path:
    """rliable-style performance profiles: fraction of runs with normalized score > tau."""
    fig, ax = _pyplot().subplots(figsize=(6.4, 4.2))
    for m, prof in profiles.items():
        ax.plot(taus, prof, label=m, lw=2)
    if target is not None:
        ax.axvline(target, color="0.4", ls=":", lw=1, label=f"cost = {1 / target:.2g} x oracle")
    ax.axvline(1.0, color="k", ls="--", lw=1, label="oracle's cost")
    ax.set(xlabel=r"normalized score $\tau$ (oracle cost / cost)",
           ylabel=r"fraction of runs with score $> \tau$", title=title, ylim=(-0.02, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def suite_scores_figure(per_task: Mapping[str, Mapping[str, Any]], aggregate: Mapping[str, Any],
                        path: Path, *, title: str, aggregate_label: str = "aggregate") -> Path:
    """Per-task and aggregate normalized scores: IQM points with 95 % CI bars per method (the
    methods of the aggregate and of any task; a method without a row on a task has no point
    there)."""
    tasks = list(per_task) + [aggregate_label]
    methods = list(dict.fromkeys([*aggregate, *(m for v in per_task.values() for m in v)]))
    fig, ax = _pyplot().subplots(figsize=(max(6.4, 0.9 * len(tasks) + 2), 4.2))
    width = 0.8 / max(len(methods), 1)
    for k, m in enumerate(methods):
        xs, ys, lo, hi = [], [], [], []
        for j, t in enumerate(tasks):
            e = aggregate.get(m) if j == len(tasks) - 1 else per_task[t].get(m)
            if e is None or not np.isfinite(e.point):
                continue
            xs.append(j - 0.4 + width * (k + 0.5))
            ys.append(e.point)
            lo.append(e.point - e.lo)
            hi.append(e.hi - e.point)
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", capsize=3, label=m)
    ax.axhline(1.0, color="k", ls="--", lw=1)
    ax.set_xticks(range(len(tasks)), tasks, rotation=30, ha="right")
    ax.set(ylabel="oracle cost / cost", title=title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return _save(fig, path)


def degradation_figure(grid: Sequence[Any], table: Mapping[str, Mapping[str, Any]], path: Path, *,
                       title: str) -> Path:
    """Degradation curves: one panel per group of conditions (``grid``: objects with name,
    group, label), the nominal condition first in each; per method the IQM of
    ``table[condition][method]`` (an ``experiments.stats.Estimate``) with its 95 % CI, log y."""
    nominal = next((c for c in grid if c.group == "nominal"), None)
    groups = list(dict.fromkeys(c.group for c in grid if c.group != "nominal"))
    methods = list(dict.fromkeys(m for v in table.values() for m in v))
    cols = min(3, max(1, len(groups)))
    rows = math.ceil(max(1, len(groups)) / cols)
    fig, axes = _pyplot().subplots(rows, cols, figsize=(4.4 * cols, 3.2 * rows), squeeze=False,
                             sharey=True)
    for ax, g in zip(axes.flat, groups):
        conds = ([nominal] if nominal is not None else []) + [c for c in grid if c.group == g]
        x = np.arange(len(conds))
        for k, m in enumerate(methods):
            est = [table[c.name].get(m) for c in conds]
            pts = np.array([e.point if e is not None else np.nan for e in est])
            lo = np.array([e.lo if e is not None else np.nan for e in est])
            hi = np.array([e.hi if e is not None else np.nan for e in est])
            dx = (k - (len(methods) - 1) / 2) * 0.08
            ax.errorbar(x + dx, pts, yerr=[np.maximum(pts - lo, 0), np.maximum(hi - pts, 0)],
                        color=METHOD_COLORS.get(m), marker="o", ms=4, lw=1.3, capsize=2,
                        ls="--" if m == "oracle" else "-", label=m)
        ax.axhline(1.0, color="k", lw=0.6, alpha=0.5)
        ax.set_xticks(x, [c.label for c in conds], rotation=25, ha="right", fontsize=8)
        ax.set_title(g, fontsize=9)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(groups):]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("cost / oracle (log)")
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


#: a hypotheses panel whose positive values span more than this factor gets a log axis (H5's
#: fidelities, 0.11 rad on pendulum-hard beside 1.2 rad on arm2-hard, span 11)
LOG_SPAN = 8.0


def hypotheses_figure(panels: Mapping[str, tuple[str, Mapping[str, Any]]], path: Path, *,
                      title: str) -> Path:
    """One panel per experiment: ``panels[experiment] = (metric label, {setting: Estimate})``,
    each setting's IQM and 95 % CI as a horizontal interval."""
    n = max(1, len(panels))
    rows = max([len(v[1]) for v in panels.values()] + [1])
    fig, axes = _pyplot().subplots(1, n, figsize=(4.2 * n, 0.42 * rows + 1.8), squeeze=False)
    for ax, (exp, (metric, table)) in zip(axes[0], panels.items()):
        for row, (label, est) in enumerate(table.items()):
            if est is None or not np.isfinite(est.point):
                continue
            color = f"C{row % 10}"
            ax.barh(row, max(est.hi - est.lo, 1e-12), left=est.lo, height=0.6, color=color,
                    alpha=0.35)
            ax.plot([est.point], [row], "o", color=color, ms=4)
        ax.set_yticks(range(len(table)), list(table), fontsize=7)
        ax.invert_yaxis()
        ax.set_title(exp, fontsize=9)
        vals = [v for e in table.values() if e is not None for v in (e.lo, e.hi)
                if np.isfinite(v)]
        log = bool(vals) and min(vals) > 0 and max(vals) / min(vals) > LOG_SPAN
        if log:  # a wide positive range (cost ratios from 0.4 to 40): a log axis
            ax.set_xscale("log")
        ax.use_sticky_edges = False  # intervals at the axis limits stay in view
        ax.margins(x=0.06)
        ax.set_xlabel(metric.replace("_censored", "").replace("_", " ") + (" (log)" if log else ""),
                      fontsize=8)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
