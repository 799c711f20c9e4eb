"""How every protocol that trains (compare, suite, hypotheses, generalize) starts its runs, in one
order: plan, lock, say, run, report.

1. **plan**: the backend is checked (``--backend``, ``--address``) and the state of every run's
   place is read (:func:`experiments.provenance.run_state`): a place that holds something else,
   another configuration's run, or a run made by other code or under another task design
   (its provenance, unless ``--reuse-stale``) is refused here, before anything runs or is
   written;
2. **lock**: the protocol's output folder is held for this process
   (:func:`experiments.rundirs.folder_lock`): a second protocol writing into it is refused;
3. **say**: the plan's line (:func:`experiments.planning.plan_line`: finished, interrupted, to
   train, and the time the rest should take);
4. **run**: the runs go to the worker pool (:func:`experiments.pool.run_all`), on this machine's
   processes or on Ray; an interruption (Ctrl-C, SIGTERM) ends the workers, and runs that raise
   are reported together at the end (:class:`experiments.workers.RunsFailed`), the others kept;
5. **report**: the protocol's own report of the runs' results, written while the folder is
   still held.

What the command line makes of a failure (``dacph``, :func:`experiments.cli.main`): input
refused at the plan (a ValueError: a RunDirError, a BackendError) is one line on stderr and
exit status 2; runs that failed while running are one line and exit status 1.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence, TypeVar

from experiments.planning import plan_line
from experiments.pool import check_backend, plan_workers, run_all
from experiments.provenance import run_state
from experiments.rundirs import CONFIG, folder_lock

R = TypeVar("R")
#: a run's result as the pool gives it: {"run": its directory, "reused": bool, "wall_s": float}
Result = dict[str, Any]


def plan(cfgs: Sequence[Any], provenance: Callable[[Any], dict[str, Any]] | None = None
         ) -> list[str]:
    """Each run's ``run_state`` ("new", "finished" or "interrupted"), or the first refusal's
    RunDirError. ``provenance(cfg)``: what the run would be made by now, checked against an
    existing run's own (a place with no run needs none)."""
    return [run_state(c, provenance(c) if provenance is not None
                      and (Path(c.out) / c.name / CONFIG).is_file() else None) for c in cfgs]


def launch(verb: str, out: Path, cfgs: Sequence[Any],
           job: Callable[[dict[str, Any]], tuple[str, bool, float]], *,
           report: Callable[[list[Result]], R], provenance: Callable[[Any], dict[str, Any]]
           | None = None, backend: str = "process", address: str | None = None,
           workers: int | None = None, progress: bool = True, desc: str | None = None,
           what: str = "runs", on_done: Callable[[int, Result], None] | None = None,
           groups: Sequence[Sequence[int]] | None = None) -> R:
    """Plan ``cfgs`` (TrainConfigs; ``provenance`` as :func:`plan` takes it), hold ``out`` for
    ``dacph verb``, print the plan's line (``what``: what the runs are, e.g. "runs in 3 tasks";
    with ``progress``), run ``job`` on every config on ``backend`` (``workers``, ``address``,
    ``desc``, ``on_done``: :func:`experiments.pool.run_all`'s) and return ``report(results)``,
    the results in ``cfgs`` order, still holding ``out``. ``groups``: the runs that go to a
    worker as one job (seed batches, :func:`experiments.protocols.batch.seed_groups`; ``job``
    then takes a list of dicts, :func:`experiments.pool.run_all`). With no config, nothing is
    said or run and ``report`` gets no result."""
    check_backend(backend, address)
    states = plan(cfgs, provenance)
    with folder_lock(out, verb):
        done: list[Result] = []
        if cfgs:
            if progress:
                units = len(groups) if groups is not None else len(cfgs)
                line = plan_line(states, what, cfgs=cfgs, workers=plan_workers(
                    backend, address, workers, units))
                # the jobs that still train: a batch of finished runs is only read
                todo = [g for g in groups or () if any(states[i] != "finished" for i in g)]
                left = sum(len(g) for g in todo)
                if len(todo) < left:
                    line += (f"; {left} runs in {len(todo)} jobs (seeds of one task and "
                             "method train as one batch)")
                print(line, flush=True)
            done = run_all(cfgs, job, workers=workers, progress=progress, desc=desc or verb,
                           backend=backend, address=address, on_done=on_done, groups=groups)
        return report(done)
