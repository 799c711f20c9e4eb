"""``dacph``: the command line of the benchmark suite (tyro; ``dacph VERB --help`` for each verb).

    dacph list                                     tasks, methods and their keywords
    dacph train --task pendulum --method dac --seed 0 --episodes 45 --out runs
    dacph train --method dac --seeds 0-4           several seeds in turn, then a table
    dacph train --resume RUN_DIR                   continue an interrupted run
    dacph eval RUN_DIR [--friction-scale 2 ...]    re-evaluate a trained run
    dacph compare --task T [--quick]               every method on one task, IQM with CIs
    dacph suite [--quick] [--tasks ...]            every task x method x seed: the leaderboard
    dacph generalize --runs DIR | --quick          trained policies over a grid of unseen conditions
    dacph hypotheses [--quick]                     the paper's claims, one experiment and verdict each
    dacph attraction --task T [--runs RUN ...]     each policy's share of a grid of initial states
                                                   from which it reaches the target
    dacph score --method FILE.py:make --out DIR    your own controller or learner on the suite's
                                                   protocol, beside the reference leaderboard
    dacph leaderboard [--write] [--references]     the committed reference leaderboard (leaderboard/)
    dacph references [--tasks ...] [--optimum]     tune pd/lqr, or compute the known-plant optimum

Run directories are ``OUT/{task}__{method}__{seed}__{YYYYmmdd-HHMMSS}`` (``--name`` overrides the
last part); see experiments/rundirs.py for their layout. The verbs' code: experiments/protocols/.

Exit status: 0 when the command did what it was asked; 2 when its input was refused, before
anything ran or was written (a bad flag or value, a run directory in its place that holds
something else, another configuration's run, or a run made by other code or under another task
design without --reuse-stale, an output folder another process writes, an unreachable Ray
cluster); 1 when runs failed while running (each named with its error; the runs that ended well
are kept and the same command reuses them). Either error is one line on stderr.
"""
from __future__ import annotations

import dataclasses
import logging
import sys
from pathlib import Path
from typing import Annotated, Callable, Literal

import tyro

from experiments import evaluate as ev
from experiments import rundirs as rd
from experiments.protocols.evaluate import EVAL_FIXED, evaluate_run
from experiments.protocols.train import TrainConfig, parse_env_kwargs, resume as resume_run, train
from experiments.workers import RunsFailed

__all__ = ["main", "VERBS"]


# ---------------------------------------------------------------------------- list
def cmd_list() -> None:
    """List the tasks, the methods, and the environment keywords they accept."""
    tasks = ev.task_table()
    import envs  # noqa: PLC0415

    print("tasks (--task): each task's design is the same for every method; cost = the task's "
          "evaluation cost\n(info['cost'], whatever the training reward), mean over its "
          f"{ev.EVAL_EPISODES} fixed evaluation states")
    print(f"  {'task':<14} {'budget':>6} {'steps':>5} {'Ts [s]':>6} {'reward':<9} "
          f"{'lhs cost':>9} {'oracle':>9} {'lhs/oracle':>10}  friction")
    for name, spec in tasks.items():
        env = ev.make_env(name, "dac").unwrapped
        f = env.base_friction
        fr = (f"viscous {_short(f.viscous)}" + (f", coulomb {_short(f.coulomb)}" if any(
            _as_list(f.coulomb)) else "") + (f", gear error {f.gear_error:+g}" if f.gear_error
                                              else "")
              + (f", torque limit {_short(f.torque_limit)}" if f.torque_limit is not None else ""))
        ref = spec.reference
        ratio = (f"{ref['lhs'] / ref['oracle']:.2f}" if ref.get("oracle") else "-")
        print(f"  {name:<14} {spec.episodes:>6} {env.max_steps:>5} {env.control_period:>6g} "
              f"{env.task.reward_mode:<16} {ref.get('lhs', float('nan')):>9.4g} "
              f"{ref.get('oracle', float('nan')):>9.4g} {ratio:>10}  {fr}")
        law = type(env.loop.cfg.lhs).__name__.replace("LHS", "")
        law += " (LQR gains)" if spec.kwargs.get("gains") == "lqr" else ""
        law += " + integrator" if getattr(env.lhs, "K_Ip", None) is not None else ""
        print(f"  {'':<14} {spec.id} ({spec.env_id}): {spec.description}; LHS {law}; cost weights "
              f"(q, p, u, c) = {env.task.W.as_list()}, fall {env.task.fall}, boundary cost "
              f"{env.task.boundary_cost():.4g}/step"
              + "".join(f"; training episodes: {k}={v}" for k, v in spec.training.items())
              + "".join(f"; method {m}: " + ", ".join(f"{k}={v}" for k, v in kw.items())
                        for m, kw in spec.methods.items())
              + ("; SAC (every learned method): " + ", ".join(
                  f"{k}={v}" for k, v in spec.sac.items()) if spec.sac else ""))
    print("\nmethods (--method):")
    desc = {
        "dac": "SAC on (x, Pi_c) -> u: the paper's data-assisted control",
        "e2e": "SAC on (x, x_d) -> u: end-to-end RL, same task information, no model",
        "residual": "SAC on (x, Pi_c) -> du, u = B^+ Pi_c + du: residual policy learning",
        "lhs": "u = B^+ Pi_c: the model-based law with friction ignored (no learning)",
        "oracle": "u = u* = B^+ (Pi_c - tau_f): the law with the true friction (no learning)",
        "pd": "PD (gravity compensated where fully actuated), gains tuned per task; privileged",
        "lqr": "LQR at the target with the true viscous friction and gear, tuned per task; "
               "privileged",
    }
    for m in ev.ALL_METHODS:
        print(f"  {m:<10} {desc[m]}")
    print("\nenvironment keywords (dacph train --env KEY=VALUE ...):")
    for k, v in getattr(envs, "KEYWORDS", {}).items():
        if k != "method":  # chosen by --method
            print(f"  {k:<16} {v}")
    print("\nevaluation overrides (dacph eval RUN_DIR ...): --gains K21 K22, --integrator on|off, "
          f"--friction-scale S, --env KEY=VALUE (any keyword above but {', '.join(EVAL_FIXED)}; "
          f"not the training aids {', '.join(ev.TRAINING_AIDS)}), --episodes N")
    print("\nin Python: gymnasium.make(id, **keywords) for one env; gymnasium.make_vec(id, num_envs, "
          "**keywords) (or envs.make_vec(task, num_envs)) steps num_envs of them as one batch")


def _as_list(v) -> list:
    return list(v) if isinstance(v, (list, tuple)) else [v]


def _short(v) -> str:
    return ",".join(f"{x:g}" for x in _as_list(v))


# ---------------------------------------------------------------------------- train
def cmd_train(
    cfg: Annotated[TrainConfig, tyro.conf.arg(name="")],
    resume: Path | None = None,
    seeds: str | None = None,
) -> None:
    """Train a method on a task (progress bar: episode, return, evaluation cost).

    Args:
        cfg: the run's configuration (written to RUN_DIR/config.json).
        resume: continue the interrupted run in this directory from its own config.json to its
            own budget (give no other flag).
        seeds: several seeds in turn, e.g. ``0-4`` or ``0,2,5`` (instead of --seed); prints a
            table of episodes-to-threshold, final cost ratio and relapses at the end.
    """
    if resume is not None:
        if cfg != TrainConfig() or seeds is not None:
            raise ValueError("--resume continues a run from its own config.json; give it alone "
                             f"(got other flags: {_changed(cfg, TrainConfig())})")
        run = resume_run(resume)
        _print_done(run)
        _check_recordings([run])
        return
    if seeds is None:
        run = train(cfg)
        _print_done(run)
        _check_recordings([run])
        return
    runs = []
    for s in parse_seeds(seeds):
        runs.append(train(dataclasses.replace(cfg, seed=s, name=None if cfg.name is None
                                              else f"{cfg.name}__{s}")))
    print(ev.learning_table([rd.read_json(r / rd.SUMMARY) | {"run": str(r)} for r in runs]))
    _check_recordings(runs)


def _check_recordings(folders: list[Path]) -> None:
    """A run or evaluation whose recordings failed is an error at the end (exit status 2),
    after its numbers, which are complete, have been written and printed."""
    failed = [(f, rd.read_json(f / rd.SUMMARY).get("rollouts_note")) for f in folders
              if rd.is_finished(f)]
    failed = [(f, note) for f, note in failed if note]
    if failed:
        raise ValueError("recordings failed (the runs' numbers are saved): " + "; ".join(
            f"{f}: {note}" for f, note in failed))


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,2,5"`` -> [0, 2, 5]; ``"1-2,7"`` -> [1, 2, 7]."""
    out: list[int] = []
    try:
        for part in text.split(","):
            a, sep, b = part.strip().partition("-")
            out += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    except ValueError:
        raise ValueError(f"--seeds {text!r} is not a seed list like 0-4 or 0,2,5") from None
    if not out:
        raise ValueError(f"--seeds {text!r} names no seed")
    return out


# ---------------------------------------------------------------------------- eval
def cmd_eval(
    run_dir: tyro.conf.Positional[Path],
    gains: tuple[float, float] | None = None,
    integrator: Literal["on", "off"] | None = None,
    friction_scale: float | None = None,
    env: tuple[str, ...] = (),
    episodes: int | None = None,
    out: Path | None = None,
    record: int = 0,
) -> None:
    """Evaluate a trained run again, optionally under conditions that need no retraining.

    Writes eval.csv and summary.json to ``--out`` (default RUN_DIR/evals/<overrides>/, e.g.
    ``evals/default`` or ``evals/friction_scale=2``); the run's own files are never touched.

    Args:
        run_dir: a run directory written by ``dacph train``.
        gains: LHS gains (k21, k22) of the momentum law, e.g. ``--gains -2 -5``.
        integrator: the paper's integrator K_I ``on`` or ``off``.
        friction_scale: multiply the plant's viscous and Coulomb friction (out of distribution).
        env: any other environment keyword as KEY=VALUE, e.g. ``--env
            'friction={"coulomb": 0.3}' 'friction={"actuator_lag": 0.02}'`` (``dacph list``
            lists them); method, n_links, task and residual_scale are refused (they fix the
            policy's observation or action layout).
        episodes: number of evaluation states (default: the run's eval_episodes).
        out: output folder.
        record: save this many evaluation episodes as Rerun recordings in the output folder.
    """
    overrides = {k: v for k, v in (("gains", list(gains) if gains is not None else None),
                                   ("integrator", None if integrator is None
                                    else integrator == "on"),
                                   ("friction_scale", friction_scale)) if v is not None}
    extra = parse_env_kwargs(env)
    both = sorted(set(extra) & set(overrides))
    if both:
        raise ValueError(f"{', '.join(both)} given twice: as --{both[0].replace('_', '-')} and "
                         f"in --env; use one")
    overrides.update(extra)
    from experiments.score import evaluate_score_run, is_score_run  # noqa: PLC0415

    run = evaluate_score_run if is_score_run(run_dir) else evaluate_run
    summary, folder = run(run_dir, env_overrides=overrides, episodes=episodes, out=out,
                          record=record)
    print(f"{summary['task']}/{summary['method']}/seed {summary['seed']} "
          f"(checkpoint episode {summary['checkpoint_episode']}): eval cost "
          f"{summary['eval_cost_mean']:.3f}, oracle {summary['oracle_cost_mean']:.3f}, "
          f"cost ratio {summary['cost_ratio']:.3f} -> {folder}")
    _check_recordings([folder])


# ---------------------------------------------------------------------------- leaderboard
def cmd_leaderboard(write: bool = False, references: bool = False,
                    from_suite: Path | None = None) -> None:
    """Print the committed reference leaderboard (leaderboard/LEADERBOARD.md's table), made
    from its data files (leaderboard/*.csv).

    Args:
        write: write it to leaderboard/LEADERBOARD.md.
        references: first recompute leaderboard/references.csv (lhs and oracle on every task's
            evaluation states, deterministic) and record its commit and package versions.
        from_suite: first rewrite leaderboard/learned.csv's rows of the tasks this finished
            ``dacph suite`` folder ran (``make full`` does, after a version bump); the other
            tasks' rows stay.
    """
    from experiments.leaderboard import ROOT, MARKDOWN, main as board  # noqa: PLC0415

    print(board(write=write, references_=references, from_suite=from_suite), end="")
    if write:
        print(f"wrote {ROOT / MARKDOWN}")


# ---------------------------------------------------------------------------- view, demo
def cmd_view(path: tyro.conf.Positional[Path], web: bool = False, port: int = 9090) -> None:
    """Open a Rerun recording (.rrd), or every rollouts/*.rrd of a run directory, in the viewer.

    Args:
        path: an .rrd file or a run/report directory.
        web: serve the web viewer on localhost and print its URL instead of opening a window.
        port: port of the web viewer.
    """
    from experiments.recording import view  # noqa: PLC0415

    if web and not 1024 <= port <= 65535:
        raise ValueError(f"--port must be a TCP port in 1024..65535, got {port}")
    if not web and port != 9090:
        raise ValueError("--port applies to the web viewer only; add --web")
    status = view(path, web=web, port=port)
    if status != 0:  # the viewer failed: say so and exit non-zero
        raise ValueError(f"the Rerun viewer exited with status {status} (opening {path})")


def cmd_demo(seed: int = 0) -> None:
    """Closed-loop demo: every system with the LHS law and the oracle RHS vs u = B^+ Pi_c."""
    from experiments.demo import print_table, run_demo  # noqa: PLC0415

    if not 0 <= seed < 2**32:
        raise ValueError(f"--seed must be a whole number in 0..2**32-1, got {seed}")
    print_table(run_demo(seed))


def cmd_bench_core(step_time_only: bool = False) -> None:
    """Print the core numbers: parity, energy drift, port error, decay rates, step timings.

    Args:
        step_time_only: only the env step vs raw mj_step table (about 45 s).
    """
    from experiments.bench_core import main as bench  # noqa: PLC0415

    bench(step_time_only=step_time_only)


def cmd_bench_shield(episodes: int = 50) -> None:
    """The CBF-QP safety shield against uniformly random inputs: hard-limit violations with and
    without it, intervention rate and QP time (pendulum and arm2, nominal and OOD friction).

    Args:
        episodes: random-input episodes per row (with and without the shield).
    """
    from experiments.bench_shield import main as bench  # noqa: PLC0415

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    bench(episodes=episodes)


def cmd_bench_profile(tasks: tuple[str, ...] = (), method: str = "dac", episodes: int = 8) -> None:
    """Where a training run's time goes, by task (shortened runs of the full protocol's shape),
    with the update-FLOP limit and the run's time over it, extrapolated to the task's budget.

    Args:
        tasks: the tasks to profile (default: every task).
        method: the learned method to train (dac | e2e | residual).
        episodes: training episodes per run (>= 1).
    """
    from experiments.bench_profile import main as bench  # noqa: PLC0415
    from experiments.checks import check_whole  # noqa: PLC0415

    check_whole("--episodes", episodes, 1)
    bench(tasks=tasks, method=method, episodes=episodes)


def cmd_bench_sac(steps: int = 2000, sizes: tuple[int, ...] = (64, 256),
                  compile: bool = False, seeds: int = 5) -> None:
    """SAC env steps/s of this project (fast and TorchRL-loss updates) beside stable-baselines3's
    (the optional ``bench`` extra), with the compute limit of the update's matmuls.

    Args:
        steps: environment steps per measurement (the first 100 random, without updates).
        sizes: network widths; each runs with batch size = width (64x64/64, 256x256/256).
        compile: also measure the fast update under torch.compile (adds its compile time).
        seeds: also measure this many seeds as one seed batch against as many single runs
            (64x64 / 64 and 256x256 / 128; 0: not).
    """
    from experiments.bench_sac import main as bench  # noqa: PLC0415

    bench(steps=steps, sizes=sizes, compile=compile, seeds=seeds)


# ---------------------------------------------------------------------------- references
def cmd_references(tasks: tuple[str, ...] = (), optimum: bool = False,
                   states: tuple[int, ...] = (), table: bool = False) -> None:
    """Tune the classical references (pd, lqr) on each task and score them with lhs and the
    oracle on the evaluation states: leaderboard/baselines/<task>-v1.json. With --optimum,
    compute the known-plant optimum instead: leaderboard/optimum/<task>-v1.csv.

    Args:
        tasks: tasks (default: every task).
        optimum: compute the optimal reference (trajectory optimization on the true plant).
        states: with --optimum, only these evaluation state indices (0-49), written to a file
            of their own (``<task>-v1.partial.csv``) for checks.
        table: print the committed references' table (cost, anchored score and gap to the
            optimum of lhs, oracle, pd and lqr per task) and compute nothing.
    """
    tasks = tasks or tuple(ev.task_table())
    for t in tasks:
        ev.check_task(t)
    if table:
        if optimum or states:
            raise ValueError("--table prints the committed data; it takes no --optimum or --states")
        from experiments.anchored import reference_table  # noqa: PLC0415

        print(reference_table(tasks))
        return
    if optimum:
        from experiments.optimum import regenerate as optimum_regenerate  # noqa: PLC0415

        for p in optimum_regenerate(tasks, states=states or None):
            print(f"wrote {p}")
        return
    if states:
        raise ValueError("--states applies to --optimum only")
    from experiments.references import regenerate  # noqa: PLC0415

    for p in regenerate(tasks):
        print(f"wrote {p}")


# ---------------------------------------------------------------------------- main
from experiments.protocols.compare import CompareConfig, run_compare  # noqa: E402
from experiments.protocols.generalize import GeneralizeConfig, run_generalize  # noqa: E402
from experiments.protocols.hypotheses import HypothesesConfig, run_hypotheses  # noqa: E402
from experiments.protocols.paper import PaperConfig, run_paper  # noqa: E402
from experiments.protocols.suite import SuiteConfig, run_suite  # noqa: E402
from experiments.score import ScoreConfig, run_score  # noqa: E402
from experiments.attraction import AttractionConfig, run_attraction  # noqa: E402

#: verbs; a config dataclass (paper, compare) is parsed by tyro and then run in main()
VERBS: dict[str, Callable[..., object]] = {
    "list": cmd_list, "train": cmd_train, "eval": cmd_eval, "paper": PaperConfig,
    "compare": CompareConfig, "suite": SuiteConfig, "generalize": GeneralizeConfig,
    "hypotheses": HypothesesConfig, "score": ScoreConfig, "attraction": AttractionConfig,
    "leaderboard": cmd_leaderboard, "view": cmd_view, "demo": cmd_demo, "references": cmd_references,
    "bench-core": cmd_bench_core, "bench-profile": cmd_bench_profile, "bench-sac": cmd_bench_sac, "bench-shield": cmd_bench_shield,
}
_RUNNERS = {PaperConfig: run_paper, CompareConfig: run_compare, SuiteConfig: run_suite,
            GeneralizeConfig: run_generalize, HypothesesConfig: run_hypotheses,
            ScoreConfig: run_score, AttractionConfig: run_attraction}


def merge_repeated(argv: list[str], flag: str = "--env") -> list[str]:
    """``--env a=1 --env b=2`` as ``--env a=1 b=2``: repeated ``--env`` flags accumulate
    (tyro keeps only the last occurrence of a flag)."""
    values, rest, i, first = [], [], 0, None
    while i < len(argv):
        if argv[i] == flag:
            first = len(rest) if first is None else first
            i += 1
            while i < len(argv) and not argv[i].startswith("--"):
                values.append(argv[i])
                i += 1
        else:
            rest.append(argv[i])
            i += 1
    return rest if first is None else rest[:first] + [flag, *values] + rest[first:]


def main(argv: list[str] | None = None) -> int:
    # TorchRL logs every replay-buffer allocation at INFO; keep the terminal for the progress bar
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    argv = merge_repeated(list(sys.argv[1:] if argv is None else argv))
    try:
        parsed = tyro.extras.subcommand_cli_from_dict(VERBS, args=argv, prog="dacph",
                                                      description=__doc__.split("\n\n")[0])
        runner = _RUNNERS.get(type(parsed))
        if runner is not None:
            print(f"report: {runner(parsed)}")
    except (ValueError, FileNotFoundError, rd.RunDirError) as e:
        print(f"dacph: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except RunsFailed as e:
        print(f"dacph: error: {_one_line(e)}", file=sys.stderr)
        return 1
    return 0


def _one_line(e: BaseException) -> str:
    """The error's message on one line (a message's own line breaks become spaces)."""
    return " ".join(line.strip() for line in str(e).splitlines())


def _changed(a, b) -> list[str]:
    return [f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)]


def _print_done(run: Path) -> None:
    if rd.is_finished(run):
        s = rd.read_json(run / rd.SUMMARY)
        print(f"{run}: cost ratio {s['cost_ratio']:.3f} (eval {s['eval_cost_mean']:.2f}, oracle "
              f"{s['oracle_cost_mean']:.2f}), first within {ev.SUCCESS_RATIO:g}x oracle at "
              f"episode {s.get('episodes_to_threshold')}")
    else:
        print(f"{run}: stopped before the end; continue with `dacph train --resume {run}`")


if __name__ == "__main__":
    sys.exit(main())
