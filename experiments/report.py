"""Report assembly: markdown pieces, strict JSON, the task settings a report states, and a run's
own ``report.md``.

Everything here prints what it is handed: a protocol passes its own numbers, settings and
reasons (e.g. why a SAC setting differs from the defaults); nothing here imports a protocol.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from agents import SACConfig
from experiments import evaluate as ev
from experiments import rundirs
from experiments.files import atomic_write_text


# ---------------------------------------------------------------------------- pieces
def jsonable(o: Any) -> Any:
    """``o`` with complex numbers as {re, im}, numpy scalars as Python numbers and non-finite
    floats as None, so summary.json is strict JSON."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, complex):
        return {"re": jsonable(o.real), "im": jsonable(o.imag)}
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, Path):
        return str(o)
    return o


def every(n: int, unit: str = "episode") -> str:
    """"every episode" or "every 3 episodes"."""
    return f"every {unit}" if n == 1 else f"every {n} {unit}s"


def md_row(cells) -> str:
    """A markdown table row; '|' inside a cell (as in |u - u*|) is escaped."""
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def fmt_range(lo, hi) -> str:
    return ", ".join(f"[{a:g}, {b:g}]" for a, b in zip(np.ravel(lo), np.ravel(hi)))


def sac_changes(used: dict[str, Any], reasons: Mapping[str, str]) -> list[str]:
    """Report lines naming every SAC setting in ``used`` that differs from ``SACConfig()``, with
    the reason ``reasons`` gives for it (setting -> why)."""
    default = SACConfig().to_dict()
    diff = [f"`{k}` {default[k]} -> {v}" + (f" ({reasons[k]})" if k in reasons else "")
            for k, v in used.items() if default.get(k) != v]
    if not diff:
        return ["- SAC: the defaults of `SACConfig()`."]
    return ["- SAC settings that differ from `SACConfig()` (the same for every learned method): "
            + "; ".join(diff) + "."]


def env_description(env_kwargs: dict[str, Any], task: str = "pendulum") -> dict[str, Any]:
    """The task settings a report must state: reward, weights, fall handling, friction, timing."""
    env = ev.make_env(task, "dac", env_kwargs).unwrapped
    t = env.task
    spec = ev.task_table()[task]
    return {"reward": t.reward_mode, "weights": [t.w.q, t.w.p, t.w.u, t.w.constraint],
            "cost_weights": t.W.as_list(), "tolerance_margin": t.tolerance_margin,
            "design": spec.reason, "task_kwargs": spec.kwargs, "task_methods": spec.methods,
            "fall": t.fall, "fall_limit": float(np.max(t.fall_limit)),
            "soft_limit": float(np.max(t.soft_limit)), "boundary_cost": float(t.boundary_cost()),
            "fall_charge": float(t.fall_charge()),
            "viscous": np.asarray(env.base_friction.viscous).tolist(),
            "coulomb": np.asarray(env.base_friction.coulomb).tolist(),
            "control_period": float(env.control_period),
            "episode_seconds": float(env.max_steps * env.control_period),
            "u_low": env.plant.u_low.tolist(), "u_high": env.plant.u_high.tolist(),
            "kwargs": dict(env_kwargs),
            "input_unit": "N" if env.system == "cartpole" else "N.m",  # its one input: a force
            "state_unit": "m, rad" if env.system == "cartpole" else "rad",
            "soft_text": _limits(t.soft_limit, t.dofs, env),
            "fall_text": _limits(t.fall_limit, t.dofs, env),
            "training": {k: v for k, v in spec.training.items() if k not in env_kwargs}}


def _limits(limits, dofs, env) -> str:
    """Per-dof bounds with their units from the joint types: ``|x| <= 2.4 m, |theta| <= 0.8
    rad`` on the cart-pole (slide and hinge), ``|q| <= 0.7854 rad`` on the pendulum; an
    infinite bound says the dof is unlimited."""
    import mujoco  # noqa: PLC0415

    bounds = []  # (joint name, bound, unit)
    for i, lim in zip(np.asarray(dofs).ravel(), np.asarray(limits, float).ravel()):
        jnt = int(env.mj_model.dof_jntid[i])
        unit = "m" if env.mj_model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_SLIDE else "rad"
        bounds.append((env.mj_model.joint(jnt).name or f"q{i}", float(lim), unit))
    if len(bounds) > 1 and len({(lim, unit) for _, lim, unit in bounds}) == 1 \
            and np.isfinite(bounds[0][1]):  # identical bounds on every joint read as one
        return f"|q_i| <= {bounds[0][1]:.4g} {bounds[0][2]} on every joint"
    return ", ".join(f"|{name}| <= {lim:.4g} {unit}" if np.isfinite(lim) else f"{name} unlimited"
                     for name, lim, unit in bounds)


# ---------------------------------------------------------------------------- a run's report
def _anchored_line(s: dict[str, Any]) -> list[str]:
    """The run's anchored score and gap to the optimum (experiments/anchored.py), where the
    task has committed anchors on the run's evaluation states."""
    from experiments.anchored import score_rows  # noqa: PLC0415

    r = score_rows([{"task": s["task"], "eval_cost": s["eval_cost_mean"],
                     "oracle_cost": s["oracle_cost_mean"]}])[0]
    if not math.isfinite(r["anchored_score"]):
        return []
    return [f"- anchored score {r['anchored_score']:.3f} (0: the floor, 1: the known-plant "
            f"optimum; docs/references.md), gap to the optimum {r['gap_to_optimum']:+.1%}"]


def write_run_report(run: Path, summary: dict[str, Any]) -> None:
    """RUN/report.md: what was run and the headline numbers (a run's summary.json), in a few
    lines."""
    s = summary
    env = env_description(s.get("env_kwargs", {}), s["task"])
    lines = [
        f"# {s['task']} / {s['method']} / seed {s['seed']}",
        "",
        (f"- training: {s['episodes']} episodes, {s.get('env_steps', '?')} env steps, "
         f"{s.get('train_time_s', float('nan')):.1f} s training "
         f"({s.get('train_steps_per_s') or float('nan'):.0f} steps/s incl. updates), "
         f"{s.get('eval_time_s', float('nan')):.1f} s learning-curve evaluation"
         if s.get("env_steps") or s.get("sac") else
         f"- training: none (a deterministic baseline: its learning curve over the "
         f"{s['episodes']}-episode budget is one evaluation on the validation states, "
         f"{s.get('eval_time_s', float('nan')):.1f} s)"),
        f"- task design ({s['task']}): training reward `{env['reward']}`, evaluation fall "
        f"handling `{env['fall']}`"
        + "".join(f", training episodes `{k}={v}`" for k, v in env["training"].items())
        + f"; environment keywords on top: `{json.dumps(s.get('env_kwargs', {}))}`",
        f"- evaluation: {s['eval_episodes']} fixed initial states (reset seeds "
        f"{s.get('eval_seeds', '?')}), deterministic policy, scored on the task's own cost",
        f"- **cost ratio {s['cost_ratio']:.3f}** (eval cost {s['eval_cost_mean']:.2f} vs "
        f"oracle {s['oracle_cost_mean']:.2f}); RMS |u - u*| "
        f"{s.get('eval_rms_u_minus_oracle_mean', float('nan')):.3f} {env['input_unit']}",
        *_anchored_line(s),
        ("- note: under the port reward the oracle u* is the optimum of the training reward."
         if env["reward"] == "port" else
         f"- note: the oracle u* is not the optimum of the `{env['reward']}` reward (it pays "
         f"effort the reward may rate otherwise), so a cost ratio below 1 is possible."),
    ]
    if "eval_dmc_score_mean" in s:  # the swing-up tasks
        lines.append(f"- dm_control's swing-up score {s['eval_dmc_score_mean']:.1f} of 1000 "
                     f"(oracle {s.get('oracle_dmc_score_mean', float('nan')):.1f}); up at the "
                     f"end from {100 * s.get('eval_upright_end_mean', float('nan')):.0f} % of "
                     f"the states")
    if "eval_energy_supplied_mean" in s:  # the energy ledger
        lines.append(f"- energy ledger, per episode: supplied {s['eval_energy_supplied_mean']:.3f} "
                     f"J, dissipated {s['eval_energy_dissipated_mean']:.3f} J, largest |residual| "
                     f"{s['eval_energy_residual_rel_mean']:.1e} of the largest |H| (mean)")
    if "eval_lyapunov_decrease_share_mean" in s:  # the stability certificate
        lines.append(f"- stability certificate: the LHS design's Lyapunov function did not "
                     f"increase in {100 * s['eval_lyapunov_decrease_share_mean']:.1f} % of the "
                     f"periods (oracle {100 * s.get('oracle_lyapunov_decrease_share_mean', float('nan')):.1f} "
                     f"%); largest increase in one period {s['eval_lyapunov_max_increase_mean']:.3g} "
                     f"(episode mean)")
    if s.get("select") == "best":
        last = s.get("last_policy", {})
        lines.append(f"- reported policy: the one selected on {len(s.get('validation_seeds', []))} "
                     f"validation states (reset seeds from {s['validation_seeds'][0]}, disjoint "
                     f"from the evaluation states), after episode {s.get('selected_episode')}; "
                     f"the last policy (episode {s['episodes']}) scores cost ratio "
                     f"{last.get('cost_ratio', float('nan')):.3f} on the same states")
    elif s.get("select") == "last":
        lines.append(f"- reported policy: the last one (episode {s['episodes']})")
    if s.get("episodes_to_threshold") is not None or "threshold" in s:
        lines.append(f"- first episode within {s.get('threshold', 1.1):g} x oracle: "
                     f"{s.get('episodes_to_threshold')}; relapses above "
                     f"{s.get('relapse_ratio', 1.5):g} x afterwards: {s.get('relapses')}")
    lines += ["", "Figures: `figures/learning_curve.png`. Per-episode numbers: `metrics.csv`, "
              "`eval.csv`."]
    if s.get("rollouts_note"):
        lines += ["", f"**The recordings failed**: {s['rollouts_note']}. The numbers above are "
                  f"complete; `dacph eval RUN --record N` records again."]
    atomic_write_text(Path(run) / rundirs.REPORT, "\n".join(lines) + "\n")


def fall_text(env: dict[str, Any], *, otherwise: str) -> str:
    """The report line's words on fall handling, from :func:`env_description`'s dict."""
    if env["fall"] != "terminate":
        return f"`fall={env['fall']}`: {otherwise}"
    training = env.get("training", {}).get("fall")
    return (f"`fall=terminate`: an episode ends when a bound is passed ({env['fall_text']}); the "
            f"evaluation cost charges the boundary cost {env['boundary_cost']:.4f} per remaining "
            f"step (the state cost at the hard-limit corner plus the largest effort that holds "
            f"the system still inside it)"
            + (f". Training episodes run with `fall={training}` (a fall does not end them, so "
               f"every training episode runs its full length; the bounded reward earns about "
               f"nothing while fallen)." if training and training != "terminate" else
               f", the training reward {env['fall_charge']:.4f} per remaining step."))
