"""Executors: where the points run. ``local``: a process pool on this machine; ``dask``: a
dask.distributed cluster (the one at ``--scheduler``, else a local cluster of ``--workers``
processes). Both send :class:`.worker.PointTask` (config text and overrides) and get back
:class:`.worker.PointOutcome`; each worker process is started once and runs many points.

``run(tasks, window, function=run_point)`` yields results as tasks finish, with at most ``window``
tasks submitted and not yet returned, so memory stays bounded however many points the sweep has
(``function`` is :func:`.worker.run_point`, or :func:`.worker.check_points` for the validation).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator

from fpend.errors import UsageError

from .worker import PointOutcome, PointTask, initialize, run_point, warm_up


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


_MAX_POINTS_PER_TASK = 8  # points handed to a worker in one task (fewer round trips through the executor)
_TASKS_PER_WORKER = 8  # ... while every worker still gets at least this many tasks
_TAIL_TASKS_PER_WORKER = 2  # near the end, a task takes at most this share of what is left per worker


def points_per_task(todo: int, workers: int) -> int:
    """How many points go to a worker in one task (at most; :func:`tapered` sends fewer at the
    end): each round trip through the executor costs the parent's pool threads about half a
    millisecond of CPU (queues, wake-ups, pickling) and the worker some more, so a task takes up to
    ``_MAX_POINTS_PER_TASK`` points, as long as every worker still gets ``_TASKS_PER_WORKER``
    tasks to share out the sweep (a short sweep sends its points one by one)."""
    return max(1, min(_MAX_POINTS_PER_TASK, todo // (_TASKS_PER_WORKER * workers)))


def tapered(tasks: Iterable[PointTask], todo: int, workers: int) -> Iterator[tuple[PointTask, ...]]:
    """``tasks`` (``todo`` of them) in tuples of :func:`points_per_task` points while many are
    left, then smaller ones (guided scheduling: a tuple takes at most 1/``_TAIL_TASKS_PER_WORKER``
    of what is left per worker, down to single points), so that the workers run out of work
    together: a large last task would leave the other workers idle while it runs. Which points
    go together never changes a point's bits (:func:`.stages.run_points`)."""
    size = points_per_task(todo, workers)
    left = todo
    batch: list[PointTask] = []
    for task in tasks:
        if not batch:
            want = max(1, min(size, left // (_TAIL_TASKS_PER_WORKER * workers)))
        batch.append(task)
        if len(batch) == want:
            left -= want
            yield tuple(batch)
            batch = []
    if batch:
        yield tuple(batch)


class LocalExecutor:
    """A pool of worker processes (spawned: nothing of this process is inherited but the env)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or default_workers()
        self._pool = None
        self._warming: list = []
        self.slots = None  # .transfer.SharedSlots: the points' outcomes come back through shared memory

    def __enter__(self) -> LocalExecutor:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from .transfer import SharedSlots

        context = multiprocessing.get_context("spawn")
        self.slots = SharedSlots(context)
        self._pool = ProcessPoolExecutor(self.workers, mp_context=context, initializer=initialize,
                                         initargs=(self.slots,))
        # one warm-up task per worker: every process is spawned now and imports fpend while the
        # parent validates the points (the futures are not waited for)
        self._warming = [self._pool.submit(warm_up) for _ in range(self.workers)]
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        pool, self._pool = self._pool, None
        processes = list(getattr(pool, "_processes", {}).values())
        if exc_type is None:
            # every task has come back: the workers hold nothing, so they are stopped rather than
            # left to tear their interpreters down (numba and LLVM make that take up to a second)
            pool.shutdown(wait=False)
        else:  # interrupted: drop what is queued, stop what runs (its point stays undone)
            pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            process.terminate()
        for process in processes:
            process.join(5)
        if self.slots is not None:
            self.slots.close()
        return False

    def offer_slots(self, body_bytes: int, count: int) -> None:
        """``count`` shared slots for outcomes of about ``body_bytes`` (one per point in flight, and
        one more per worker): a point's arrays then come back without going through the pool's pipe."""
        self.slots.offer(body_bytes, count)

    def run(self, tasks: Iterable[PointTask], window: int, function=run_point) -> Iterator[PointOutcome]:
        import queue

        # each future puts itself on ``finished`` when it is done (in the pool's thread): taking
        # the next one is a single blocking get, not a wait over every pending future
        finished: queue.SimpleQueue = queue.SimpleQueue()
        # the next tasks are handed over ``burst`` at a time, as soon as fewer than ``window``
        # are out (before the result is yielded, so that the workers have work meanwhile): one
        # wake-up of the pool's manager thread and its feeder for all of them; at most
        # ``window + burst - 1`` are out at once
        burst = max(1, window // self.workers)
        upcoming = iter(tasks)
        pending = self._submit(upcoming, window, function, finished)
        while pending:
            done = finished.get()
            pending -= 1
            if pending < window:
                pending += self._submit(upcoming, burst, function, finished)
            yield done.result()

    def _submit(self, tasks: Iterator[PointTask], count: int, function, finished) -> int:
        """Submit up to ``count`` of ``tasks``, each future put on ``finished`` when done; how many."""
        submitted = 0
        for task in tasks:
            self._pool.submit(function, task).add_done_callback(finished.put)
            submitted += 1
            if submitted == count:
                break
        return submitted


class DaskExecutor:
    """dask.distributed: the cluster at ``scheduler`` (an address such as tcp://host:8786, or a
    scheduler file path), else a local cluster of ``workers`` single-threaded processes."""

    name = "dask"

    def __init__(self, workers: int | None = None, scheduler: str | None = None) -> None:
        self.workers = workers or default_workers()
        self.scheduler = scheduler
        self._client = None
        self._cluster = None

    def __enter__(self) -> DaskExecutor:
        try:
            import distributed
        except ImportError:
            raise UsageError("--executor dask needs dask.distributed: pip install 'fpend[dask]'") from None
        import logging

        if self.scheduler:
            try:
                if os.path.isfile(self.scheduler):
                    self._client = distributed.Client(scheduler_file=self.scheduler, timeout="30s")
                else:
                    self._client = distributed.Client(self.scheduler, timeout="30s")
            except (OSError, TimeoutError) as err:
                raise UsageError(f"--scheduler {self.scheduler}: cannot connect ({err})") from None
            self.workers = len(self._client.scheduler_info().get("workers", {})) or self.workers
        else:
            self._cluster = distributed.LocalCluster(
                n_workers=self.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self._client = distributed.Client(self._cluster)
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        return False

    def run(self, tasks: Iterable[PointTask], window: int, function=run_point) -> Iterator[PointOutcome]:
        from distributed import as_completed

        futures = as_completed()
        submitted = 0
        iterator = iter(tasks)
        for task in iterator:
            futures.add(self._client.submit(function, task, pure=False))
            submitted += 1
            if submitted >= window:
                break
        for future in futures:
            outcome = future.result()
            future.release()
            yield outcome
            task = next(iterator, None)
            if task is not None:
                futures.add(self._client.submit(function, task, pure=False))


class InProcessExecutor:
    """The points one after another in this process (no workers to start): for commands that
    run a few points of their own, such as `fpend surface` (one point per alpha)."""

    name = "in-process"
    workers = 1

    def __enter__(self) -> InProcessExecutor:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        return False

    def run(self, tasks: Iterable[PointTask], window: int, function=run_point) -> Iterator[PointOutcome]:
        for task in tasks:
            yield function(task)


EXECUTORS = {"local": LocalExecutor, "dask": DaskExecutor}


def map_points(tasks: Iterable[PointTask], workers: int | None = None) -> Iterator[PointOutcome]:
    """Run point tasks on the sweep's executors (``workers`` None or 1: in this process, else a
    local pool of that many) and yield the outcomes in point order."""
    executor = InProcessExecutor() if not workers or workers == 1 else LocalExecutor(workers)
    with executor:
        held: dict[int, PointOutcome] = {}
        tasks = list(tasks)
        order = iter(sorted(t.point for t in tasks))
        wanted = next(order, None)
        for outcome in executor.run(tasks, window=4 * executor.workers):
            held[outcome.point] = outcome
            while wanted is not None and wanted in held:
                yield held.pop(wanted)
                wanted = next(order, None)


def make_executor(name: str, workers: int | None, scheduler: str | None):
    if name not in EXECUTORS:
        raise UsageError(f"--executor {name!r}: expected one of {', '.join(EXECUTORS)}")
    if scheduler and name != "dask":
        raise UsageError("--scheduler needs --executor dask")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    return DaskExecutor(workers, scheduler) if name == "dask" else LocalExecutor(workers)
