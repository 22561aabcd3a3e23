"""``/devices``: the latency tables the service knows, and uploads of tables profiled elsewhere."""

from __future__ import annotations

import json
import logging
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request, Response, status

from easnet_search.latency import machine as latency_machine
from easnet_search.latency.entry import TableEntry
from easnet_search.latency.family import camera_offers
from easnet_search.service import device_tables
from easnet_search.service.deps import CatalogDep, ServicesDep, StateDep, require_upload_token
from easnet_search.service.schemas import DeviceInfo, DeviceList, ErrorBody, TableUploaded
from easnet_search.stereo import format_resolution

log = logging.getLogger(__name__)

router = APIRouter(prefix="/devices", tags=["devices"])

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
    source = latency_machine.source_json(meta)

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
        latency_source=source["latency_source"],
        matches_this_machine=source["latency_source"] != latency_machine.OTHER_MACHINE,
        machine_key=source["profiled_on"],
        meta=json.loads(json.dumps(meta, default=str)),
    )


@router.get("", response_model=DeviceList, responses={503: {"model": ErrorBody, "description": "loading"}})
async def list_devices(catalog: CatalogDep, services: ServicesDep, state: StateDep) -> DeviceList:
    """Every latency table: device, backend, resolution, latency range and validation figures, and for tables of
    this server's CPU how far the machine is now from when they were measured (checked in the background)."""
    entries, checks = catalog.entries(), state.machine_checks
    # measured in the build worker when there is one (its torch work would hold the cores answers run on)
    checks.refresh_in_background([e.table for e in entries], state.executor, services.fingerprint)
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
    state: StateDep,
    replace: Annotated[bool, Query(description="replace an existing table of that name")] = False,
) -> TableUploaded:
    """Add a latency table profiled elsewhere with ``easnet profile`` (needs the bearer token)."""
    raw = await request.body()
    uploaded = await device_tables.upload_table(
        catalog, state.offload, state.settings, state.upload_lock, name, raw, replace
    )
    if uploaded.replaced:
        response.status_code = status.HTTP_200_OK
    return TableUploaded(name=name, replaced=uploaded.replaced, device=device_info(uploaded.entry))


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
    catalog: CatalogDep,
    services: ServicesDep,
    state: StateDep,
    repetitions: Annotated[int, Query(ge=1, le=20, description="timed runs per sub-network")] = 3,
) -> dict[str, Any]:
    """Refit table ``name``'s calibration on this server, now (``easnet onboard --quick``; about a minute, one at a
    time). The refitted table is written to the upload folder, where it shadows a shipped one of the same name."""
    return await device_tables.calibrate_here(catalog, services, state.offload, state.calibrate_lock, name, repetitions)
