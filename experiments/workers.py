"""What every backend of the worker pool shares (the process pool of :mod:`experiments.pool` and
:mod:`experiments.ray_backend` import it; it imports neither): the worker setup, the count of
workers, the tally of the runs' progress and results, and the errors a backend raises."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Sequence


class BackendError(ValueError):
    """A backend that cannot run: unknown, misconfigured, not installed or not reachable."""


class RunsFailed(RuntimeError):
    """Some runs of a pool raised (each named with its error); the others ended well and are
    on disk, so the next call reuses them."""

    def __init__(self, failures: Sequence[str], total: int) -> None:
        self.failures, self.total = list(failures), total
        # one line: each run's error with its own line breaks folded
        super().__init__(f"{len(self.failures)} of {total} runs failed (the others are finished "
                         "and will be reused): " + "; ".join(" ".join(f.split("\n"))
                                                             for f in self.failures))


def init_worker() -> None:
    """One torch thread per worker; TorchRL's info logging off (it would break the progress bar)."""
    import logging  # noqa: PLC0415

    import torch  # noqa: PLC0415

    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # only settable before the first parallel work of the process
        pass
    logging.getLogger("torchrl").setLevel(logging.WARNING)


def worker_count(workers: int | None, runs: int) -> int:
    """Parallel runs on this machine: ``workers`` (None: the CPU count), at most one per run."""
    return max(1, min(workers or os.cpu_count() or 1, runs))


class RunTally:
    """Progress bar, results and failures of a pool's runs (:func:`experiments.pool.run_all`),
    the same for every backend."""

    def __init__(self, cfgs: Sequence[Any], *, progress: bool, desc: str,
                 on_done: Callable[[int, dict[str, Any]], None] | None = None) -> None:
        from tqdm.auto import tqdm  # noqa: PLC0415

        self.cfgs = cfgs
        self.on_done = on_done
        self.results: dict[int, dict[str, Any]] = {}
        self.failed: list[str] = []
        # the bar counts the runs this call trains: a finished run that is read back (seconds)
        # leaves the total, so that it skews neither the rate nor the time left
        self.reused = 0
        self.bar = tqdm(total=len(cfgs), unit="run", desc=desc, disable=not progress,
                        dynamic_ncols=True)

    def _postfix(self, i: int, what: str = "") -> None:
        c = self.cfgs[i]
        self.bar.set_postfix_str(f"{c.task}/{c.method}/s{c.seed}{what}"
                                 + (f"; {self.reused} reused" if self.reused else ""),
                                 refresh=False)

    def done(self, i: int, run: str | Path, reused: bool, wall: float) -> None:
        self.results[i] = {"run": Path(run), "reused": reused, "wall_s": wall}
        if reused:
            self.reused += 1
            self.bar.total -= 1
            self._postfix(i, " (reused)")
            self.bar.refresh()
        else:
            self._postfix(i)
            self.bar.update(1)
        if self.on_done is not None:
            self.on_done(i, self.results[i])

    def fail(self, i: int, e: BaseException) -> None:
        c = self.cfgs[i]
        self.failed.append(f"{c.name}: {type(e).__name__}: {e}")
        self._postfix(i, " FAILED")
        self.bar.update(1)

    def close(self) -> None:
        if self.bar.total == 0 and self.reused:  # every run was read back: a full bar of them
            # (tqdm draws a total of 0 as no total at all, "0run")
            self.bar.total = self.bar.n = self.reused
            self.bar.bar_format = "{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}, all reused]"
            self.bar.refresh()
        self.bar.close()

    def outcome(self) -> list[dict[str, Any]]:
        """One dict per run in ``cfgs`` order, or every failure raised together."""
        if self.failed:
            raise RunsFailed(self.failed, len(self.cfgs))
        return [self.results[i] for i in range(len(self.cfgs))]
