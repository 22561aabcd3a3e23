"""Single-flight helpers: at most one computation per key in flight, and an LRU memo built on it."""

from __future__ import annotations

import asyncio
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Hashable
from typing import Generic, TypeVar

T = TypeVar("T")
K = TypeVar("K", bound=Hashable)


class SingleFlight(Generic[K, T]):
    """Run at most one computation per key at a time; concurrent callers of the same key await the same result.

    The computation runs as its own task, so a caller that goes away (a cancelled request) does not cancel it
    for the others.
    """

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
