"""The answers a cache entry stores (``records/<id>.json`` in the entry), those whose files are not built yet
(``<root>/.pending/<id>.json``), and the files a build publishes before its entry is complete (``EarlyFiles``).

A repeated answer writes nothing: what this process last found in a record file (its signature and bytes) is
remembered, so the comparison costs one ``stat``. A pending record is written without ``fsync``: a damaged one
reads as absent and the next POST writes it again (an fsync behind a build's writes held answers tens of ms).

A build publishes its weights as soon as they are written, while its ONNX export and IR are still being made (the
recalibration before the weights is 90 % of it). A published file stays in the build's staging folder; a marker
``<root>/.early/<key>.json`` (``entry.json``'s form, naming that folder) tells every server process where it is.
It goes when the entry is complete or the build failed (start-up removes any left); a published file is checked
and opened like an entry's (``open_file``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import shutil
from pathlib import Path
from typing import Any

from easnet_search.io import atomic_write_bytes, fsync_file, sha256_file
from easnet_search.service.cache_entry import KEY_RE, RECORDS_DIR, Entry, file_signature, parse_entry, read_record
from easnet_search.service.cache_entry import raise_storage_error as _raise_storage_error
from easnet_search.service.offload import remember

log = logging.getLogger("easnet_search.service.cache")

#: answers whose files are not built yet (``<root>/.pending/<id>.json``), so every worker process can give them
PENDING_DIR = ".pending"
EARLY_DIR = ".early"
RECORD_ID_RE = re.compile(r"([0-9a-f]{24})-([0-9a-f]{12})")
#: record files whose last-seen state a process keeps (about 1 KB each)
RECORDS_REMEMBERED = 4096


def record_bytes(record: dict[str, Any]) -> bytes:
    """A record as it is stored."""
    return json.dumps(record, indent=2).encode()


class Records:
    """``ArtifactCache``'s answer records (a mixin: it uses the cache's root and lookup, declared here)."""

    root: Path
    #: record path -> (file signature, bytes) this process last wrote or read there
    _records_seen: dict[Path, tuple[tuple[int, ...], bytes]]
    #: ids whose pending answer this process removed (and has not written since), oldest first, bounded
    _pending_gone: dict[str, None]
    #: records written without fsync, for ``sync_records``
    _unsynced: set[Path]

    def lookup(self, key: str, touch: bool = True) -> Entry | None:  # pragma: no cover - ArtifactCache's
        raise NotImplementedError

    @staticmethod
    def record_id(key: str, variant: dict[str, Any]) -> str:
        """The id of a record of entry ``key``: the key and a hash of what distinguishes the record."""
        digest = hashlib.sha256(json.dumps(variant, sort_keys=True).encode()).hexdigest()[:12]
        return f"{key}-{digest}"

    def put_record(self, record_id: str, record: dict[str, Any], durable: bool = True) -> None:
        """Store ``record`` (JSON) under ``record_id`` inside its entry, atomically; ``durable=False`` writes it
        without ``fsync`` (it is visible at once, to every process) and leaves that to ``sync_records``."""
        key = self._record_key(record_id)
        if key is None:
            raise ValueError(f"malformed record id {record_id!r}")
        records = self.root / key / RECORDS_DIR
        if not records.is_dir():
            if self.lookup(key, touch=False) is None:
                raise FileNotFoundError(f"cache entry {key} is gone")
            log.warning("cache entry %s had lost its %s folder; made it again", key, RECORDS_DIR)
            records.mkdir(exist_ok=True)
        path = records / f"{record_id}.json"
        if self._write_once(path, record_bytes(record), durable=durable) and not durable:
            self._unsynced.add(path)

    def sync_records(self) -> int:
        """Make the records written with ``durable=False`` durable (``fsync`` of each and its folder); how many.
        Until then a crash may lose one, which reads as absent: the next POST of its budget writes it again."""
        synced = 0
        while True:
            try:
                path = self._unsynced.pop()  # atomic: the event loop adds while a thread drains
            except KeyError:
                return synced
            try:
                fsync_file(path)
            except FileNotFoundError:  # evicted meanwhile
                continue
            except OSError as exc:
                log.warning("could not make record %s durable: %s", path, exc)
                continue
            synced += 1

    def record_known(self, record_id: str, data: bytes) -> bool:
        """Whether ``data`` is the record of ``record_id`` by what this process last saw there, the file unchanged
        since, and no pending answer of it left by this process (a stat, no read)."""
        key = self._record_key(record_id)
        if key is None or record_id not in self._pending_gone:
            return False
        path = self.root / key / RECORDS_DIR / f"{record_id}.json"
        seen = self._records_seen.get(path)
        if seen is None or seen[1] != data:
            return False
        try:
            return file_signature(os.stat(path)) == seen[0]
        except OSError:
            return False

    def _write_once(self, path: Path, data: bytes, durable: bool) -> bool:
        """``data`` at ``path`` unless it is there already (a repeated request: nothing written, no fsync); whether
        it wrote."""
        try:
            sig = file_signature(os.stat(path))
        except FileNotFoundError:
            sig = None
        if sig is not None:
            seen = self._records_seen.get(path)
            if seen == (sig, data):
                return False
            with contextlib.suppress(FileNotFoundError):
                if path.read_bytes() == data:
                    remember(self._records_seen, path, (sig, data), RECORDS_REMEMBERED)
                    return False
        try:
            atomic_write_bytes(path, data, durable=durable)
            remember(self._records_seen, path, (file_signature(os.stat(path)), data), RECORDS_REMEMBERED)
            return True
        except FileNotFoundError:
            self._records_seen.pop(path, None)  # removed meanwhile (evicted): the caller decides
            raise
        except OSError as exc:
            _raise_storage_error(exc)
            raise

    def get_record(self, record_id: str) -> dict[str, Any] | None:
        """The record stored under ``record_id`` (its entry marked used), or None."""
        key = self._record_key(record_id)
        if key is None or self.lookup(key) is None:
            return None
        path = self.root / key / RECORDS_DIR / f"{record_id}.json"
        record = read_record(path)
        if record is None and path.exists():
            log.warning("removing damaged record %s (the next POST for it writes it again)", path)
            with contextlib.suppress(OSError):
                path.unlink()
        return record

    # answers before their files -------------------------------------------------------------------
    def put_pending(self, record_id: str, record: dict[str, Any]) -> None:
        """Keep ``record`` under ``record_id`` until its entry is built (``get_pending``)."""
        if self._record_key(record_id) is None:
            raise ValueError(f"malformed record id {record_id!r}")
        self._pending_gone.pop(record_id, None)
        self._write_once(self.root / PENDING_DIR / f"{record_id}.json", record_bytes(record), False)

    def get_pending(self, record_id: str) -> dict[str, Any] | None:
        """The answer kept under ``record_id`` while its files are not built, or None."""
        if self._record_key(record_id) is None:
            return None
        return read_record(self.root / PENDING_DIR / f"{record_id}.json")

    def drop_pending(self, record_id: str) -> None:
        """Forget the pending answer ``record_id`` (its record is stored with its entry now)."""
        if self._record_key(record_id) is not None:
            path = self.root / PENDING_DIR / f"{record_id}.json"
            self._records_seen.pop(path, None)
            path.unlink(missing_ok=True)
            remember(self._pending_gone, record_id, None, RECORDS_REMEMBERED)

    @staticmethod
    def _record_key(record_id: str) -> str | None:
        m = RECORD_ID_RE.fullmatch(record_id)
        return m.group(1) if m else None


def _checked_as(key: str) -> str:
    """The name the published files of ``key`` are checked under (the entry's own checks are under ``key``)."""
    return f"early:{key}"


class EarlyFiles:
    """``ArtifactCache``'s files published before their entry is complete (a mixin: it uses the cache's root and
    file checks, declared here)."""

    root: Path
    _verified: dict[str, dict[str, tuple[tuple[int, ...], str]]]

    def _check_files(self, entry: Entry) -> str | None:
        """Why ``entry``'s files differ from what it says (``ArtifactCache._check_files``)."""
        raise NotImplementedError

    def _early_marker(self, key: str) -> Path:
        return self.root / EARLY_DIR / f"{key}.json"

    def clear_early(self) -> None:
        """Remove every marker (at start-up, with the staging folders they point into)."""
        shutil.rmtree(self.root / EARLY_DIR, ignore_errors=True)
        (self.root / EARLY_DIR).mkdir()

    def publish_early(self, key: str, folder: Path) -> None:
        """Serve the files now in the staging ``folder`` of ``key``'s build before the build ends (they are final)."""
        built = [p for p in sorted(folder.iterdir()) if p.is_file() and not p.name.startswith(".")]
        files = {p.name: {"bytes": p.stat().st_size, "sha256": sha256_file(p)} for p in built}
        if not files:
            return
        doc = {"key": key, "files": files, "meta": {"folder": folder.name}}
        (self.root / EARLY_DIR).mkdir(exist_ok=True)
        atomic_write_bytes(self._early_marker(key), json.dumps(doc, indent=2).encode())
        log.info("published %s of %s before its build ends", ", ".join(files), key)

    def drop_early(self, key: str) -> None:
        """Forget what ``key``'s build published (its entry is complete, or its build failed)."""
        self._early_marker(key).unlink(missing_ok=True)
        self._verified.pop(_checked_as(key), None)

    def early_entry(self, key: str) -> Entry | None:
        """What ``key``'s build in flight has published (as an ``Entry`` of its staging folder), or None."""
        if not KEY_RE.fullmatch(key):
            return None
        try:
            entry = parse_entry(key, self._early_marker(key).read_bytes())
        except (OSError, ValueError):
            return None
        folder = str(entry.meta.get("folder", ""))
        if not folder.startswith(f".staging-{key}-") or "/" in folder or os.sep in folder:
            log.warning("ignoring an early-files marker of %s naming folder %r", key, folder)
            return None
        # checked under a key of its own: a problem here is the build's to fix, not a reason to drop the entry
        entry = Entry(key=_checked_as(key), path=self.root / folder, files=entry.files, meta=entry.meta)
        problem = self._check_files(entry)
        if problem is not None:
            log.warning("not serving the early files of %s: %s", key, problem)
            return None
        return entry

    def known_early_sha256(self, key: str) -> dict[str, str] | None:
        """``early_sha256`` when nothing of ``key`` is published (one ``stat``: it may run on the event loop), else
        None: ask ``early_sha256``, which reads and checks what was."""
        try:
            os.stat(self._early_marker(key))
        except FileNotFoundError:
            return {}
        except OSError:
            pass  # unreadable: ``early_sha256`` decides
        return None

    def early_sha256(self, key: str) -> dict[str, str]:
        """File name -> SHA-256 of what ``key``'s build in flight has published (empty: nothing)."""
        entry = self.early_entry(key)
        return {} if entry is None else {name: entry.sha256(name) for name in entry.files}

    def open_early(self, key: str, name: str) -> tuple[Entry, Any] | None:
        """``key``'s published file ``name``, checked and open (as ``open_file`` gives an entry's), or None."""
        entry = self.early_entry(key)
        if entry is None or name not in entry.files:
            return None
        try:
            handle = open(entry.file(name), "rb")
        except FileNotFoundError:  # the build ended meanwhile (its folder renamed or removed)
            return None
        st = os.fstat(handle.fileno())
        if self._verified.get(_checked_as(key), {}).get(name) != (file_signature(st), entry.sha256(name)):
            handle.close()
            return None
        return entry, handle
