"""The worker pool: :func:`run_all` runs the job function it is handed on each configuration, on
a process pool on this machine or on Ray (``backend="ray"``, :mod:`experiments.ray_backend`); it
knows nothing of training (the protocols pass their own job, e.g.
``protocols.train.train_job``). Both backends share :mod:`experiments.workers` (worker setup,
tally, errors); a pool's workers end with it however it ends, Ctrl-C and SIGTERM included
(:func:`running`)."""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
from typing import Any, Callable, Iterator, Sequence

from experiments.workers import BackendError, RunTally, init_worker, worker_count

#: what every worker imports before its first job (torch, TorchRL, MuJoCo, Pinocchio: about 9 s
#: of CPU on the 2-core machine), once per driver process in the forkserver. The protocols
#: import torch only where a run starts (so that the CLI parses without it): the SAC agent is
#: named here for the workers to have it loaded.
WORKER_PRELOAD = ["experiments.protocols.train", "experiments.evaluate", "envs",
                  "agents.sac.agent"]


def worker_context():
    """The multiprocessing context of the process pools: ``forkserver`` where the platform has
    it, its server importing WORKER_PRELOAD once so that each pool's workers fork with those
    modules loaded instead of importing them again (a ``spawn`` worker pays the imports itself,
    at every pool); ``spawn`` elsewhere. Neither forks the driver, whose threads (progress bars,
    Ray, torch) a fork would copy mid-flight."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(WORKER_PRELOAD)  # no effect once this process's server runs
    return ctx


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """The process pool every protocol runs its jobs on: ``workers`` processes of
    ``worker_context``, each set up by ``init_worker``."""
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=worker_context(),
                                  initializer=init_worker)


@contextlib.contextmanager
def running(workers: int) -> Iterator[cf.ProcessPoolExecutor]:
    """A ``process_pool`` of ``workers`` processes whose workers end with the block, however
    it ends: interrupted (Ctrl-C; SIGTERM raises SystemExit here, see ``_sigterm_raises``) or
    failed, they are terminated at once (runs are atomic and resume); otherwise the pool is
    shut down once its jobs are done."""
    pool = process_pool(workers)
    restore = _sigterm_raises()
    try:
        yield pool
    except BaseException:
        # stop the workers now (the processes first: shutdown forgets them, ``_processes``
        # becomes None)
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        restore()
    pool.shutdown(wait=True)


@contextlib.contextmanager
def executor(backend: str, address: str | None, workers: int
             ) -> Iterator[Callable[..., cf.Future]]:
    """``submit(fn, *args)``, a Future of ``fn(*args)`` on a worker of ``backend`` (``fn``: a
    module-level function; the worker set up by ``init_worker``): a ``running`` process pool
    of ``workers`` processes, or one Ray task per call (one CPU each; a local Ray of
    ``workers`` CPUs or the cluster at ``address``, :func:`experiments.ray_backend.executor`).
    Either way the workers end with the block when it is interrupted or fails."""
    check_backend(backend, address)
    if backend == "ray":
        from experiments import ray_backend  # noqa: PLC0415

        with ray_backend.executor(address, workers) as submit:
            yield submit
        return
    with running(workers) as pool:
        yield pool.submit


#: the worker backends of :func:`run_all` (``--backend``)
BACKENDS = ("process", "ray")


def check_backend(backend: str, address: str | None) -> None:
    """Refuse a bad ``--backend`` / ``--address`` before anything runs or is written: an unknown
    backend, ``--address`` without Ray, Ray not installed, or an address that is not HOST:PORT
    (whether it answers is checked when :func:`run_all` connects, also before any run)."""
    if backend not in BACKENDS:
        raise BackendError(f"unknown backend {backend!r}; known backends: {', '.join(BACKENDS)}")
    if backend == "process":
        if address is not None:
            raise BackendError(f"--address {address} joins a Ray cluster and needs --backend ray; "
                               "the process backend runs on this machine only")
        return
    from experiments import ray_backend  # noqa: PLC0415

    ray_backend.require_ray()
    if address is not None:
        ray_backend.parse_address(address)


def plan_workers(backend: str, address: str | None, workers: int | None, runs: int
                 ) -> int | None:
    """How many runs go at a time on this machine (None on a Ray cluster: its size is not
    known before it is reached)."""
    return None if backend == "ray" and address is not None else worker_count(workers, runs)


def backend_description(backend: str, address: str | None, workers: int | None,
                        runs: int) -> str:
    """Where the runs ran, for the reports."""
    if backend == "ray" and address is not None:
        return f"the Ray cluster at {address} (one CPU per run)"
    n = worker_count(workers, runs)
    return f"a local Ray, {n} CPUs" if backend == "ray" else f"{n} worker processes"


def run_all(cfgs: Sequence[Any], job: Callable[[Any], Any], *,
            workers: int | None, progress: bool, desc: str = "compare",
            backend: str = "process", address: str | None = None,
            on_done: Callable[[int, dict[str, Any]], None] | None = None,
            groups: Sequence[Sequence[int]] | None = None) -> list[dict[str, Any]]:
    """Run ``job(cfg.to_dict())`` for every config (a TrainConfig: ``to_dict``, ``name``,
    ``task``, ``method``, ``seed``); one dict per run, in ``cfgs`` order. ``job`` is a
    module-level function (the workers import it by name) that returns (run directory, reused?,
    wall seconds). ``on_done(i, result)`` is called in this process as each run ends well,
    while the others go on (the suite reports a task as soon as its runs are in); what it
    raises ends the whole call, as an interruption does.

    ``backend="process"``: a process pool (``process_pool``) of ``workers`` processes (default
    ``os.cpu_count()``) on this machine. ``backend="ray"``: one Ray task per run (one CPU each,
    retried from its checkpoint when its worker dies), on a local Ray of ``workers`` CPUs or,
    with ``address``, on that cluster (:mod:`experiments.ray_backend`).

    ``groups``: lists of indices into ``cfgs`` (each config in one) that go to a worker as
    one job, ``job([cfg.to_dict() for each member])`` returning one (run directory, reused?,
    wall seconds) per member (a seed batch, ``protocols.batch.train_group_job``); a group
    that raises fails each of its runs with its error. ``workers`` then counts groups.

    A failing run does not stop the others; after all have ended, the failures are raised
    together (the finished runs stay on disk, so the next compare reuses them)."""
    check_backend(backend, address)
    units = [list(g) for g in groups] if groups is not None else [[i] for i in range(len(cfgs))]
    if groups is not None and sorted(i for g in units for i in g) != list(range(len(cfgs))):
        raise ValueError(f"groups must hold every one of the {len(cfgs)} configs once, got "
                         f"{units}")
    if backend == "ray":
        from experiments import ray_backend  # noqa: PLC0415

        return ray_backend.run_all(cfgs, job, workers=workers, progress=progress, desc=desc,
                                   address=address, on_done=on_done,
                                   groups=units if groups is not None else None)
    tally = RunTally(cfgs, progress=progress, desc=desc, on_done=on_done)
    try:
        with running(worker_count(workers, len(units))) as pool:
            futures = {pool.submit(job, unit_args(cfgs, g, groups is not None)): g
                       for g in units}
            for fut in cf.as_completed(futures):
                finish_unit(tally, futures[fut], fut.result, groups is not None)
    finally:
        tally.close()
    return tally.outcome()


def unit_args(cfgs: Sequence[Any], group: Sequence[int], grouped: bool,
              dict_of: Callable[[Any], dict[str, Any]] | None = None) -> Any:
    """The job's argument for one unit of :func:`run_all`: a config's dict, or with
    ``grouped`` the list of its members' dicts (``dict_of``: how a config becomes one)."""
    dict_of = dict_of or (lambda c: c.to_dict())
    return [dict_of(cfgs[i]) for i in group] if grouped else dict_of(cfgs[group[0]])


def finish_unit(tally: RunTally, group: Sequence[int], result: Callable[[], Any], grouped: bool,
                path: Callable[[int, str], Any] = lambda i, run: run) -> None:
    """Tally one unit's outcome: ``result()`` is its job's return value (or raises: every
    member fails with the error); ``path(i, run)`` names a member's run directory."""
    try:
        out = result()
    except Exception as e:  # noqa: BLE001 - reported with the runs' names
        for i in group:
            tally.fail(i, e)
        return
    for i, (run, reused, wall) in zip(group, out if grouped else [out]):
        tally.done(i, path(i, run), reused, wall)


def _sigterm_raises() -> Callable[[], None]:
    """Make SIGTERM (``kill PID``, a batch scheduler's stop) raise SystemExit in the pool's
    parent, so that the workers are terminated with it (by default the parent dies at once and
    its workers go on training as orphans); returns the function that puts the old handler
    back. A no-op outside the main thread, where signal handlers cannot be set."""
    import signal  # noqa: PLC0415
    import threading  # noqa: PLC0415

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(signum, frame):  # noqa: ARG001
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, stop)
    return lambda: signal.signal(signal.SIGTERM, old)
