"""Where the long sweeps run: this process, a local process pool, or Ray (one machine or a cluster).

``agpt-eval run``, ``agpt-eval tune`` and ``tools/make_datasets.py`` hand their work to an
:class:`Executor` made by :func:`make_executor` (``--executor process|ray``, ``--ray-address``).
Work is a module-level function and a list of picklable items; results come back as
:class:`Done` (in completion order, :meth:`Executor.run`) or as plain values in item order
(:meth:`Executor.map`). Every item is run exactly once as far as the caller can tell: a worker
that dies mid-item is replaced and the item re-run (resubmitted to Ray, or a fresh process pool),
at most :data:`MAX_RETRIES` times, and the re-run is reported in :attr:`Done.attempts`. An
exception raised by the function itself is not retried: it reaches the caller (the evaluation
turns it into an error row before that).

This is the only module that imports Ray (the ``scale`` extra).
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import multiprocessing as mp
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("process", "ray")
#: How often an item is re-run after its worker died before the sweep gives up.
MAX_RETRIES = 3


class ExecutorError(Exception):
    """The executor cannot run the work (Ray missing, cluster unreachable, workers keep dying)."""


@dataclass(frozen=True, slots=True)
class Done(Generic[R]):
    """One finished item: its position in the input, the function's value, and how many times it
    was started (more than 1: its worker died and it was run again)."""

    index: int
    value: R
    attempts: int = 1


class Executor:
    """Runs ``fn(item)`` for every item. Subclasses implement :meth:`run`."""

    name = "serial"
    #: Worker slots (processes or Ray CPUs): how many items run at once.
    workers = 1

    def run(
        self, fn: Callable[[T], R], items: Sequence[T], order: Sequence[int] | None = None
    ) -> Iterator[Done[R]]:
        """Results in completion order; items are started in ``order`` (default: input order)."""
        for i in _order(items, order):
            yield Done(i, fn(items[i]))

    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[R]:
        """Values in item order (what a writer that must not depend on scheduling needs)."""
        waiting: dict[int, R] = {}
        nxt = 0
        for d in self.run(fn, items):
            waiting[d.index] = d.value
            while nxt in waiting:
                yield waiting.pop(nxt)
                nxt += 1

    def describe(self) -> str:
        return f"{self.name} ({self.workers} worker{'s' if self.workers != 1 else ''})"

    def close(self) -> None:
        """Releases what the executor started (a local Ray instance)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _order(items: Sequence[Any], order: Sequence[int] | None) -> list[int]:
    idx = list(range(len(items))) if order is None else list(order)
    if sorted(idx) != list(range(len(items))):
        raise ValueError("order must be a permutation of the item indices")
    return idx


#: Linux prctl option: the signal a process gets when the thread that started it ends.
_PR_SET_PDEATHSIG = 1


def ray_loaded() -> bool:
    """Ray's core library is loaded in this process (imported, perhaps initialised and shut
    down again). Its gRPC clients and threads do not survive a fork: a forked child dies in
    their destructors (SIGSEGV) or hangs in them at exit, so no pool forks from here."""
    return "ray" in sys.modules


def pool_start_method(requested: str) -> str:
    """The start method a pool really uses for ``requested``: ``fork`` only where the platform
    offers it and Ray has not been loaded in this process (:func:`ray_loaded`); else ``spawn``."""
    if requested not in mp.get_all_start_methods():
        return "spawn"
    if requested == "fork" and ray_loaded():
        return "spawn"
    return requested


def _end_with_parent(parent_pid: int) -> None:
    """Worker initializer: the worker ends when the process that started it dies, SIGKILL
    included (a killed ``agpt-eval`` must not leave its workers running at full CPU).

    On Linux the kernel sends SIGTERM when the parent goes (``PR_SET_PDEATHSIG``); elsewhere a
    daemon thread polls the parent's pid. Either way a parent already gone by the time the
    worker starts ends it at once. SIGTERM gets the default handler: a forked worker inherits
    its parent's (a rig's or Ray's), which does not end it."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)
    if not armed:

        def watch() -> None:
            while os.getppid() == parent_pid:
                threading.Event().wait(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="agpt-parent-watch", daemon=True).start()


class ProcessExecutor(Executor):
    """A local process pool (``jobs`` <= 1: this process). Spawned workers by default; ``fork``
    is cheaper where the parent already imported the simulator and holds no threads, and is
    used only where it is safe (never once Ray has been loaded here: :func:`pool_start_method`).
    Every worker ends when this process dies (:func:`_end_with_parent`)."""

    name = "process"

    def __init__(self, jobs: int, *, start_method: str = "spawn", window: int = 4) -> None:
        self.workers = max(1, jobs)
        self.requested_start_method = start_method
        self.window = max(1, window) * self.workers

    @property
    def start_method(self) -> str:
        """The start method the next pool uses (decided at each pool's start: Ray may have been
        loaded since this executor was made)."""
        return pool_start_method(self.requested_start_method)

    def run(
        self, fn: Callable[[T], R], items: Sequence[T], order: Sequence[int] | None = None
    ) -> Iterator[Done[R]]:
        todo = _order(items, order)
        if self.workers <= 1 or len(todo) <= 1:
            yield from super().run(fn, items, todo)
            return
        todo.reverse()  # popped from the end
        attempts = dict.fromkeys(todo, 0)
        ctx = mp.get_context(self.start_method)
        while todo:
            broken: list[int] = []
            with ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=ctx,
                initializer=_end_with_parent,
                initargs=(os.getpid(),),
            ) as pool:
                running: dict[Future[R], int] = {}
                self._fill(pool, fn, items, todo, running, attempts)
                while running:
                    finished, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        i = running.pop(fut)
                        try:
                            value = fut.result()
                        except BrokenProcessPool:
                            broken.append(i)
                            continue
                        yield Done(i, value, attempts[i])
                    if broken:
                        # A worker died: the pool is unusable. Whatever was in flight runs again
                        # in a fresh pool (which of them killed the worker cannot be told).
                        broken.extend(running.values())
                        running.clear()
                        break
                    self._fill(pool, fn, items, todo, running, attempts)
            for i in broken:
                if attempts[i] > MAX_RETRIES:
                    raise ExecutorError(
                        f"item {i}: its worker process died {attempts[i]} times; giving up"
                    )
                todo.append(i)

    def _fill(
        self,
        pool: ProcessPoolExecutor,
        fn: Callable[[T], R],
        items: Sequence[T],
        todo: list[int],
        running: dict[Future[R], int],
        attempts: dict[int, int],
    ) -> None:
        while todo and len(running) < self.window:
            i = todo.pop()
            attempts[i] += 1
            running[pool.submit(fn, items[i])] = i


class RayExecutor(Executor):
    """Ray tasks, on a local instance started here (``address`` None, ``num_cpus`` CPUs) or on an
    existing cluster (``address`` "auto", "ray://host:10001", ...). agpt must be installed on
    every node; items travel by value, so nothing else needs to be shared."""

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        *,
        num_cpus: int | None = None,
        max_retries: int = MAX_RETRIES,
        window: int = 4,
    ) -> None:
        try:
            import ray
        except ImportError as exc:
            raise ExecutorError(
                "--executor ray needs the scale extra: pip install 'agpt[scale]'"
            ) from exc
        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            try:
                ray.init(
                    address=address,
                    num_cpus=num_cpus if address is None else None,
                    include_dashboard=False,
                    configure_logging=True,
                    logging_level=logging.WARNING,
                    log_to_driver=True,
                )
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = address or "a local instance"
                raise ExecutorError(f"cannot start or reach Ray at {where}: {exc}") from exc
            self._owns = True
        self.address = address or "local"
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.max_retries = max_retries
        self.window = max(1, window) * self.workers
        # Ray's own task retries are off: the executor resubmits a run whose worker died, so
        # that every re-run is counted and reported (Ray cannot tell the caller it retried).
        self._task: Any = ray.remote(max_retries=0)(_apply)

    def describe(self) -> str:
        return f"ray at {self.address} ({self.workers} CPUs)"

    def run(
        self, fn: Callable[[T], R], items: Sequence[T], order: Sequence[int] | None = None
    ) -> Iterator[Done[R]]:
        ray = self._ray
        died = (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError)
        todo = _order(items, order)
        todo.reverse()  # popped from the end
        attempts = dict.fromkeys(todo, 0)
        running: dict[Any, int] = {}

        def fill() -> None:
            while todo and len(running) < self.window:
                i = todo.pop()
                attempts[i] += 1
                running[self._task.remote(fn, items[i])] = i

        try:
            fill()
            while running:
                ready, _ = ray.wait(list(running), num_returns=1)
                for ref in ready:
                    i = running.pop(ref)
                    try:
                        value = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        raise exc.as_instanceof_cause() from None
                    except died as exc:
                        if attempts[i] > self.max_retries:
                            raise ExecutorError(
                                f"item {i}: its Ray worker died {attempts[i]} times: {exc}"
                            ) from exc
                        todo.append(i)  # on a fresh worker, next
                        continue
                    yield Done(i, value, attempts[i])
                fill()
        finally:
            for ref in running:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns = False


def _apply(fn: Callable[[T], R], item: T) -> R:
    return fn(item)


def make_executor(
    kind: str = "process",
    *,
    jobs: int = 1,
    ray_address: str | None = None,
    start_method: str = "spawn",
) -> Executor:
    """``process``: a pool of ``jobs`` processes; ``ray``: a local Ray instance with ``jobs``
    CPUs, or the cluster at ``ray_address``."""
    if kind == "process":
        if ray_address:
            raise ExecutorError("--ray-address needs --executor ray")
        return ProcessExecutor(jobs, start_method=start_method)
    if kind == "ray":
        return RayExecutor(ray_address or None, num_cpus=max(1, jobs))
    raise ExecutorError(f"unknown executor {kind!r} (known: {', '.join(EXECUTORS)})")


def add_executor_args(p: argparse.ArgumentParser) -> None:
    """``--executor`` and ``--ray-address``, the same on every command that sweeps."""
    p.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="process",
        help="where the runs go: a local process pool (default) or Ray (the scale extra)",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="an existing Ray cluster ('auto', 'ray://host:10001'); default: start a local Ray",
    )
