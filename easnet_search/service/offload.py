"""Where the service runs its work: blocking work off the event loop (``Offload``: CPU-heavy work in the app's
bounded pool, small file I/O apart, so a pool busy building never delays cached answers), one computation per key
at a time (``SingleFlight``, ``MemoLRU``), and the builds behind the answers (``BuildTracker``).

A ``BuildTracker`` holds, per cache key, the build task in flight in this process (one at most) and the reason
of the last failed one, so that ``GET /subnet/{id}`` and the downloads can say "building" or "failed: <why>" and
the next ``POST`` retries. What is on disk (the cache entry) is the truth for "ready".
"""

from __future__ import annotations

import asyncio
import contextvars
import functools
import logging
import weakref
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Hashable
from concurrent.futures import Executor
from typing import Any, Generic, Literal, TypeVar

T = TypeVar("T")
K = TypeVar("K", bound=Hashable)
V = TypeVar("V")

log = logging.getLogger(__name__)

FilesState = Literal["ready", "building", "failed", "not_built"]
#: failures remembered (the oldest forgotten first); a failure only informs, a POST retries anyway
MAX_FAILURES = 1024


def remember(memo: dict[K, V], key: K, value: V, bound: int) -> None:
    """``memo[key] = value`` as its newest item, the oldest forgotten beyond ``bound`` items."""
    memo.pop(key, None)
    memo[key] = value
    while len(memo) > bound:
        memo.pop(next(iter(memo)))


class Offload:
    """Runs blocking work off the event loop: CPU-heavy work in the app's bounded pool, small file I/O apart."""

    def __init__(self, executor: Executor, builds: Executor | None = None) -> None:
        self.executor = executor
        #: the threads that wait on builds: apart, so that searches never queue behind builds
        self.builds = builds if builds is not None else executor
        #: ``soon``'s work in flight -> whether it was asked for again meanwhile
        self._soon: dict[Callable[[], object], bool] = {}
        self._tasks: set[asyncio.Task[None]] = set()

    async def cpu(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` in the pool for search, extraction and export (``EASNET_WORKER_THREADS``)."""
        # with the caller's context, so log lines of the work carry the request's id
        call = functools.partial(contextvars.copy_context().run, fn, *args)
        return await asyncio.get_running_loop().run_in_executor(self.executor, call)

    async def io(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` (quick file work) in asyncio's default thread pool."""
        return await asyncio.to_thread(fn, *args)

    def soon(self, fn: Callable[[], object]) -> None:
        """``fn()`` in the I/O threads without waiting for it, one run at a time: asked while it runs, it runs once
        more after (so work queued during a run is not left behind). Failures are logged."""
        if fn in self._soon:
            self._soon[fn] = True
            return
        self._soon[fn] = False
        task = asyncio.get_running_loop().create_task(self._run_soon(fn))
        self._tasks.add(task)  # held until done: the loop keeps only weak references to tasks
        task.add_done_callback(self._tasks.discard)

    async def _run_soon(self, fn: Callable[[], object]) -> None:
        try:
            while True:
                try:
                    await self.io(fn)
                except Exception:  # noqa: BLE001 - background upkeep: say so, never break a request
                    log.exception("background work %r failed", fn)
                if not self._soon.get(fn):
                    return
                self._soon[fn] = False
        finally:
            self._soon.pop(fn, None)

    async def drain(self) -> None:
        """Wait for ``soon``'s work in flight (at shutdown)."""
        while self._tasks:
            await asyncio.gather(*list(self._tasks), return_exceptions=True)


class SingleFlight(Generic[K, T]):
    """At most one computation per key at a time, awaited by every caller of that key (as a task of its own: a
    cancelled request does not cancel it for the others)."""

    def __init__(self) -> None:
        self._inflight: dict[K, asyncio.Task[T]] = {}

    async def run(self, key: K, compute: Callable[[], Awaitable[T]]) -> T:
        """The result of ``compute()`` for ``key``, started only if no call for ``key`` is in flight."""
        task = self._inflight.get(key)
        if task is None:
            task = asyncio.ensure_future(compute())
            self._inflight[key] = task
            task.add_done_callback(lambda t: self._done(key, t))
        return await asyncio.shield(task)

    def _done(self, key: K, task: asyncio.Task[T]) -> None:
        if self._inflight.get(key) is task:
            del self._inflight[key]
        if not task.cancelled():
            task.exception()  # retrieved: the awaiting callers re-raise it

    def __len__(self) -> int:
        """How many keys are in flight."""
        return len(self._inflight)


class MemoLRU(Generic[K, T]):
    """An in-memory LRU memo of async computations, with single-flight per key."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[K, T] = OrderedDict()
        self._flight: SingleFlight[K, T] = SingleFlight()

    async def get(self, key: K, compute: Callable[[], Awaitable[T]]) -> T:
        """The memoised value of ``key``, computing it (once) when absent."""
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]

        async def compute_and_store() -> T:
            value = await compute()
            if self.size > 0:
                self._items[key] = value
                while len(self._items) > self.size:
                    self._items.popitem(last=False)
            return value

        return await self._flight.run(key, compute_and_store)

    def __len__(self) -> int:
        """How many values are memoised."""
        return len(self._items)


class BuildTracker:
    """Build tasks in flight per cache key, and why the last build of each key failed."""

    def __init__(self) -> None:
        self._tasks: dict[str, asyncio.Task[Any]] = {}
        self._failures: dict[str, str] = {}
        self._settled: weakref.WeakSet[asyncio.Task[Any]] = weakref.WeakSet()

    def start(self, key: str, build: Callable[[], Awaitable[Any]]) -> asyncio.Task[Any]:
        """The task building ``key``: the one in flight, or a new one running ``build()`` (a retry after a failure)."""
        task = self._tasks.get(key)
        if task is not None and not task.done():
            return task
        self._failures.pop(key, None)
        task = asyncio.ensure_future(build())
        self._tasks[key] = task
        task.add_done_callback(lambda t: self._finished(key, t))
        return task

    def _finished(self, key: str, task: asyncio.Task[Any]) -> None:
        if task in self._settled:  # settled early by ``state``: its done callback has nothing left to do
            return
        self._settled.add(task)
        if self._tasks.get(key) is task:
            del self._tasks[key]
        if not task.cancelled() and (exc := task.exception()) is not None:
            remember(self._failures, key, f"{type(exc).__name__}: {exc}", MAX_FAILURES)

    def state(self, key: str) -> tuple[FilesState, str | None]:
        """``building``, ``failed`` (with its reason) or ``not_built``; "ready" is the cache's to say."""
        task = self._tasks.get(key)
        if task is not None:
            if not task.done():
                return "building", None
            # ended, and its done callback not run yet (it runs on a later turn of the loop): settle it now, so a
            # failure is never reported as "not_built" in between
            self._finished(key, task)
        reason = self._failures.get(key)
        return ("not_built", None) if reason is None else ("failed", reason)

    async def close(self) -> None:
        """Cancel the builds in flight (their staging folders are cleaned at the next start)."""
        tasks = [t for t in self._tasks.values() if not t.done()]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
