"""Content-addressed, size-bounded disk cache of built sub-networks.

An entry is a folder ``<root>/<key>/``: the built files, ``entry.json`` (their sizes and SHA-256) and ``records/``
(the answers that point at it); answers whose files are not built yet wait in ``.pending/``. An entry is built in
a staging folder and renamed into place (a crash leaves a ``.staging-*`` folder, removed at the next start); the
mtime of ``entry.json`` is its last use, for eviction. Builds of a key run once per process (single-flight) and
across processes (an ``flock`` per key bucket). A file is served only while its size matches ``entry.json``, and
its SHA-256 is checked again whenever its size, mtime, ctime or inode changes (ctime: no user call sets it back);
a damaged entry is moved aside and built again.
"""

from __future__ import annotations

import asyncio
import contextlib
import contextvars
import functools
import json
import logging
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from easnet_search.io import atomic_write_bytes, sha256_file
from easnet_search.service.cache_entry import (
    ENTRY_FILE,
    KEY_RE,
    LOCKS_DIR,
    RECORDS_DIR,
    STORAGE_ERRNOS,
    TRASH_PREFIX,
    CacheUnavailable,
    Entry,
    Eviction,
    current_umask,
    file_signature,
    parse_entry,
    repair_records,
)
from easnet_search.service.cache_entry import raise_storage_error as _raise_storage_error
from easnet_search.service.cache_records import PENDING_DIR, EarlyFiles, Records
from easnet_search.service.offload import MemoLRU, SingleFlight

log = logging.getLogger(__name__)
__all__ = ["ArtifactCache", "CacheUnavailable", "Entry", "MemoLRU", "SingleFlight"]

STAGING_PREFIX = ".staging-"
#: a lookup marks its entry used (``entry.json``'s mtime, the eviction order) when the mark is older than this:
#: eviction is least recently used to within a second, and a stream of answers does not write once per request
TOUCH_EVERY_S = 1.0

#: ``build(folder, publish)`` writes an entry's files into ``folder``; ``publish()`` serves those written so far
#: before the build ends (``cache_records.EarlyFiles``)
BuildFn = Callable[[Path, Callable[[], None]], None]


class ArtifactCache(EarlyFiles, Records, Eviction):
    """The on-disk cache of built sub-networks under ``root``, bounded to ``max_bytes``."""

    def __init__(self, root: Path, max_bytes: int) -> None:
        self.root = Path(root)
        self.max_bytes = max_bytes
        self._flight: SingleFlight[str, Entry] = SingleFlight()
        self._evict_lock = threading.Lock()
        self.builds = 0  # entries this process built (not found ready)
        # key -> file name -> (file signature, SHA-256) this process hashed and found equal
        self._verified: dict[str, dict[str, tuple[tuple[int, ...], str]]] = {}
        # key -> (entry.json's signature, the entry parsed from it): a lookup reads entry.json only after it changed
        self._parsed: dict[str, tuple[tuple[int, ...], Entry]] = {}
        self._records_seen = {}
        self._pending_gone = {}
        self._unsynced = set()

    # setup ----------------------------------------------------------------------------------
    def prepare(self) -> None:
        """Create the folders and remove what an interrupted build or eviction left behind."""
        (self.root / LOCKS_DIR).mkdir(parents=True, exist_ok=True)
        with self._lock(".evict"):
            for p in self.root.iterdir():
                if p.name.startswith((STAGING_PREFIX, TRASH_PREFIX)):
                    log.info("removing leftover %s", p)
                    shutil.rmtree(p, ignore_errors=True)
                elif KEY_RE.fullmatch(p.name) and p.is_dir():
                    try:
                        parse_entry(p.name, (p / ENTRY_FILE).read_bytes())
                    except (OSError, ValueError) as exc:
                        log.warning("removing incomplete or damaged cache entry %s (%s)", p, exc)
                        shutil.rmtree(p, ignore_errors=True)
                        continue
                    repair_records(p)
            for p in [*self.root.glob(f"*/{RECORDS_DIR}/.*.tmp"), *self.root.glob(f"{PENDING_DIR}/.*.tmp")]:
                p.unlink(missing_ok=True)
            (self.root / PENDING_DIR).mkdir(exist_ok=True)
            self.clear_early()  # they pointed into the staging folders just removed

    # lookups --------------------------------------------------------------------------------
    def lookup(self, key: str, touch: bool = True) -> Entry | None:
        """The complete, intact entry of ``key`` (marking it used), or None; a damaged one is moved aside."""
        if not KEY_RE.fullmatch(key):
            return None
        path = self.root / key
        try:
            st = os.stat(path / ENTRY_FILE)
            parsed = self._parsed.get(key)
            if parsed is not None and parsed[0] == file_signature(st):
                entry = parsed[1]
            else:  # stat first: a file replaced between the two is read again next time
                entry = parse_entry(key, (path / ENTRY_FILE).read_bytes(), path)
                self._parsed[key] = (file_signature(st), entry)
        except (FileNotFoundError, NotADirectoryError):
            self._parsed.pop(key, None)
            return None
        except (OSError, ValueError) as exc:
            self._quarantine(key, f"unreadable {ENTRY_FILE}: {exc}")
            return None
        problem = self._check_files(entry)
        if problem is not None:
            self._quarantine(key, problem)
            return None
        if touch and time.time() - st.st_mtime >= TOUCH_EVERY_S:
            with contextlib.suppress(FileNotFoundError):
                os.utime(path / ENTRY_FILE)  # changes its signature: the next lookup parses it again
        return entry

    def known_entry(self, key: str) -> Entry | None:
        """The entry of ``key`` when this process has read and verified it and nothing changed since: stats only,
        no read or write (none waits behind a build's writes), so it may run on the event loop; None: ``lookup``."""
        parsed = self._parsed.get(key)
        if parsed is None:
            return None
        try:
            st = os.stat(self.root / key / ENTRY_FILE)
            if file_signature(st) != parsed[0] or time.time() - st.st_mtime >= TOUCH_EVERY_S:
                return None  # changed, or due to be marked used: lookup does both
            checked = self._verified.get(key, {})
            for name, info in parsed[1].files.items():
                if checked.get(name) != (file_signature(os.stat(parsed[1].file(name))), info["sha256"]):
                    return None
        except OSError:
            return None
        return parsed[1]

    def absent(self, key: str) -> bool:
        """Whether entry ``key`` is not built (one ``stat``: it may run on the event loop)."""
        try:
            os.stat(self.root / key / ENTRY_FILE)
        except (FileNotFoundError, NotADirectoryError):
            return True
        except OSError:
            pass  # unreadable: ``lookup`` decides
        return False

    def _check_files(self, entry: Entry) -> str | None:
        """Why ``entry``'s files are not what ``entry.json`` says (None: they are)."""
        checked = self._verified.setdefault(entry.key, {})
        for name, info in entry.files.items():
            try:
                st = os.stat(entry.file(name))
            except FileNotFoundError:
                return f"{name} is missing"
            if st.st_size != info["bytes"]:
                return f"{name} has {st.st_size} bytes, {ENTRY_FILE} says {info['bytes']}"
            claim = (file_signature(st), info["sha256"])
            if checked.get(name) != claim:
                if sha256_file(entry.file(name)) != info["sha256"]:
                    return f"{name} does not match its SHA-256"
                checked[name] = claim
        return None

    def _quarantine(self, key: str, reason: str) -> None:
        """Move the damaged entry ``key`` aside (it is rebuilt on the next request) and delete it."""
        self._verified.pop(key, None)
        self._parsed.pop(key, None)
        trash = self.root / f"{TRASH_PREFIX}{key}-{os.getpid()}-{threading.get_ident()}"
        try:
            os.rename(self.root / key, trash)
        except FileNotFoundError:  # another request or worker moved it first
            return
        log.warning("damaged cache entry %s moved aside and will be rebuilt: %s", key, reason)
        shutil.rmtree(trash, ignore_errors=True)

    def open_file(self, key: str, name: str) -> tuple[Entry, Any] | None:
        """The entry of ``key`` and an open binary handle of its file ``name`` (safe against eviction), or None.

        The handle is the verified file: if it changed between the check and the open, the entry is moved aside.
        """
        entry = self.lookup(key)
        if entry is None or name not in entry.files:
            return None
        try:
            handle = open(entry.file(name), "rb")
        except FileNotFoundError:  # evicted between the lookup and the open
            return None
        st = os.fstat(handle.fileno())
        if self._verified.get(key, {}).get(name) != (file_signature(st), entry.sha256(name)):
            handle.close()
            self._quarantine(key, f"{name} changed while it was being opened")
            return None
        return entry, handle

    # building -------------------------------------------------------------------------------
    async def ensure(
        self, key: str, build: BuildFn, meta: dict[str, Any], executor: Executor | None, looked_up: bool = False
    ) -> Entry:
        """The entry of ``key``, built with ``build(folder)`` in ``executor`` if absent (once per key);
        ``looked_up``: the caller has just found it absent (the build looks again under its lock anyway)."""
        if not KEY_RE.fullmatch(key):
            raise ValueError(f"cache key must be 24 hex digits, got {key!r}")
        loop = asyncio.get_running_loop()
        if not looked_up:
            # off the event loop: the lookup reads entry.json, stats the files and touches the entry, which can
            # wait behind a build's fsync on a busy disk, and every request in flight would wait with it
            entry = await loop.run_in_executor(None, self.lookup, key)
            if entry is not None:
                return entry

        async def compute() -> Entry:
            # in the requester's context: the build's log lines carry the id of the request that started it
            call = functools.partial(contextvars.copy_context().run, self._build_sync, key, build, meta)
            return await loop.run_in_executor(executor, call)

        return await self._flight.run(key, compute)

    def _build_sync(self, key: str, build: BuildFn, meta: dict[str, Any]) -> Entry:
        with self._lock(key[:2]):
            entry = self.lookup(key)
            if entry is not None:  # another worker process built it meanwhile
                return entry
            try:
                staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{key}-", dir=self.root))
            except OSError as exc:
                _raise_storage_error(exc)
                raise
            started = time.perf_counter()
            log.info("building %s (%s)", key, json.dumps(meta, ensure_ascii=True))
            try:
                build(staging, functools.partial(self.publish_early, key, staging))
                built = [p for p in sorted(staging.iterdir()) if p.is_file() and not p.name.startswith(".")]
                stats = {p.name: p.stat() for p in built}
                files = {p.name: {"bytes": stats[p.name].st_size, "sha256": sha256_file(p)} for p in built}
                if not files:
                    raise RuntimeError(f"building cache entry {key} wrote no files")
                doc = {"key": key, "files": files, "meta": meta}
                atomic_write_bytes(staging / ENTRY_FILE, json.dumps(doc, indent=2).encode())
                (staging / RECORDS_DIR).mkdir()
                os.chmod(staging, 0o777 & ~current_umask())
                if (self.root / key).exists():  # a damaged entry lookup could not read: set it aside first
                    self._quarantine(key, "replaced by a fresh build")
                os.rename(staging, self.root / key)  # the entry appears complete or not at all
                self.drop_early(key)
                # hashed just now, from these very files (renaming their folder changes none of their signatures)
                self._verified[key] = {n: (file_signature(st), str(files[n]["sha256"])) for n, st in stats.items()}
            except BaseException as exc:
                self.drop_early(key)
                shutil.rmtree(staging, ignore_errors=True)
                if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:
                    log.error("cannot store cache entry %s: %s", key, exc)
                    _raise_storage_error(exc)
                why = exc if isinstance(exc, OSError) else f"{type(exc).__name__}: {exc}"
                log.error("build of %s failed after %.1f s: %s", key, time.perf_counter() - started, why)
                raise
            self.builds += 1
            log.info(
                "built %s in %.1f s (%s; %s)",
                key,
                time.perf_counter() - started,
                ", ".join(f"{n}: {f['bytes']} B" for n, f in files.items()),
                json.dumps(meta, ensure_ascii=True),
            )
        self.evict(protect=key)
        entry = self.lookup(key)
        if entry is None:
            raise RuntimeError(f"cache entry {key} vanished right after it was built")
        return entry
