"""Where the service runs blocking work: CPU-heavy work in the app's bounded pool, small file I/O apart."""

from __future__ import annotations

import asyncio
import contextvars
import functools
import logging
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any, TypeVar

T = TypeVar("T")

log = logging.getLogger(__name__)


class Offload:
    """Runs blocking work off the event loop: CPU-heavy work in the app's bounded pool, small file I/O apart.

    Keeping the two apart means a pool busy extracting and exporting never delays cached answers.
    """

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
