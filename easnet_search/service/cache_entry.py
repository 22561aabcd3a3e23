"""One cache entry on disk (its ``entry.json``, file signatures and records, read defensively), and the cache's
eviction (least recently used entries past its bound) and cross-process locks (``flock``)."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import re
import shutil
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ENTRY_FILE = "entry.json"
RECORDS_DIR = "records"
TRASH_PREFIX = ".trash-"
LOCKS_DIR = ".locks"
#: a cache key: 24 hex digits (matched with ``fullmatch``: ``$`` would let a trailing newline through)
KEY_RE = re.compile(r"[0-9a-f]{24}")
log = logging.getLogger("easnet_search.service.cache")
#: errors of a full, read-only or over-quota disk: the cache cannot take an entry now, the request may succeed later
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG})


class CacheUnavailable(OSError):
    """The cache could not store a build (disk full, read-only, over quota); nothing was kept, retry later."""


@dataclass(frozen=True)
class Entry:
    """A complete cache entry: its folder and the SHA-256 and size of each built file."""

    key: str
    path: Path
    files: dict[str, dict[str, Any]]  # name -> {"bytes": int, "sha256": str}
    meta: dict[str, Any]

    def file(self, name: str) -> Path:
        """The path of built file ``name``."""
        return self.path / name

    def sha256(self, name: str) -> str:
        """The SHA-256 of built file ``name``."""
        return str(self.files[name]["sha256"])


def tree_bytes(path: Path) -> int:
    """Bytes of every file under ``path`` (files that vanish meanwhile count nothing)."""
    total = 0
    for dirpath, _, names in os.walk(path):
        for n in names:
            with contextlib.suppress(FileNotFoundError):
                total += os.stat(os.path.join(dirpath, n)).st_size
    return total


def parse_entry(key: str, raw: bytes, path: Path | None = None) -> Entry:
    """The ``Entry`` that ``entry.json`` bytes describe; ``ValueError`` when they are not a valid one."""
    doc = json.loads(raw)
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, dict) or not files:
        raise ValueError("no 'files' object")
    for name, info in files.items():
        ok = (
            isinstance(name, str)
            and "/" not in name
            and not name.startswith(".")
            and isinstance(info, dict)
            and isinstance(info.get("bytes"), int)
            and isinstance(info.get("sha256"), str)
            and re.fullmatch(r"[0-9a-f]{64}", info["sha256"]) is not None
        )
        if not ok:
            raise ValueError(f"bad file record {name!r}")
    if doc.get("key") != key:
        raise ValueError(f"entry.json names key {doc.get('key')!r}")
    meta = doc.get("meta", {})
    return Entry(key=key, path=path or Path(key), files=files, meta=meta if isinstance(meta, dict) else {})


def file_signature(st: os.stat_result) -> tuple[int, ...]:
    """What changes when a file's bytes may have: size, mtime, ctime (no user call sets it back) and inode."""
    return (st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)


def read_record(path: Path) -> dict[str, Any] | None:
    """The JSON object stored at ``path``; None when it is missing, unreadable or not a JSON object."""
    try:
        record = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def repair_records(entry_dir: Path) -> None:
    """Make a lost ``records/`` folder again and remove records that are not JSON objects."""
    records = entry_dir / RECORDS_DIR
    if not records.is_dir():
        if records.exists():
            records.unlink()
        log.warning("cache entry %s had no %s folder; made it again", entry_dir.name, RECORDS_DIR)
        records.mkdir()
        return
    for path in records.glob("*.json"):
        if read_record(path) is None:
            log.warning("removing damaged record %s", path)
            path.unlink(missing_ok=True)


def current_umask() -> int:
    """The process's umask (read by setting it, then put back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def raise_storage_error(exc: OSError) -> None:
    """Raise ``CacheUnavailable`` from ``exc`` when it is a full or read-only disk (else return: re-raise it)."""
    if exc.errno in STORAGE_ERRNOS and not isinstance(exc, CacheUnavailable):
        raise CacheUnavailable(exc.errno, f"the sub-network cache cannot be written: {exc.strerror or exc}") from exc


class Eviction:
    """What ``ArtifactCache`` evicts and locks with (a mixin: ``root``, ``max_bytes`` are the cache's)."""

    root: Path
    max_bytes: int
    _evict_lock: threading.Lock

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
