"""``/devices``: the latency tables the service knows, and uploads of tables profiled elsewhere."""

from __future__ import annotations

import asyncio
import json
import logging
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response, status
from fastapi.responses import JSONResponse

from easnet_search.latency.catalog import TableEntry, format_resolution
from easnet_search.latency.family import camera_offers
from easnet_search.service.answers import pixel_limit_problem
from easnet_search.service.deps import CatalogDep, OffloadDep, ServicesDep, SettingsDep, require_upload_token
from easnet_search.service.schemas import DeviceInfo, DeviceList, ErrorBody, TableUploaded
from easnet_search.service.services import (
    TABLE_NAME_RE,
    TABLE_NAME_RULE,
    MachineChecks,
    calibratable,
    calibrate_and_store,
)

log = logging.getLogger(__name__)

router = APIRouter(prefix="/devices", tags=["devices"])

UNPROCESSABLE = 422
UPLOAD_BODY = {
    "required": True,
    "content": {
        "application/json": {
            "schema": {"type": "object", "description": "a latency table as written by `easnet profile -o <name>.json`"}
        }
    },
}


def device_info(entry: TableEntry, machine: dict[str, Any] | None = None) -> DeviceInfo:
    """The public description of a loaded table."""
    meta = dict(entry.table.meta or {})

    def text(key: str) -> str | None:
        value = meta.get(key)
        return None if value is None else str(value)

    return DeviceInfo(
        name=entry.name,
        device=text("device"),
        device_model=text("device_model"),
        backend=text("backend"),
        dtype=text("dtype"),
        resolution=format_resolution(entry.resolution),
        latency_ms={"min": entry.fastest_ms, "max": entry.slowest_ms},
        validation=entry.table.validation,
        source=entry.source,
        machine=machine,
        meta=json.loads(json.dumps(meta, default=str)),
    )


@router.get("", response_model=DeviceList, responses={503: {"model": ErrorBody, "description": "loading"}})
async def list_devices(request: Request, catalog: CatalogDep) -> DeviceList:
    """Every latency table: device, backend, resolution, latency range and validation figures, and for tables of
    this server's CPU how far the machine is now from when they were measured (checked in the background)."""
    checks: MachineChecks = request.app.state.machine_checks
    entries = catalog.entries()
    tables = [e.table for e in entries]
    if checks.stale(tables):
        services = request.app.state.services
        measure = services.fingerprint if services is not None else None  # in the build worker when there is one
        request.app.state.executor.submit(checks.refresh, tables, measure)
    devices = []
    for entry in entries:
        try:
            info = device_info(entry, checks.get(entry.table))
            info.model_dump_json()  # what the response does: one table that cannot be listed must not fail all
        except Exception as exc:  # noqa: BLE001 - any failure of one table's description skips only that table
            log.warning("not listing latency table %s (%s): %s: %s", entry.name, entry.path, type(exc).__name__, exc)
            continue
        devices.append(info)
    listed = {d.name for d in devices}
    families = camera_offers([e for e in entries if e.name in listed])
    return DeviceList(devices=devices, families=families)


def _error(code: int, detail: str) -> JSONResponse:
    return JSONResponse({"detail": detail}, code)


@router.post(
    "/{name}/latency-table",
    response_model=TableUploaded,
    status_code=status.HTTP_201_CREATED,
    dependencies=[Depends(require_upload_token)],
    openapi_extra={"requestBody": UPLOAD_BODY},
    responses={
        200: {"model": TableUploaded, "description": "an existing table was replaced (replace=true)"},
        401: {"model": ErrorBody, "description": "missing or wrong bearer token"},
        403: {"model": ErrorBody, "description": "uploads are disabled (no EASNET_API_TOKEN)"},
        409: {"model": ErrorBody, "description": "a table of that name exists (pass replace=true)"},
        413: {"model": ErrorBody, "description": "body over the size limit"},
        422: {"model": ErrorBody, "description": "not a valid latency table"},
        503: {"model": ErrorBody, "description": "loading"},
    },
)
async def upload_table(
    name: str,
    request: Request,
    response: Response,
    catalog: CatalogDep,
    offload: OffloadDep,
    settings: SettingsDep,
    replace: Annotated[bool, Query(description="replace an existing table of that name")] = False,
) -> TableUploaded | JSONResponse:
    """Add a latency table profiled elsewhere with ``easnet profile`` (needs the bearer token)."""
    if not TABLE_NAME_RE.fullmatch(name):
        return _error(UNPROCESSABLE, f"table name {name!r} is not accepted: use {TABLE_NAME_RULE}")
    raw = await request.body()
    try:
        doc: Any = json.loads(raw)
    except (UnicodeDecodeError, ValueError) as exc:
        return _error(UNPROCESSABLE, f"the body is not JSON ({exc}); send the table file written by easnet profile")
    except RecursionError:
        return _error(
            UNPROCESSABLE, "the body nests too deeply to be a latency table; send the file easnet profile wrote"
        )
    if not isinstance(doc, dict):
        return _error(UNPROCESSABLE, f"the body must be a JSON object (a latency table), got {type(doc).__name__}")
    try:
        table = await offload.io(catalog.parse, doc, f"upload {name!r}", name)
    except ValueError as exc:
        return _error(UNPROCESSABLE, f"not a valid latency table: {exc}")
    except (TypeError, KeyError, IndexError, AttributeError) as exc:  # the parser should have said TableError
        log.warning("LatencyTable.from_json raised %s instead of TableError", type(exc).__name__, exc_info=True)
        return _error(UNPROCESSABLE, f"not a valid latency table: {type(exc).__name__}: {exc}")
    too_large = pixel_limit_problem(table.resolution, settings, "the table's resolution")
    if too_large is not None:  # every build for it would run at that size
        return _error(UNPROCESSABLE, too_large)

    if catalog.upload_dir is None:
        return _error(status.HTTP_403_FORBIDDEN, "this server has no upload folder for latency tables")
    lock: asyncio.Lock = request.app.state.upload_lock
    async with lock:
        await offload.io(catalog.refresh)
        path = catalog.upload_dir / f"{name}.json"
        current = catalog.get(name)
        exists = current is not None or path.exists()
        if exists and not replace:
            kind = current.source if current is not None else "local"
            return _error(
                status.HTTP_409_CONFLICT,
                f"a {kind} latency table {name!r} exists; pass ?replace=true to replace it "
                "(an uploaded table shadows a shipped one of the same name)",
            )
        await offload.io(path.parent.mkdir, 0o777, True, True)
        await offload.io(table.save, path)
        await offload.io(catalog.load)
    log.info("%s latency table %s (%s)", "replaced" if exists else "added", name, path)
    entry = catalog.get(name)
    if entry is None:  # the folder scan did not pick it up under this name: describe the upload itself
        entry = TableEntry.of(table, "local", path)
    if exists:
        response.status_code = status.HTTP_200_OK
    return TableUploaded(name=name, replaced=exists, device=device_info(entry))


@router.post(
    "/{name}/calibrate",
    response_model=None,
    dependencies=[Depends(require_upload_token)],
    responses={
        401: {"model": ErrorBody, "description": "missing or wrong bearer token"},
        403: {"model": ErrorBody, "description": "disabled (no EASNET_API_TOKEN)"},
        404: {"model": ErrorBody, "description": "no such table"},
        422: {"model": ErrorBody, "description": "the table was not profiled on this machine's CPU model"},
        503: {"model": ErrorBody, "description": "loading, or this server cannot calibrate"},
    },
)
async def calibrate_table_here(
    name: str,
    request: Request,
    catalog: CatalogDep,
    services: ServicesDep,
    repetitions: Annotated[int, Query(ge=1, le=20, description="timed runs per sub-network")] = 3,
) -> dict[str, Any] | JSONResponse:
    """Refit table ``name``'s calibration on this server, now (``easnet calibrate``; about a minute, one at a
    time). The refitted table is written to the upload folder, where it shadows a shipped one of the same name."""
    entry = catalog.get(name)
    if entry is None:
        return _error(status.HTTP_404_NOT_FOUND, f"no latency table {name!r}; GET /devices lists them")
    why = calibratable(entry.table)
    if why is not None:
        return _error(UNPROCESSABLE, why)
    if services.calibrate is None or catalog.upload_dir is None:
        return _error(status.HTTP_503_SERVICE_UNAVAILABLE, "this server cannot calibrate tables")
    lock: asyncio.Lock = request.app.state.calibrate_lock
    async with lock:
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(
            request.app.state.executor, calibrate_and_store, services, catalog, entry.table, repetitions
        )
