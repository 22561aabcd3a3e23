"""The cache's eviction (least recently used entries past its bound) and its cross-process locks (``flock``)."""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import shutil
import threading
from collections.abc import Iterator
from pathlib import Path

from easnet_search.service.cache_entry import ENTRY_FILE, KEY_RE, tree_bytes

log = logging.getLogger(__name__)

TRASH_PREFIX = ".trash-"
LOCKS_DIR = ".locks"


class Eviction:
    """What ``ArtifactCache`` evicts and locks with (a mixin: ``root``, ``max_bytes`` are the cache's)."""

    root: Path
    max_bytes: int
    _evict_lock: threading.Lock

    # eviction -------------------------------------------------------------------------------
    def entries(self) -> list[tuple[float, int, str]]:
        """``(last use, bytes, key)`` of every complete entry, oldest first."""
        out = []
        for p in self.root.iterdir():
            if not KEY_RE.fullmatch(p.name):
                continue
            try:
                used = (p / ENTRY_FILE).stat().st_mtime
            except (FileNotFoundError, NotADirectoryError):
                continue
            out.append((used, tree_bytes(p), p.name))
        return sorted(out)

    def total_bytes(self) -> int:
        """Bytes held by complete entries."""
        return sum(b for _, b, _ in self.entries())

    def evict(self, protect: str | None = None) -> list[str]:
        """Remove least recently used entries until the cache fits its bound (never ``protect``); the keys removed."""
        removed: list[str] = []
        with self._evict_lock, self._lock(".evict"):
            entries = self.entries()
            total = sum(b for _, b, _ in entries)
            for _, size, key in entries:
                if total <= self.max_bytes:
                    break
                if key == protect:
                    continue
                trash = self.root / f"{TRASH_PREFIX}{key}-{os.getpid()}"
                try:
                    os.rename(self.root / key, trash)  # readers see the entry whole or not at all
                except FileNotFoundError:
                    continue
                shutil.rmtree(trash, ignore_errors=True)
                total -= size
                removed.append(key)
        if removed:
            log.info("evicted %d cache entries (%s); %d bytes left", len(removed), ", ".join(removed), total)
        if total > self.max_bytes:
            log.warning(
                "cache holds %d bytes, over its bound of %d (the newest entry alone exceeds it)", total, self.max_bytes
            )
        return removed

    # cross-process locks --------------------------------------------------------------------
    @contextlib.contextmanager
    def _lock(self, name: str) -> Iterator[None]:
        """An exclusive ``flock`` on ``<root>/.locks/<name>.lock`` (shared by all worker processes)."""
        path = self.root / LOCKS_DIR / f"{name}.lock"
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a+b") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)
