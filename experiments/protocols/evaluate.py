"""``dacph eval``: a trained run's policy evaluated again, optionally under conditions that need
no retraining (gains, integrator, friction scale), on the fixed evaluation states.

Loads the policy of a run directory's newest checkpoint (the baseline itself for lhs / oracle
runs) and writes eval.csv and summary.json to ``RUN/evals/<overrides>/`` (or ``--out``); the
run's own files are never touched. The metrics are those of training's final evaluation
(experiments/evaluate.py).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from agents import make_baseline
from experiments import evaluate as ev
from experiments import rundirs as rd
from experiments.checkpoints import latest_checkpoint, load_latest_checkpoint
from experiments.checks import check_out_folder, check_whole
from experiments.files import write_csv, write_json
from experiments.protocols.train import TrainConfig, agent_specs, make_training_env
from experiments.references import make_tuned


def load_policy(run: Path, cfg: TrainConfig, observation_spec=None, action_spec=None):
    """(policy, its episode): the run's reported policy from its newest checkpoint, the one
    selected on the validation states under ``select='best'`` (a baseline for lhs / oracle
    runs, the tuned reference for pd / lqr, episode None)."""
    if cfg.method in ev.REFERENCE_METHODS:  # built for the run's own evaluation env
        env = ev.make_env(cfg.task, cfg.method, cfg.env_kwargs())
        return make_tuned(cfg.task, cfg.method, env), None
    if cfg.method not in ev.LEARNED_METHODS:
        return make_baseline(cfg.method), None
    latest = load_latest_checkpoint(run)
    if latest is None:
        raise rd.RunDirError(f"run {run} has no checkpoint in {run / rd.CHECKPOINTS}")
    ckpt = latest[2]
    if ckpt.get("agent") is None:
        raise rd.RunDirError(f"checkpoint {latest[1]} holds no agent (method {cfg.method})")
    if observation_spec is None:
        env = make_training_env(cfg)
        observation_spec, action_spec = agent_specs(env)
        env.close()
    from agents.sac import CheckpointMismatch, SACAgent  # noqa: PLC0415 - torch on first use

    agent = SACAgent(cfg.sac, observation_spec=observation_spec, action_spec=action_spec,
                     name=cfg.method)
    try:
        agent.load_state_dict(ckpt["agent"])
    except CheckpointMismatch as e:
        raise rd.RunDirError(f"checkpoint {latest[1]} does not fit {run / rd.CONFIG}: {e}") from e
    if cfg.select == "best":  # the policy training selected on the validation states
        if ckpt.get("best_policy") is None:
            raise rd.RunDirError(f"checkpoint {latest[1]} holds no selected policy (the run "
                                 f"selects on validation states, select='best')")
        agent.load_policy_snapshot(ckpt["best_policy"])
        return agent, ckpt["progress"]["best_episode"]
    return agent, latest[0]


def load_run_policy(run: Path):
    """(policy, checkpoint episode) of a finished run: the SAC agent of its newest checkpoint,
    or the baseline of an lhs / oracle run (episode None)."""
    cfg = TrainConfig.from_dict(rd.read_config(rd.require_run_dir(run)))
    return load_policy(Path(run), cfg)


#: environment keywords evaluation cannot change: they fix the policy's observation or action
#: layout (or the method itself)
EVAL_FIXED = ("method", "n_links", "task", "residual_scale", "gain_schedule")


def check_eval_overrides(overrides: dict[str, Any]) -> None:
    """Refuse keywords evaluation cannot change, naming those it can (unknown keywords are
    refused where every environment is made, ``experiments.evaluate.resolved_env_kwargs``)."""
    from envs import KEYWORDS  # noqa: PLC0415
    aids = sorted(set(overrides) & set(ev.TRAINING_AIDS))
    if aids:
        raise ValueError(f"{', '.join(aids)} shape training only (H4's excitation and R^PE); "
                         f"evaluation runs without them")
    fixed = sorted(set(overrides) & set(EVAL_FIXED))
    if fixed:
        changeable = [k for k in KEYWORDS if k not in EVAL_FIXED]
        raise ValueError(f"evaluation cannot change {', '.join(fixed)} (they fix the policy's "
                         f"observation or action layout); it can change: {', '.join(changeable)}")


def evaluate_run(run_dir: Path, *, env_overrides: dict[str, Any] | None = None,
                 episodes: int | None = None, out: Path | None = None, record: int = 0
                 ) -> tuple[dict[str, Any], Path]:
    """Evaluate a run's newest checkpoint (optionally under other env keywords).

    Writes eval.csv and summary.json to ``out`` (default ``RUN/evals/<tag>``, the tag naming
    the overrides, ``default`` for none); returns (summary, folder)."""
    import torch  # noqa: PLC0415

    torch.set_num_threads(1)
    run = rd.require_run_dir(Path(run_dir))
    cfg = TrainConfig.from_dict(rd.read_config(run))
    if not rd.is_finished(run):
        raise rd.RunDirError(f"{run} has not finished training (no {rd.SUMMARY}); finish it "
                             f"first with `dacph train --resume {run}`")
    check_out_folder(out)
    overrides = dict(env_overrides or {})
    check_eval_overrides(overrides)
    if "gains" in overrides:
        overrides["gains"] = tuple(overrides["gains"])
    env_kwargs = {**cfg.env_kwargs(), **overrides}
    n = cfg.eval_episodes if episodes is None else episodes
    check_whole("--episodes", n, 1)
    check_whole("--record", record, 0)  # as compare, suite and paper refuse it
    latest = latest_checkpoint(run)
    policy, policy_episode = load_policy(run, cfg)
    ckpt_episode = latest[0] if latest is not None else None
    rolls, oracle, env = ev.evaluate_policy(cfg.task, cfg.method, policy, episodes=n,
                                            env_kwargs=env_kwargs, keep_traces=record)
    folder = eval_folder(run, out, overrides, None if episodes is None else n)
    write_csv(folder / rd.EVAL, ev.eval_rows(cfg.method, rolls, oracle))
    summary = {"task": cfg.task, "method": cfg.method, "seed": cfg.seed,
               "episodes": ckpt_episode, "checkpoint_episode": ckpt_episode,
               "policy_episode": policy_episode if policy_episode is not None else ckpt_episode,
               "select": cfg.select,
               "run": str(run), "overrides": overrides, "env_kwargs": env_kwargs,
               **ev.eval_summary(rolls, oracle), "eval_seeds": ev.eval_seeds(n)}
    if record:
        written, why = ev.save_recordings(folder / rd.ROLLOUTS, env, rolls, prefix=cfg.method)
        summary["rollouts"] = [str(Path(p).relative_to(folder)) for p in written]
        if why:
            summary["rollouts_note"] = why
    write_json(folder / rd.SUMMARY, summary)
    return summary, folder


def eval_folder(run: Path, out, overrides: dict[str, Any], episodes: int | None) -> Path:
    """Where ``dacph eval`` writes: ``out``, or ``run/evals/`` named by the overrides and an
    explicit episode count (``default`` without either)."""
    if out is not None:
        return Path(out)
    tags = [f"{k}={_tag(v)}" for k, v in sorted(overrides.items())]
    if episodes is not None:
        tags.append(f"episodes={episodes}")
    return run / "evals" / ("__".join(tags) or "default")


def _tag(v: Any) -> str:
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, dict):  # friction={"coulomb": 0.3} -> coulomb:0.3
        return ",".join(f"{k}:{_tag(x)}" for k, x in sorted(v.items()))
    if isinstance(v, (list, tuple)):
        return ",".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)
