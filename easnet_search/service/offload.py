"""Where the service runs blocking work: CPU-heavy work in the app's bounded pool, small file I/O apart."""

from __future__ import annotations

import asyncio
import contextvars
import functools
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Any, TypeVar

T = TypeVar("T")


class Offload:
    """Runs blocking work off the event loop: CPU-heavy work in the app's bounded pool, small file I/O apart.

    Keeping the two apart means a pool busy extracting and exporting never delays cached answers.
    """

    def __init__(self, executor: Executor, builds: Executor | None = None) -> None:
        self.executor = executor
        #: the threads that wait on builds: apart, so that searches never queue behind builds
        self.builds = builds if builds is not None else executor

    async def cpu(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` in the pool for search, extraction and export (``EASNET_WORKER_THREADS``)."""
        # with the caller's context, so log lines of the work carry the request's id
        call = functools.partial(contextvars.copy_context().run, fn, *args)
        return await asyncio.get_running_loop().run_in_executor(self.executor, call)

    async def io(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` (quick file work) in asyncio's default thread pool."""
        return await asyncio.to_thread(fn, *args)
