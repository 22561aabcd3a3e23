"""Builds that run behind the answers: started by ``POST /subnet``, never awaited by it unless asked.

A ``BuildTracker`` holds, per cache key, the build task in flight in this process (one at most: single-flight)
and the reason of the last failed one, so that ``GET /subnet/{id}`` and the downloads can say "building" or
"failed: <why>" and the next ``POST`` retries. What is on disk (the cache entry) is the truth for "ready".
"""

from __future__ import annotations

import asyncio
import logging
import time
import weakref
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Literal

log = logging.getLogger(__name__)

FilesState = Literal["ready", "building", "failed", "not_built"]
#: failures remembered (the oldest forgotten first); a failure only informs, a POST retries anyway
MAX_FAILURES = 1024


@dataclass(frozen=True)
class Failure:
    """Why the last build of a key failed, and when."""

    reason: str
    at: float


class BuildTracker:
    """Build tasks in flight per cache key, and the last failure of each key."""

    def __init__(self) -> None:
        self._tasks: dict[str, asyncio.Task[Any]] = {}
        self._failures: dict[str, Failure] = {}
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
        if task in self._settled:  # settled early by ``failure``: its done callback has nothing left to do
            return
        self._settled.add(task)
        if self._tasks.get(key) is task:
            del self._tasks[key]
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            self._failures[key] = Failure(f"{type(exc).__name__}: {exc}", time.time())
            while len(self._failures) > MAX_FAILURES:
                self._failures.pop(next(iter(self._failures)))

    def building(self, key: str) -> bool:
        """Whether a build of ``key`` runs in this process now."""
        task = self._tasks.get(key)
        return task is not None and not task.done()

    def failure(self, key: str) -> Failure | None:
        """The last failure of ``key`` in this process, unless a build was started since."""
        task = self._tasks.get(key)
        if task is not None and task.done():
            # ended, and its done callback not run yet (it runs on a later turn of the loop): settle it now, so a
            # failure is never reported as "not_built" in between
            self._finished(key, task)
        return self._failures.get(key)

    def state(self, key: str) -> tuple[FilesState, str | None]:
        """``building``, ``failed`` (with its reason) or ``not_built``; "ready" is the cache's to say."""
        if self.building(key):
            return "building", None
        failure = self.failure(key)
        if failure is not None:
            return "failed", failure.reason
        return "not_built", None

    def __len__(self) -> int:
        """How many builds run now."""
        return sum(not t.done() for t in self._tasks.values())

    async def close(self) -> None:
        """Cancel the builds in flight (their staging folders are cleaned at the next start)."""
        tasks = [t for t in self._tasks.values() if not t.done()]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
