"""The one operation behind ``POST /subnet``: the best sub-network for a camera on a device within a budget, as a
stored answer whose files are built once, behind it (``subnet_record``), and the request limits it checks first."""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import math
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi.exceptions import RequestValidationError

from easnet_search.arch import Arch
from easnet_search.latency.catalog import TableEntry, format_resolution
from easnet_search.service.builds import BuildTracker
from easnet_search.service.cache import ArtifactCache, MemoLRU
from easnet_search.service.cache_entry import Entry
from easnet_search.service.services import (
    ARTIFACT_FORMAT,
    DEFAULT_IR,
    IR_BIN_FILE,
    IR_XML_FILE,
    ONNX_FILE,
    WEIGHTS_FILE,
    Choice,
    Services,
)
from easnet_search.service.settings import Settings

if TYPE_CHECKING:
    from easnet_search.service.deps import Offload

log = logging.getLogger(__name__)


def artifact_key(
    arch: Arch,
    supernet_id: str,
    resolution: tuple[int, int],
    recalibrate: int,
    run_resolution: tuple[int, int] | None = None,
    openvino: str | None = None,
) -> str:
    """The cache key of a built sub-network: canonical arch id, supernet hash, export (camera) resolution,
    recalibration, the run resolution when it is lowered (so a network run at its camera's keeps its key), and
    the OpenVINO IR variant the entry holds too, if any (only OpenVINO tables' answers pay for converting it)."""
    payload = f"{ARTIFACT_FORMAT}|{arch.id}|{supernet_id}|{format_resolution(resolution)}|recalibrate={recalibrate}"
    if run_resolution is not None and tuple(run_resolution) != tuple(resolution):
        payload += f"|run={format_resolution(run_resolution)}"
    if openvino:  # the default variant keeps the key it had before variants existed
        payload += "|openvino-ir" if openvino == DEFAULT_IR else f"|openvino-ir={openvino}"
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


def wants_openvino_ir(entry: TableEntry) -> str | None:
    """The OpenVINO IR variant (``"<precision>:<deform form>"``) answers for ``entry``'s table ship, None for none:
    the graph the table was profiled on, for tables profiled with OpenVINO (bf16 is chosen at compile time, so a
    bf16 table's IR is float32)."""
    meta = getattr(entry.table, "meta", None) or {}
    if str(meta.get("backend", "")).lower() != "openvino":
        return None
    precision = "int8" if meta.get("dtype") == "int8" else "float32"
    deform = str((meta.get("backend_options") or {}).get("deform", "deformconv"))
    return f"{precision}:{deform}"


def check_request_limit(budget_ms: float, settings: Settings) -> None:
    """422 (as a validation error of ``latency_ms``) for a budget over the server's ``EASNET_MAX_LATENCY_MS``."""
    if budget_ms > settings.max_latency_ms:
        raise RequestValidationError(
            [
                {
                    "type": "less_than_equal",
                    "loc": ("body", "latency_ms"),
                    "msg": f"Input should be less than or equal to {settings.max_latency_ms:g} "
                    "(the server's EASNET_MAX_LATENCY_MS)",
                    "input": budget_ms,
                    "ctx": {"le": settings.max_latency_ms},
                }
            ]
        )


def pixel_limit_problem(resolution: tuple[int, int], settings: Settings, what: str) -> str | None:
    """Why ``resolution`` is over the server's ``EASNET_MAX_PIXELS`` (None when it is within)."""
    h, w = resolution
    if h * w <= settings.max_pixels:
        return None
    return (
        f"{what} {h}x{w} has {h * w} pixels, over this server's limit of {settings.max_pixels} "
        "(EASNET_MAX_PIXELS; 1080x1920 by default)"
    )


def check_camera_limit(resolution: tuple[int, int] | None, settings: Settings) -> None:
    """422 (as a validation error of ``resolution``) for a camera over the server's ``EASNET_MAX_PIXELS``."""
    problem = None if resolution is None else pixel_limit_problem(resolution, settings, "the resolution")
    if problem is not None:
        raise RequestValidationError(
            [
                {
                    "type": "value_error",
                    "loc": ("body", "resolution"),
                    "msg": problem,
                    "input": format_resolution(resolution),
                }
            ]
        )


def _table_variant(entry: TableEntry, lowered: bool) -> str:
    """What of ``entry``'s table an answer depends on: all of it, less the resize costs for an answer run at the
    camera's resolution (so adding resize figures to a table keeps those answers' ids)."""
    doc = entry.table.to_json()
    if lowered or "resize" not in doc:
        return entry.fingerprint
    doc.pop("resize")
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _search_family(services: Services, family: Any, budget_ms: float) -> tuple[Choice, TableEntry, float, str]:
    from easnet_search.search.find import best_over_runs

    choice, entry, resize_ms = best_over_runs(family, budget_ms, services.search)
    return choice, entry, resize_ms, _table_variant(entry, entry.resolution != family.camera)


async def subnet_record(
    services: Services,
    cache: ArtifactCache,
    memo: MemoLRU[Any, Any],
    offload: Offload,
    builds: BuildTracker,
    family: Any,
    budget_ms: float,
    wait_s: float = 0.0,
) -> dict[str, Any]:
    """The answer for the best sub-network for ``family``'s camera within ``budget_ms`` (over its run
    resolutions: ``easnet_search.search.find.best_over_runs``), with the state of its files (``answer``).

    The search is memoised per (tables, contents, camera, budget); it raises ``NoFeasibleArch`` when nothing fits.
    """
    tables = tuple((e.name, e.fingerprint) for e in family.entries)
    choice, entry, resize_ms, variant = await memo.get(
        (tables, family.camera, budget_ms), partial(offload.cpu, _search_family, services, family, budget_ms)
    )
    camera, run = family.camera, entry.resolution
    lowered = run != camera
    openvino = wants_openvino_ir(entry)
    key = artifact_key(choice.arch, services.supernet_id, camera, services.recalibrate, run, openvino)
    record: dict[str, Any] = {
        "arch": choice.arch.to_json(),
        "predicted_epe": float(choice.predicted_epe),
        "predicted_epe_unit": str(getattr(choice, "epe_unit", "px")),
        "predicted_latency_ms": float(choice.predicted_latency_ms) + resize_ms,
        "params": int(choice.params),
        "flops": int(choice.flops),
        "device": entry.name,
        "resolution": format_resolution(camera),
    }
    lowered_fields = {"run_resolution": format_resolution(run), "resize_ms": float(resize_ms)}
    # an answer run at its camera's resolution keeps the id it had before run resolutions were searched
    variant_fields = {**record, **(lowered_fields if lowered else {}), "table": variant}
    record["subnet_id"] = ArtifactCache.record_id(key, variant_fields)
    record.update(lowered_fields)
    if openvino:
        record["openvino_ir"] = True  # the answer links the IR (its key already tells which the entry holds)
    meta = {"arch": choice.arch.to_json(), "arch_id": choice.arch.id, "resolution": format_resolution(camera)}
    if lowered:
        meta["run_resolution"] = format_resolution(run)
    options: dict[str, Any] = {"run_resolution": run} if lowered else {}
    if openvino:
        meta["openvino_ir"] = True
        options["openvino"] = openvino
    build = partial(services.build, choice.arch, camera, **options)
    return await answer(cache, builds, offload, key, build, meta, record, wait_s)


async def answer(
    cache: ArtifactCache,
    builds: BuildTracker,
    offload: Offload,
    key: str,
    build: Callable[[Path], None],
    meta: dict[str, Any],
    record: dict[str, Any],
    wait_s: float,
) -> dict[str, Any]:
    """``record`` with the state of its files: ready (with their sha256) when the entry is built; else its build
    is started (or joined) in the background and waited for at most ``wait_s`` seconds (``inf``: until done)."""
    entry = await offload.io(cache.lookup, key)
    if entry is not None:
        try:
            return await _store(cache, offload, entry, record)
        except FileNotFoundError:  # evicted since the lookup: build it again, as if it had never been
            log.warning("cache entry %s evicted before its record was written; rebuilding", key)
    await offload.io(cache.put_pending, record["subnet_id"], record)
    task = builds.start(key, partial(_build_and_store, cache, offload, key, build, meta, record))
    if wait_s > 0:
        await asyncio.wait({task}, timeout=None if math.isinf(wait_s) else wait_s)
    if task.done():  # said from the task itself: the tracker learns of its end a moment later
        exc = task.exception()
        if exc is None:
            return task.result()
        return {**record, "sha256": None, "files": "failed", "files_error": f"{type(exc).__name__}: {exc}"}
    state, reason = builds.state(key)
    return {**record, "sha256": None, "files": state, "files_error": reason}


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
        entry = await cache.ensure(key, build, meta, offload.builds)
        try:
            return await _store(cache, offload, entry, record)
        except FileNotFoundError:  # evicted by a concurrent build before the record was written: once more
            if attempt == 2:
                raise
            log.warning("cache entry %s evicted before its record was written; rebuilding", key)
    raise AssertionError("unreachable")


async def _store(cache: ArtifactCache, offload: Offload, entry: Entry, record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with ``entry``'s sha256, stored with the entry (and no longer pending)."""
    sha = {"weights": entry.sha256(WEIGHTS_FILE), "onnx": entry.sha256(ONNX_FILE)}
    if IR_XML_FILE in entry.files and IR_BIN_FILE in entry.files:
        sha |= {"openvino_xml": entry.sha256(IR_XML_FILE), "openvino_bin": entry.sha256(IR_BIN_FILE)}
    stored = {k: v for k, v in record.items() if k not in ("files", "files_error")} | {"sha256": sha}
    await offload.io(cache.put_record, stored["subnet_id"], stored)
    await offload.io(cache.drop_pending, stored["subnet_id"])
    return {**stored, "files": "ready", "files_error": None}
