"""Where independent runs execute: in this process, a local process pool, or a Dask cluster.

Sweeps, batches of specs and Monte Carlo chunks are independent runs of a
picklable function on picklable items. :func:`make_runner` picks the engine:
``scheduler`` (``tcp://HOST:PORT``, or the environment variable
``MAGLEV_SCHEDULER``) sends them to a running ``dask.distributed`` cluster;
otherwise ``workers`` local processes (one: in this process). Workers only
return records; the submitting process writes every file.

A run whose worker dies (a killed process, a lost Dask worker) is submitted
once more; if that fails too it is reported as failed (:class:`RunOutcome`
with ``ok`` False) while the other runs finish. An exception raised by the
function itself is not retried (it would fail the same way). Progress lines
count runs done / running / queued / failed.

Dask workers started by a nanny (``dask worker``, ``LocalCluster``) run with
``MALLOC_TRIM_THRESHOLD_=65536``, which switches off glibc's dynamic mmap
threshold: every numpy array above 128 KiB is then mapped and unmapped anew,
and the same pipeline run costs 1.7-2x the CPU it costs in a plain process
(measured here: 0.59 s instead of 0.33 s per task of QR products on 200 x 200
arrays; a Dask sweep of the stage ran 1.07x faster than serial on 2 workers).
Each maglev task therefore sets the thresholds back in its worker process once
(:func:`tune_worker_malloc`: mmap above 64 MiB, trim above 128 MiB, glibc's
``mallopt``; nothing on other C libraries).
"""

from __future__ import annotations

import ctypes
import os
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import cloudpickle

from maglev_cli.errors import SpecError
from maglev_cli.progress import Progress, quiet

SCHEDULER_ENV = "MAGLEV_SCHEDULER"
"""Environment variable naming a Dask scheduler (``tcp://HOST:PORT``) when ``--scheduler`` is not given."""

MAX_TRIES = 2
"""Tries per run when its worker dies: the first and one retry."""


@dataclass(frozen=True)
class RunOutcome:
    """What became of one run: its value, or why it failed.

    Attributes
    ----------
    index : int
        Position of the item in the submitted sequence.
    ok : bool
        The function returned (``value`` holds its result).
    value : object
        The function's return value (None when not ok).
    error : str
        Why the run failed (empty when ok).
    tries : int
        How many times it was submitted.
    worker_lost : bool
        The failure was a dead worker (twice), not an exception of the function.
    """

    index: int
    ok: bool
    value: Any = None
    error: str = ""
    tries: int = 1
    worker_lost: bool = False


class _Counter:
    """Done / running / queued / failed counts, reported on the progress channel."""

    def __init__(self, total: int, workers: int, progress: Progress, label: str):
        self.total, self.workers, self.progress, self.label = total, workers, progress, label
        self.done = self.failed = 0

    def finished(self, ok: bool) -> None:
        if ok:
            self.done += 1
        else:
            self.failed += 1
        left = self.total - self.done - self.failed
        running = min(left, self.workers)
        self.progress(f"  [{self.label}] {self.done} done, {running} running, {left - running} queued, "
                      f"{self.failed} failed (of {self.total})")


class SerialRunner:
    """Runs every item in this process, one after another (``workers == 1``)."""

    workers = 1
    kind = "serial"
    description = "this process"

    def map(self, fn: Callable, items: Sequence, progress: Progress = quiet, label: str = "runs",
            on_result: Callable[[RunOutcome], None] | None = None) -> list[RunOutcome]:
        """Run ``fn`` on each item; outcomes in item order (see :meth:`LocalPoolRunner.map`)."""
        count = _Counter(len(items), 1, progress, label)
        out = []
        for i, item in enumerate(items):
            try:
                outcome = RunOutcome(i, True, fn(item))
            except Exception as exc:  # the function's own failure: reported, the others go on
                outcome = RunOutcome(i, False, error=f"{type(exc).__name__}: {exc}")
            out.append(outcome)
            count.finished(outcome.ok)
            if on_result is not None:
                on_result(outcome)
        return out


def _call_pickled(payload: bytes) -> bytes:
    """Worker side of the local pool: ``fn(item)`` with both ways through cloudpickle.

    python-control systems hold lambdas, which the standard pickle refuses; cloudpickle (a dependency of
    Dask) carries them, as Dask itself does.
    """
    fn, item = cloudpickle.loads(payload)
    return cloudpickle.dumps(fn(item))


class LocalPoolRunner:
    """A pool of ``workers`` local processes; a pool broken by a dead worker is replaced and its runs retried."""

    kind = "local"

    def __init__(self, workers: int):
        self.workers = int(workers)
        self.description = f"{self.workers} local processes"

    def map(self, fn: Callable, items: Sequence, progress: Progress = quiet, label: str = "runs",
            on_result: Callable[[RunOutcome], None] | None = None) -> list[RunOutcome]:
        """Run ``fn`` on each item in the pool.

        Parameters
        ----------
        fn : callable
            A picklable function of one item.
        items : sequence
            Picklable items.
        progress : callable
            Receives a done / running / queued / failed line after each finished run.
        label : str
            What the progress lines call the runs.
        on_result : callable, optional
            Called with each :class:`RunOutcome` as it arrives (in completion order).

        Returns
        -------
        list of RunOutcome
            In item order.
        """
        count = _Counter(len(items), self.workers, progress, label)
        outcomes: dict[int, RunOutcome] = {}
        tries = {i: 0 for i in range(len(items))}
        todo = list(range(len(items)))
        while todo:
            lost: list[int] = []
            with ProcessPoolExecutor(max_workers=min(self.workers, len(todo))) as pool:
                futures: dict[Future, int] = {}
                for i in todo:
                    tries[i] += 1
                    futures[pool.submit(_call_pickled, cloudpickle.dumps((fn, items[i])))] = i
                pending = set(futures)
                while pending:
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        i = futures[fut]
                        try:
                            outcome = RunOutcome(i, True, cloudpickle.loads(fut.result()), tries=tries[i])
                        except BrokenProcessPool as exc:
                            if tries[i] < MAX_TRIES:
                                lost.append(i)
                                continue
                            outcome = RunOutcome(i, False, error=f"worker died twice ({exc})", tries=tries[i],
                                                 worker_lost=True)
                        except Exception as exc:
                            outcome = RunOutcome(i, False, error=f"{type(exc).__name__}: {exc}", tries=tries[i])
                        outcomes[i] = outcome
                        count.finished(outcome.ok)
                        if on_result is not None:
                            on_result(outcome)
            if lost:
                progress(f"  [{label}] a worker died; retrying {len(lost)} run(s) in a new pool")
            todo = sorted(lost)
        return [outcomes[i] for i in range(len(items))]


_MALLOC_TUNED = False


def tune_worker_malloc() -> bool:
    """Restore large-array allocation speed in a Dask worker (glibc's mmap and trim thresholds), once per process.

    Returns
    -------
    bool
        True when the thresholds were set (glibc), False where ``mallopt`` is not available.
    """
    global _MALLOC_TUNED
    if _MALLOC_TUNED:
        return True
    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3  # glibc malloc.h
        ok = bool(libc.mallopt(m_mmap_threshold, 64 * 2**20)) and bool(libc.mallopt(m_trim_threshold, 128 * 2**20))
    except (OSError, AttributeError):
        ok = False
    _MALLOC_TUNED = ok
    return ok


def _dask_task(fn: Callable, item: Any) -> Any:
    """A maglev task in a Dask worker: the malloc thresholds restored, then ``fn(item)``."""
    tune_worker_malloc()
    return fn(item)


class DaskRunner:
    """Runs on a running ``dask.distributed`` cluster; a run whose worker is lost is resubmitted once."""

    kind = "dask"

    def __init__(self, address: str):
        try:
            from distributed import Client  # the optional engine: imported only when a scheduler is named
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise SpecError("--scheduler", f"dask.distributed is not installed ({exc})") from None
        try:
            self.client = Client(address, timeout=10, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise SpecError("--scheduler", f"cannot reach the Dask scheduler at {address} ({exc})") from None
        self.address = address
        self.workers = max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))
        self.description = f"Dask scheduler {address} ({self.workers} worker threads)"

    def close(self) -> None:
        """Disconnect from the scheduler (the cluster keeps running)."""
        self.client.close()

    def map(self, fn: Callable, items: Sequence, progress: Progress = quiet, label: str = "runs",
            on_result: Callable[[RunOutcome], None] | None = None) -> list[RunOutcome]:
        """Run ``fn`` on each item on the cluster (see :meth:`LocalPoolRunner.map`)."""
        from distributed import as_completed

        count = _Counter(len(items), self.workers, progress, label)
        tries = {i: 1 for i in range(len(items))}
        stamp = f"{time.time_ns()}"
        futures = {self.client.submit(_dask_task, fn, item, pure=False, key=f"maglev-{label}-{stamp}-{i}-1"): i
                   for i, item in enumerate(items)}
        with self.client.as_current():  # as_completed finds its client as the current one
            return self._collect(fn, items, futures, as_completed(list(futures)), tries, stamp, count, progress,
                                 label, on_result)

    def _collect(self, fn, items, futures, stream, tries, stamp, count, progress, label, on_result) -> list[RunOutcome]:
        """Outcomes as the futures finish; a future whose worker was lost is resubmitted once."""
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker

        outcomes: dict[int, RunOutcome] = {}
        for fut in stream:
            i = futures[fut]
            try:
                value = fut.result()
                outcome = RunOutcome(i, True, value, tries=tries[i])
            except (KilledWorker, FutureCancelledError, OSError) as exc:
                if tries[i] < MAX_TRIES:
                    tries[i] += 1
                    progress(f"  [{label}] run {i} lost its worker ({type(exc).__name__}); retrying")
                    again = self.client.submit(_dask_task, fn, items[i], pure=False,
                                               key=f"maglev-{label}-{stamp}-{i}-{tries[i]}")
                    futures[again] = i
                    stream.add(again)
                    continue
                outcome = RunOutcome(i, False, error=f"worker lost twice ({type(exc).__name__}: {exc})",
                                     tries=tries[i], worker_lost=True)
            except Exception as exc:
                outcome = RunOutcome(i, False, error=f"{type(exc).__name__}: {exc}", tries=tries[i])
            outcomes[i] = outcome
            count.finished(outcome.ok)
            if on_result is not None:
                on_result(outcome)
        return [outcomes[i] for i in range(len(items))]


def make_runner(workers: int | None = None, scheduler: str | None = None):
    """The engine for independent runs.

    Parameters
    ----------
    workers : int, optional
        Local processes (1: in this process; None: the machine's cores). Ignored with a scheduler.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler; None: the ``MAGLEV_SCHEDULER`` environment
        variable if set, else local processes.

    Returns
    -------
    SerialRunner, LocalPoolRunner or DaskRunner
        An object with ``map(fn, items, progress, label, on_result) -> list[RunOutcome]``, ``workers``,
        ``kind`` and ``description``.

    Raises
    ------
    SpecError
        A scheduler address that is not ``tcp://HOST:PORT`` or cannot be reached, or ``workers < 1``.
    """
    scheduler = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if scheduler:
        if not scheduler.startswith("tcp://") or ":" not in scheduler[len("tcp://"):]:
            raise SpecError("--scheduler", f"{scheduler!r} is not a Dask scheduler address tcp://HOST:PORT")
        return DaskRunner(scheduler)
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 1:
        raise SpecError("--jobs", f"{workers} workers; give 1 or more")
    return SerialRunner() if workers == 1 else LocalPoolRunner(workers)


def close_runner(runner) -> None:
    """Release a runner's connection (a Dask client); nothing for local runners.

    Parameters
    ----------
    runner : SerialRunner, LocalPoolRunner or DaskRunner

    Returns
    -------
    None
    """
    close = getattr(runner, "close", None)
    if close is not None:
        close()
