"""The Ray backend of the worker pool (``dacph compare|suite|hypotheses|generalize --backend ray
[--address ADDR]``).

Each run is one Ray task that needs one CPU (``num_cpus=1``) and calls the same module-level job
as the process pool (``protocols.train.train_job``) after the same worker setup
(:func:`experiments.workers.init_worker`: one torch thread, TorchRL's info logging off).

Without an address a local Ray of ``workers`` CPUs (default ``os.cpu_count()``) starts in this
process and stops when the runs have ended; with one, the driver joins that cluster
(``ray start --head`` on its head node) and leaves it running. A Ray already initialized in
this process (``ray.init`` by the caller) is used as it is.

Where results land: every run writes its own run directory under ``cfg.out`` (made absolute
here, so a node whose working directory differs writes to the same place); the driver reads
them back and writes the reports. On a cluster that folder must be on a filesystem that every
node mounts at the same path, and every node needs the same installation of this project.

Failures: a run that raises is reported with the others at the end (Ray does not retry it, it
would fail the same way). A worker that dies (SIGKILL, out of memory, a lost node) is a system
failure: Ray runs the task again, up to :data:`MAX_RETRIES` times, and the job resumes the
interrupted run directory from its newest checkpoint (``provenance.run_state``: same
configuration, no summary.json yet), so the work before that checkpoint is kept and the rows
stay those of an uninterrupted run. Ctrl-C cancels every task that has not ended (their
workers are killed; runs are atomic and resume on the next start).
"""
from __future__ import annotations

import logging
import os
import socket
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from experiments.workers import BackendError, RunTally, init_worker

#: how often Ray runs a task again after its worker died (Ray's own default is 3 as well)
MAX_RETRIES = 3
#: seconds to wait for the cluster's port to answer before refusing the address
CONNECT_TIMEOUT_S = 5.0
INSTALL_HINT = "pip install -e '.[ray]' (`make install` installs it)"
START_HINT = ("start the cluster first: `ray start --head` on the head node (it listens on "
              "port 6379 unless given --port), `ray start --address=HEAD:6379` on the others, "
              "then pass --address HEAD:6379; without --address a local Ray starts on this "
              "machine")


def require_ray():
    """The ``ray`` module, or a BackendError naming the extra that installs it."""
    try:
        import ray  # noqa: PLC0415
    except ImportError as e:
        raise BackendError(f"--backend ray needs Ray, which is not installed ({e}); install "
                           f"the project's ray extra: {INSTALL_HINT}") from None
    return ray


def parse_address(address: str) -> tuple[str, int]:
    """``HOST:PORT`` (a Ray head node's GCS address) as (host, port), or a BackendError."""
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise BackendError(f"--address {address!r} is not HOST:PORT (a Ray head node's "
                           f"address, e.g. 10.0.0.5:6379)")
    return host, int(port)


def check_reachable(address: str) -> None:
    """Refuse an address whose port does not answer (``ray.init`` would wait for it forever)."""
    host, port = parse_address(address)
    try:
        socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise BackendError(f"cannot reach a Ray cluster at --address {address} "
                           f"({type(e).__name__}: {e}); {START_HINT}") from None


@contextmanager
def connected(address: str | None, workers: int | None) -> Iterator[Any]:
    """Ray, connected: joins ``address``, or starts a local Ray of ``workers`` CPUs; shuts down
    (local Ray) or disconnects (cluster) on exit whatever happened. A Ray already initialized
    in this process is used and left as it is."""
    ray = require_ray()
    if address is not None:
        check_reachable(address)
    if ray.is_initialized():
        if address is not None:
            raise BackendError(f"Ray is already initialized in this process; --address "
                               f"{address} cannot join another cluster (call ray.shutdown() "
                               f"first, or leave --address out to use this one)")
        yield ray
        return
    try:
        if address is not None:
            ray.init(address=address, logging_level=logging.WARNING)
        else:
            # address="local": a new Ray, never a cluster that `ray start` left on this
            # machine. Ray's note that a local cluster gets token authentication is for people
            # who start clusters; this one lives and dies with this process.
            # Its workers run at this process's niceness, as the process pool's do: Ray's
            # default of 15 starves the runs whenever anything else wants the cores. Ray adds
            # worker_niceness to the niceness its processes inherit from this one, so 0 keeps
            # this process's own.
            with _quiet("ray._private.authentication.authentication_token_setup"):
                ray.init(address="local", num_cpus=workers or os.cpu_count() or 1,
                         include_dashboard=False, logging_level=logging.WARNING,
                         _system_config={"worker_niceness": 0})
    except Exception as e:  # noqa: BLE001 - ConnectionError, RuntimeError (auth), ...
        ray.shutdown()
        where = f"join the Ray cluster at --address {address}" if address else "start a local Ray"
        hint = (f"; if that cluster uses token authentication, set RAY_AUTH_MODE=token and give "
                f"this machine its token (~/.ray/auth_token or RAY_AUTH_TOKEN); {START_HINT}"
                if address else "")
        raise BackendError(f"could not {where} ({type(e).__name__}: {e}){hint}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _run_one(job: Callable[[Any], Any], cfg_dict: Any) -> Any:
    """One run (or group of runs) in a Ray worker: the process pool's worker setup, then the
    job."""
    init_worker()
    return job(cfg_dict)


def run_all(cfgs: Sequence[Any], job: Callable[[Any], Any], *,
            workers: int | None, progress: bool, desc: str,
            address: str | None,
            on_done: Callable[[int, dict[str, Any]], None] | None = None,
            groups: Sequence[Sequence[int]] | None = None) -> list[dict[str, Any]]:
    """:func:`experiments.pool.run_all` on Ray: one task per config (or per group of
    ``groups``, its job given the members' dicts), results in ``cfgs`` order, ``on_done`` in
    the driver as each ends well, failures raised together at the end."""
    from experiments.pool import finish_unit, unit_args  # noqa: PLC0415

    units = [list(g) for g in groups] if groups is not None else [[i] for i in range(len(cfgs))]
    grouped = groups is not None

    def dict_of(c: Any) -> dict[str, Any]:
        d = c.to_dict()
        d["out"] = str(Path(c.out).resolve())  # the same folder from any working dir
        return d

    with connected(address, workers) as ray:
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(_run_one)
        refs: dict[Any, list[int]] = {}
        pending: list[Any] = []
        tally = RunTally(cfgs, progress=progress, desc=desc, on_done=on_done)
        try:
            for g in units:
                ref = task.options(name="+".join(cfgs[i].name for i in g)).remote(
                    job, unit_args(cfgs, g, grouped, dict_of))
                refs[ref] = g
                pending.append(ref)
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    def result(ref=ref):
                        try:
                            return ray.get(ref)
                        except ray.exceptions.RayTaskError as e:  # the job raised: its own error
                            raise (e.cause if isinstance(e.cause, BaseException) else e) from None

                    finish_unit(tally, refs[ref], result, grouped,
                                lambda i, run: _driver_path(run, cfgs[i].out))
        except BaseException:
            # Ctrl-C (or the driver failing): stop every task still queued or running
            _cancel(ray, pending)
            raise
        finally:
            tally.close()
    return tally.outcome()


def _call(fn: Callable[..., Any], *args: Any) -> Any:
    """One call in a Ray worker: the process pool's worker setup, then ``fn(*args)``."""
    init_worker()
    return fn(*args)


@contextmanager
def executor(address: str | None, workers: int | None) -> Iterator[Callable[..., Any]]:
    """:func:`experiments.pool.executor` on Ray: ``submit(fn, *args)`` runs ``fn(*args)`` as
    one Ray task of one CPU (run again, up to MAX_RETRIES times, when its worker dies) and
    returns its ``concurrent.futures.Future``. Paths in ``args`` are read on the node that runs
    the task: give them absolute. Every task not ended when the block is interrupted or fails
    is cancelled (its worker killed)."""
    with connected(address, workers) as ray:
        task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(_call)
        refs: list[Any] = []

        def submit(fn: Callable[..., Any], *args: Any):
            ref = task.remote(fn, *args)
            refs.append(ref)
            return ref.future()

        try:
            yield submit
        except BaseException:
            _cancel(ray, refs)
            raise


def _cancel(ray, refs) -> None:
    """Cancel every task of ``refs`` (its worker killed); those that ended meanwhile are
    skipped, so the interruption that called this is the one raised."""
    for ref in refs:
        try:
            ray.cancel(ref, force=True)
        except Exception:  # noqa: BLE001 - it ended meanwhile; keep the interruption
            pass


def _driver_path(run: str, out: Path) -> Path:
    """The run directory as the driver names it (``out`` as given, not resolved)."""
    try:
        return Path(out) / Path(run).relative_to(Path(out).resolve())
    except ValueError:
        return Path(run)


@contextmanager
def _quiet(name: str) -> Iterator[None]:
    log = logging.getLogger(name)
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)
