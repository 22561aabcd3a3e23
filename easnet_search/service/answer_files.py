"""The state of an answer's files: ready (with their SHA-256) when its cache entry is built, else its build started
or joined behind the answer (``answer``), with what the build has published early (``artifact_states``)."""

from __future__ import annotations

import asyncio
import functools
import logging
import math
from typing import Any

from easnet_search.service.builder import IR_BIN_FILE, IR_XML_FILE, ONNX_FILE, WEIGHTS_FILE
from easnet_search.service.cache import ArtifactCache, BuildFn
from easnet_search.service.cache_entry import Entry
from easnet_search.service.cache_records import record_bytes
from easnet_search.service.offload import BuildTracker, Offload

log = logging.getLogger(__name__)

#: ``stored_or_pending``'s result: the stored answer (None: not built), the files a build has published early
FileWork = tuple[dict[str, Any] | None, dict[str, str]]


#: the downloadable files of an answer, by the name the answer gives them (``sha256``, ``artifacts``)
ARTIFACT_FILES = {"weights": WEIGHTS_FILE, "onnx": ONNX_FILE, "openvino_xml": IR_XML_FILE, "openvino_bin": IR_BIN_FILE}


def artifact_states(record: dict[str, Any], early: dict[str, str] | None = None) -> dict[str, dict[str, Any]]:
    """Per downloadable file of ``record``: ``{"state", "sha256"}``; all ``ready`` once its files are, else
    ``ready`` for those its build in flight has published (``early``: file name -> SHA-256) and the answer's
    ``files`` state for the others."""
    kinds = [k for k in ARTIFACT_FILES if k in ("weights", "onnx") or record.get("openvino_ir")]
    files, sha, early = record.get("files", "ready"), record.get("sha256") or {}, early or {}
    out: dict[str, dict[str, Any]] = {}
    for kind in kinds:
        if files == "ready":
            out[kind] = {"state": "ready", "sha256": sha.get(kind)}
        elif ARTIFACT_FILES[kind] in early:
            out[kind] = {"state": "ready", "sha256": early[ARTIFACT_FILES[kind]]}
        else:
            out[kind] = {"state": files, "sha256": None}
    return out


async def answer(
    cache: ArtifactCache,
    builds: BuildTracker,
    offload: Offload,
    key: str,
    build: BuildFn,
    meta: dict[str, Any],
    record: dict[str, Any],
    wait_s: float,
    files: FileWork | None = None,
) -> dict[str, Any]:
    """``record`` with the state of its files: ready (with their sha256) when the entry is built; else its build
    is started (or joined) in the background and waited for at most ``wait_s`` seconds (``inf``: until done).
    ``files``: ``stored_or_pending``'s result when the caller has done the file work already."""
    # on the loop when it is stats and a small write (a trip to the I/O threads and back cost a cached answer about
    # a third of its CPU); else one trip for all of the answer's file work. Each trip puts the request at the back
    # of the event loop's queue: with 20 in flight, a round of the others' work each time.
    if files is None:
        files = _quick_file_work(cache, offload, key, record)
        if files is None:
            files = await offload.io(stored_or_pending, cache, key, record)
    stored, early = files
    if stored is not None:
        return stored
    task = builds.start(key, functools.partial(_build_and_store, cache, offload, key, build, meta, record))
    if wait_s > 0:
        await asyncio.wait({task}, timeout=None if math.isinf(wait_s) else wait_s)
    if task.done():  # said from the task itself: the tracker learns of its end a moment later
        exc = task.exception()
        if exc is None:
            done: dict[str, Any] = task.result()
            return done
        return {**record, "sha256": None, "files": "failed", "files_error": f"{type(exc).__name__}: {exc}"}
    if wait_s > 0:  # what the build has published while this answer waited
        early = await offload.io(cache.early_sha256, key)
    state, reason = builds.state(key)
    waiting = {**record, "sha256": None, "files": state, "files_error": reason}
    return {**waiting, "artifacts": artifact_states(waiting, early)}


async def _build_and_store(
    cache: ArtifactCache,
    offload: Offload,
    key: str,
    build: BuildFn,
    meta: dict[str, Any],
    record: dict[str, Any],
) -> dict[str, Any]:
    """Build (or reuse) the cache entry ``key`` and store ``record`` with its files' sha256."""
    for attempt in (1, 2):
        entry = await cache.ensure(key, build, meta, offload.builds, looked_up=attempt == 1)
        try:
            return await offload.io(_store, cache, entry, record)
        except FileNotFoundError:  # evicted by a concurrent build before the record was written: once more
            if attempt == 2:
                raise
            log.warning("cache entry %s evicted before its record was written; rebuilding", key)
    raise AssertionError("unreachable")


def stored_or_pending(cache: ArtifactCache, key: str, record: dict[str, Any]) -> FileWork:
    """The stored answer when entry ``key`` is built, else ``record`` kept as pending and the files a build in
    flight has published."""
    entry = cache.lookup(key)
    if entry is not None:
        try:
            return _store(cache, entry, record), {}
        except FileNotFoundError:  # evicted since the lookup: build it again, as if it had never been
            log.warning("cache entry %s evicted before its record was written; rebuilding", key)
    cache.put_pending(record["subnet_id"], record)
    return None, cache.early_sha256(key)


def _quick_file_work(cache: ArtifactCache, offload: Offload, key: str, record: dict[str, Any]) -> FileWork | None:
    """``stored_or_pending``'s result where stats and at most one small write do (on the event loop); None: there
    is something to read or hash (the file threads do it)."""
    # an entry this process verified, a record it stored (``known_entry``, ``record_known``), or an entry not built
    # of which nothing is published; a new record is written without ``fsync``, which follows in the file threads
    entry = cache.known_entry(key)
    try:
        if entry is not None:
            stored = _stored_form(entry, record)
            if not cache.record_known(stored["subnet_id"], record_bytes(stored)):
                cache.put_record(stored["subnet_id"], stored, durable=False)
                offload.soon(cache.sync_records)
                cache.drop_pending(stored["subnet_id"])
            return {**stored, "files": "ready", "files_error": None}, {}
        if not cache.absent(key):
            return None  # built, but not verified by this process: ``lookup`` hashes its files
        early = cache.known_early_sha256(key)
        if early is None:
            return None
        cache.put_pending(record["subnet_id"], record)
        return None, early
    except FileNotFoundError:  # evicted meanwhile: the file threads look again
        return None


def _stored_form(entry: Entry, record: dict[str, Any]) -> dict[str, Any]:
    """``record`` as stored with ``entry``: with its files' sha256, without the state of its files."""
    sha = {"weights": entry.sha256(WEIGHTS_FILE), "onnx": entry.sha256(ONNX_FILE)}
    if IR_XML_FILE in entry.files and IR_BIN_FILE in entry.files:
        sha |= {"openvino_xml": entry.sha256(IR_XML_FILE), "openvino_bin": entry.sha256(IR_BIN_FILE)}
    return {k: v for k, v in record.items() if k not in ("files", "files_error")} | {"sha256": sha}


def _store(cache: ArtifactCache, entry: Entry, record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with ``entry``'s sha256, stored with the entry (and no longer pending)."""
    stored = _stored_form(entry, record)
    cache.put_record(stored["subnet_id"], stored)
    cache.drop_pending(stored["subnet_id"])
    return {**stored, "files": "ready", "files_error": None}
