"""The one operation behind ``POST /subnet``: the best sub-network for a camera on a device within a budget, as a
stored answer whose files are built once, behind it (``subnet_record``)."""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from easnet_search.arch import Arch
from easnet_search.artifacts import table_ir_variant
from easnet_search.latency.catalog import TableEntry
from easnet_search.service.builder import (
    ARTIFACT_FORMAT,
    DEFAULT_IR,
    IR_BIN_FILE,
    IR_XML_FILE,
    ONNX_FILE,
    WEIGHTS_FILE,
)
from easnet_search.service.builds import BuildTracker
from easnet_search.service.cache import ArtifactCache, MemoLRU
from easnet_search.service.cache_entry import Entry
from easnet_search.service.cache_records import record_bytes
from easnet_search.service.services import Services
from easnet_search.stereo import format_resolution

if TYPE_CHECKING:
    from easnet_search.latency.family import TableFamily
    from easnet_search.search.find import SubnetChoice
    from easnet_search.service.offload import Offload

log = logging.getLogger(__name__)


def artifact_key(
    arch: Arch,
    supernet_id: str,
    resolution: tuple[int, int],
    recalibrate: int,
    run_resolution: tuple[int, int] | None = None,
    openvino: str | None = None,
    threads: int | None = None,
) -> str:
    """The cache key of a built sub-network: canonical arch id, supernet hash, export (camera) resolution,
    recalibration, the run resolution when it is lowered (so a network run at its camera's keeps its key), the
    OpenVINO IR variant the entry holds too, if any (only OpenVINO tables' answers pay for converting it), and the
    builds' torch thread count when known (the weights' last bits depend on it)."""
    payload = f"{ARTIFACT_FORMAT}|{arch.id}|{supernet_id}|{format_resolution(resolution)}|recalibrate={recalibrate}"
    if threads is not None:
        payload += f"|threads={threads}"
    if run_resolution is not None and tuple(run_resolution) != tuple(resolution):
        payload += f"|run={format_resolution(run_resolution)}"
    if openvino:  # the default variant keeps the key it had before variants existed
        payload += "|openvino-ir" if openvino == DEFAULT_IR else f"|openvino-ir={openvino}"
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def wants_openvino_ir(entry: TableEntry) -> str | None:
    """The OpenVINO IR variant answers for ``entry``'s table ship (``artifacts.table_ir_variant``: the graph the
    table was profiled on), None for none."""
    return table_ir_variant(getattr(entry.table, "meta", None) or {})


#: ``_table_variant`` per (table fingerprint, lowered): hashing a table's JSON was a third of a new budget's search
_VARIANTS: dict[tuple[str, bool], str] = {}


def _table_variant(entry: TableEntry, lowered: bool) -> str:
    """What of ``entry``'s table an answer depends on: all of it, less the resize costs for an answer run at the
    camera's resolution (so adding resize figures to a table keeps those answers' ids)."""
    memo_key = (entry.fingerprint, lowered)
    variant = _VARIANTS.get(memo_key)
    if variant is None:
        doc = entry.table.to_json()
        if lowered or "resize" not in doc:
            variant = entry.fingerprint
        else:
            doc.pop("resize")
            variant = hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()
        if len(_VARIANTS) >= 256:  # tables are few; uploads replaced many times must not grow it for ever
            _VARIANTS.clear()
        _VARIANTS[memo_key] = variant
    return variant


def _search_family(services: Services, family: TableFamily, budget_ms: float) -> tuple[SubnetChoice, TableEntry, str]:
    """``choose_subnet`` for ``family``'s camera with the service's per-table search: the choice (as the camera sees
    it), the entry of the table it runs on, and what of that table the answer depends on."""
    from easnet_search.search.find import choose_subnet

    choice, _ = choose_subnet(family, budget_ms, search=services.search)
    entry = next(e for e in family.entries if e.name == choice.table_name)
    return choice, entry, _table_variant(entry, entry.resolution != family.camera)


#: the fields of ``SubnetChoice.to_json`` an answer run at its camera's resolution leaves out of its id
LOWERED_FIELDS = ("run_resolution", "resize_ms")
#: the fields an id never depends on: they follow from the table (in the id as its variant) and this server's machine
SOURCE_FIELDS = ("latency_source", "profiled_on")


#: ``_stored_or_pending``'s result: the stored answer (None: not built), the files a build has published early
FileWork = tuple[dict[str, Any] | None, dict[str, str]]


@dataclass(frozen=True)
class Plan:
    """What the answer for one (tables, camera, budget) is, worked out once and memoised: the chosen
    sub-network, the cache key of its files, the answer's record (before the state of its files) and what a
    build of it is given."""

    arch: Arch
    camera: tuple[int, int]
    key: str
    record: dict[str, Any]  #: never changed once made: answers copy it
    meta: dict[str, Any]
    options: dict[str, Any]


def plan_answer(services: Services, family: TableFamily, budget_ms: float) -> Plan:
    """The search for ``family``'s camera within ``budget_ms`` and everything its answer derives from the
    choice (runs in the CPU pool: the search is the expensive part, the rest is hashing)."""
    choice, entry, variant = _search_family(services, family, budget_ms)
    camera, run = family.camera, entry.resolution
    lowered = run != camera
    openvino = wants_openvino_ir(entry)
    key = artifact_key(
        choice.arch, services.supernet_id, camera, services.recalibrate, run, openvino, services.build_threads
    )
    record: dict[str, Any] = choice.to_json()
    # an answer run at its camera's resolution keeps the id it had before run resolutions were searched
    variant_fields = {
        k: v for k, v in record.items() if (lowered or k not in LOWERED_FIELDS) and k not in SOURCE_FIELDS
    } | {"table": variant}
    record["subnet_id"] = ArtifactCache.record_id(key, variant_fields)
    if openvino:
        record["openvino_ir"] = True  # the answer links the IR (its key already tells which the entry holds)
    meta = {"arch": choice.arch.to_json(), "arch_id": choice.arch.id, "resolution": format_resolution(camera)}
    if lowered:
        meta["run_resolution"] = format_resolution(run)
    options: dict[str, Any] = {"run_resolution": run} if lowered else {}
    if openvino:
        meta["openvino_ir"] = True
        options["openvino"] = openvino
    return Plan(choice.arch, camera, key, record, meta, options)


async def subnet_record(
    services: Services,
    cache: ArtifactCache,
    memo: MemoLRU[Any, Plan],
    offload: Offload,
    builds: BuildTracker,
    family: TableFamily,
    budget_ms: float,
    wait_s: float = 0.0,
) -> dict[str, Any]:
    """The answer for the best sub-network for ``family``'s camera within ``budget_ms`` (over its run
    resolutions: ``easnet_search.search.find.choose_subnet``, the CLI's rule), with the state of its files
    (``answer``): the choice's ``SubnetChoice.to_json`` (what ``easnet-search --json`` prints) with its id.

    The plan is memoised per (tables, contents, camera, budget); it raises ``NoFeasibleArch`` when nothing fits.
    """
    tables = tuple((e.name, e.fingerprint) for e in family.entries)
    files: list[FileWork] = []

    async def compute() -> Plan:
        if (tables, family.camera) in _PLANNED and _looks_up(services, family):
            # a lookup on fronts in memory (a few tenths of a millisecond) is answered here: a trip to the pool
            # would send the request behind a round of the other requests' work, once out and once back
            return plan_answer(services, family, budget_ms)
        # a new budget's file work rides along with its search: one trip to the threads instead of two
        plan, work = await offload.cpu(_plan_with_files, services, family, budget_ms, cache)
        files.append(work)
        _remember_planned((tables, family.camera))
        return plan

    plan = await memo.get((tables, family.camera, budget_ms), compute)
    build = partial(_build_publishing_weights, services.build, plan.arch, plan.camera, plan.options)
    done = files[0] if files else None  # only for the request that searched (others sharing it look themselves)
    return await answer(cache, builds, offload, plan.key, build, plan.meta, dict(plan.record), wait_s, done)


#: (tables, camera) planned once in the pool: the memos a plan fills the first time (the table's variant hash, its
#: front read from disk) are filled, so while their fronts stay loaded later budgets are planned on the loop
_PLANNED: dict[tuple[Any, ...], None] = {}


def _remember_planned(family_key: tuple[Any, ...]) -> None:
    if len(_PLANNED) >= 256:  # families are few; uploads replaced many times must not grow it for ever
        _PLANNED.clear()
    _PLANNED[family_key] = None


def _looks_up(services: Services, family: TableFamily) -> bool:
    """Whether every answer of ``family`` is a lookup on a front in memory (``SearchAdapter.looks_up``; a search
    without that method, e.g. a test's, is never run on the loop)."""
    looks_up = getattr(services.search, "looks_up", None)
    return callable(looks_up) and bool(looks_up([e.table for e in family.entries]))


def _plan_with_files(
    services: Services, family: TableFamily, budget_ms: float, cache: ArtifactCache
) -> tuple[Plan, FileWork]:
    """``plan_answer`` and the file work of its answer (``_stored_or_pending``), in one call."""
    plan = plan_answer(services, family, budget_ms)
    return plan, _stored_or_pending(cache, plan.key, dict(plan.record))


def _build_publishing_weights(
    build: Callable[..., None],
    arch: Arch,
    camera: tuple[int, int],
    options: dict[str, Any],
    folder: Path,
    publish: Callable[[], None],
) -> None:
    """The cache's ``build(folder, publish)`` as the builder's call: the weights are published once written."""
    build(arch, camera, folder, on_weights=publish, **options)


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
    build: Callable[[Path], None],
    meta: dict[str, Any],
    record: dict[str, Any],
    wait_s: float,
    files: FileWork | None = None,
) -> dict[str, Any]:
    """``record`` with the state of its files: ready (with their sha256) when the entry is built; else its build
    is started (or joined) in the background and waited for at most ``wait_s`` seconds (``inf``: until done).
    ``files``: ``_stored_or_pending``'s result when the caller has done the file work already."""
    # on the loop when it is stats and a small write (a trip to the I/O threads and back cost a cached answer about
    # a third of its CPU); else one trip for all of the answer's file work. Each trip puts the request at the back
    # of the event loop's queue: with 20 in flight, a round of the others' work each time.
    if files is None:
        files = _quick_file_work(cache, offload, key, record)
        if files is None:
            files = await offload.io(_stored_or_pending, cache, key, record)
    stored, early = files
    if stored is not None:
        return stored
    task = builds.start(key, partial(_build_and_store, cache, offload, key, build, meta, record))
    if wait_s > 0:
        await asyncio.wait({task}, timeout=None if math.isinf(wait_s) else wait_s)
    if task.done():  # said from the task itself: the tracker learns of its end a moment later
        exc = task.exception()
        if exc is None:
            return task.result()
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
    build: Callable[[Path], None],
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


def _stored_or_pending(cache: ArtifactCache, key: str, record: dict[str, Any]) -> FileWork:
    """The stored answer (``_stored_answer``), or, when entry ``key`` is not built, ``record`` kept as pending and
    the files a build in flight has published (``_pending_answer``)."""
    stored = _stored_answer(cache, key, record)
    if stored is not None:
        return stored, {}
    return None, _pending_answer(cache, key, record)


def _quick_file_work(cache: ArtifactCache, offload: Offload, key: str, record: dict[str, Any]) -> FileWork | None:
    """``_stored_or_pending``'s result where it needs only stats and at most one small write, on the event loop:
    ``record`` stored with an entry this process has verified (nothing written when this process stored exactly it
    and nothing changed since: ``known_entry``, ``record_known``), or kept as pending for an entry not built of
    which nothing is published yet; None: anything to read or hash (the file threads do it). A new record is
    written without ``fsync``, which follows in the file threads (``sync_records``) without holding the answer."""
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


def _pending_answer(cache: ArtifactCache, key: str, record: dict[str, Any]) -> dict[str, str]:
    """Keep ``record`` as pending until entry ``key`` is built; the files of ``key`` a build has published early
    (file name -> SHA-256)."""
    cache.put_pending(record["subnet_id"], record)
    return cache.early_sha256(key)


def _stored_answer(cache: ArtifactCache, key: str, record: dict[str, Any]) -> dict[str, Any] | None:
    """``record`` stored with the built entry ``key`` (``_store``), or None when the entry is not built (or was
    evicted meanwhile): a cached answer's whole file work in one call."""
    entry = cache.lookup(key)
    if entry is None:
        return None
    try:
        return _store(cache, entry, record)
    except FileNotFoundError:  # evicted since the lookup: build it again, as if it had never been
        log.warning("cache entry %s evicted before its record was written; rebuilding", key)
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
