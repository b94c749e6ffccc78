"""The SPARQL endpoint's worker threads: a small pool that never holds the station up at exit.

Why not :class:`concurrent.futures.ThreadPoolExecutor`: Python joins its threads when the
interpreter exits, whatever ``shutdown(wait=False)`` said, and a query the engine is still evaluating
cannot be interrupted (pyoxigraph has no cancellation; the endpoint's deadline is checked as the
answer is written, and a query that writes nothing for minutes — a large aggregate — never reaches
the check). One such query kept a whole test run's process alive after its last test, and would keep
``mtrr serve`` from stopping. These workers are daemon threads: at exit an analyst's unfinished
query is abandoned, which is all an analyst's query deserves once the station stops.
"""

from __future__ import annotations

import functools
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Executor, Future
from typing import Any, TypeVar

__all__ = ["QueryWorkers"]

T = TypeVar("T")

_Job = tuple["Future[Any]", Callable[[], Any]]


class QueryWorkers(Executor):
    """Up to ``max_workers`` daemon threads named ``{name}_N``, started as jobs arrive (an idle one is
    reused), each running ``initializer`` once first. ``submit`` after :meth:`shutdown` raises
    RuntimeError; ``shutdown(cancel_futures=True)`` cancels the jobs not yet started."""

    def __init__(self, max_workers: int, name: str, initializer: Callable[[], None] | None = None) -> None:
        if max_workers < 1:
            raise ValueError("max_workers must be at least 1")
        self._max = max_workers
        self._name = name
        self._initializer = initializer
        self._jobs: queue.SimpleQueue[_Job | None] = queue.SimpleQueue()
        self._idle = threading.Semaphore(0)
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._closed = False

    def submit(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> Future[T]:
        future: Future[T] = Future()
        with self._lock:
            if self._closed:
                raise RuntimeError("the endpoint's workers are shut down")
            self._jobs.put((future, functools.partial(fn, *args, **kwargs)))
            if not self._idle.acquire(blocking=False) and len(self._threads) < self._max:
                thread = threading.Thread(
                    target=self._work, name=f"{self._name}_{len(self._threads)}", daemon=True
                )
                self._threads.append(thread)
                thread.start()
        return future

    def _work(self) -> None:
        if self._initializer is not None:
            self._initializer()
        while True:
            job = self._jobs.get()
            if job is None:
                return
            future, fn = job
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(fn())
                except BaseException as exc:  # handed to the waiting request, as an executor does
                    future.set_exception(exc)
            del job, future, fn  # drop the answer before waiting for the next job
            self._idle.release()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._closed = True
            threads = list(self._threads)
        if cancel_futures:
            while True:
                try:
                    job = self._jobs.get_nowait()
                except queue.Empty:
                    break
                if job is not None:
                    job[0].cancel()
        for _ in threads:
            self._jobs.put(None)
        if wait:
            for thread in threads:
                thread.join()
