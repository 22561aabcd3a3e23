"""``/subnet``: choose a sub-network for a device and budget, and download its weights and ONNX export."""

from __future__ import annotations

import logging
import math
import os
import weakref
from collections.abc import Awaitable, Callable
from typing import Annotated, Any, NoReturn

from fastapi import APIRouter, HTTPException, Query, Request, Response, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse
from starlette.background import BackgroundTask

from easnet_search.service.answer_files import artifact_states
from easnet_search.service.answers import subnet_record
from easnet_search.service.builder import IR_BIN_FILE, IR_XML_FILE, ONNX_FILE, WEIGHTS_FILE
from easnet_search.service.deps import AppState, StateDep, get_catalog, get_services
from easnet_search.service.schemas import BudgetError, ErrorBody, SubnetRequest, SubnetResponse
from easnet_search.service.settings import Settings, pixel_limit_problem
from easnet_search.stereo import format_resolution, parse_resolution

log = logging.getLogger(__name__)

router = APIRouter(prefix="/subnet", tags=["subnets"])

#: ``immutable`` only for bytes that are a function of the id alone: safetensors are written deterministically
#: (``io.safetensors_bytes``); an ONNX export may differ byte for byte when rebuilt, so clients revalidate it
IMMUTABLE = "public, max-age=31536000, immutable"
REVALIDATE = "public, no-cache"
#: kind -> (the cached file, what it is); each is served at ``/subnet/{id}/<kind, "_" as ".">``
DOWNLOADS = {
    "weights": (WEIGHTS_FILE, "weights: a safetensors file loadable with easnet_search.load_subnet"),
    "onnx": (ONNX_FILE, "ONNX export (BN folded; inputs left, right [1, 3, H, W], output disparity)"),
    "openvino_xml": (IR_XML_FILE, "OpenVINO IR for an OpenVINO table (read_model with the .bin)"),
    "openvino_bin": (IR_BIN_FILE, "OpenVINO IR's weights (save as model.bin beside the .xml)"),
}
NOT_FOUND: dict[int | str, dict[str, Any]] = {
    404: {"model": ErrorBody, "description": "no such sub-network (ids expire when the cache is full)"}
}
UNAVAILABLE: dict[int | str, dict[str, Any]] = {503: {"model": ErrorBody, "description": "the service is loading"}}


def _unknown_id(subnet_id: str) -> HTTPException:
    return HTTPException(
        status.HTTP_404_NOT_FOUND,
        detail=f"no sub-network with id {subnet_id!r} (ids come from POST /subnet, look like "
        "'<24 hex digits>-<12 hex digits>', and expire when the cache evicts them: POST /subnet again)",
    )


def _url(request: Request, settings: Settings, route: str, subnet_id: str) -> str:
    """The download link: under ``EASNET_PUBLIC_URL`` when set, else relative to the server (never built from
    the request's Host header, which a client chooses: an answer must not point a cache or a victim elsewhere)."""
    before, after = _route_template(request.app, route)
    path: str = request.scope.get("root_path", "") + before + subnet_id + after
    public = settings.public_url
    return public.rstrip("/") + path if public else path


#: per app, the path of each download route around its id (``url_path_for`` walks every route: a tenth of a
#: cached answer's event-loop time when called per link)
_TEMPLATES: weakref.WeakKeyDictionary[Any, dict[str, tuple[str, str]]] = weakref.WeakKeyDictionary()
_ID_MARK = "0subnet0id0"


def _route_template(app: Any, route: str) -> tuple[str, str]:
    """``route``'s path before and after its ``subnet_id`` (ids are ``[0-9a-f-]``: nothing to escape)."""
    templates = _TEMPLATES.setdefault(app, {})
    if route not in templates:
        before, mark, after = app.url_path_for(route, subnet_id=_ID_MARK).partition(_ID_MARK)
        if not mark:
            raise RuntimeError(f"route {route!r} has no subnet_id in its path")
        templates[route] = (before, after)
    return templates[route]


def _response(request: Request, settings: Settings, record: dict[str, Any]) -> SubnetResponse:
    sid = record["subnet_id"]
    ir = {}
    if record.get("openvino_ir"):
        ir = {
            "openvino_xml_url": _url(request, settings, "get_subnet_openvino_xml", sid),
            "openvino_bin_url": _url(request, settings, "get_subnet_openvino_bin", sid),
        }
    if record.get("artifacts") is None:
        record = {**record, "artifacts": artifact_states(record)}
    return SubnetResponse(
        **{k: v for k, v in record.items() if k != "openvino_ir"},
        weights_url=_url(request, settings, "get_subnet_weights", sid),
        onnx_url=_url(request, settings, "get_subnet_onnx", sid),
        **ir,
    )


def _invalid(field: str, kind: str, msg: str, value: Any, **ctx: Any) -> RequestValidationError:
    """A 422 naming the body's ``field``, as FastAPI's own validation errors do."""
    error = {"type": kind, "loc": ("body", field), "msg": msg, "input": value, **({"ctx": ctx} if ctx else {})}
    return RequestValidationError([error])


def _camera(text: str | None, settings: Settings) -> tuple[int, int] | None:
    """``(H, W)`` of the request's ``resolution``; a 422 naming the field when it is not one or over the server's
    ``EASNET_MAX_PIXELS``."""
    if text is None:
        return None
    try:
        camera = parse_resolution(text)
    except ValueError as exc:
        raise _invalid("resolution", "value_error", str(exc), text) from exc
    problem = pixel_limit_problem(camera, settings, "the resolution")
    if problem is not None:
        raise _invalid("resolution", "value_error", problem, format_resolution(camera))
    return camera


@router.post(
    "",
    response_model=SubnetResponse,
    responses={
        400: {"model": ErrorBody, "description": "the body could not be decoded (not UTF-8 JSON)"},
        404: {"model": ErrorBody, "description": "unknown device; the message lists the known tables"},
        413: {"model": ErrorBody, "description": "request body over the size limit"},
        422: {"model": BudgetError, "description": "invalid request, or a budget no sub-network meets"},
        **UNAVAILABLE,
    },
)
async def create_subnet(
    body: SubnetRequest,
    request: Request,
    state: StateDep,
    wait: Annotated[
        bool, Query(description="answer only once the files are built (files: ready or failed), however long")
    ] = False,
) -> SubnetResponse:
    """Choose the most accurate sub-network within ``latency_ms`` on ``device`` for a camera of ``resolution``
    (the run resolution chosen with it); answer at once, its files built behind the answer (``files``)."""
    services = await get_services(state)  # one dependency: FastAPI pays per dependency and request
    catalog, settings = await get_catalog(state), state.settings
    if body.latency_ms > settings.max_latency_ms:
        limit = f"{settings.max_latency_ms:g} (the server's EASNET_MAX_LATENCY_MS)"
        msg = f"Input should be less than or equal to {limit}"
        raise _invalid("latency_ms", "less_than_equal", msg, body.latency_ms, le=settings.max_latency_ms)
    camera = _camera(body.resolution, settings)
    wait_s = math.inf if wait else settings.answer_wait_s
    if body.objective != "epe" and services.search_for(body.objective) is None:
        msg = "this service answers objective 'epe' only: its accuracy predictor is EASNET_ACCURACY_PREDICTOR's"
        raise _invalid("objective", "literal_error", msg, body.objective)
    record = await subnet_record(state, services, catalog, body.device, camera, body.latency_ms, wait_s, body.objective)
    return _response(request, settings, record)


@router.get("/{subnet_id}", response_model=SubnetResponse, responses={**NOT_FOUND})
async def get_subnet(subnet_id: str, request: Request, state: StateDep) -> SubnetResponse:
    """The JSON of a sub-network chosen earlier by ``POST /subnet``, with the state of its files."""
    settings, cache, offload = state.settings, state.cache, state.offload
    key = subnet_id.split("-")[0]
    record = await offload.io(cache.get_record, subnet_id)
    pending = None if record is not None else await offload.io(cache.get_pending, subnet_id)
    files, reason = state.builds.state(key)
    if record is None and (pending is None or files != "building"):
        # a build that ended between the two reads stored the record, then dropped the pending answer: look again
        record = await offload.io(cache.get_record, subnet_id)
    if record is not None:
        return _response(request, settings, {**record, "files": "ready"})
    if pending is None:
        raise _unknown_id(subnet_id)
    waiting = {**pending, "sha256": None, "files": files, "files_error": reason}
    early = await offload.io(cache.early_sha256, key)
    return _response(request, settings, {**waiting, "artifacts": artifact_states(waiting, early)})


def _etag_matches(header: str, etag: str) -> bool:
    """``If-None-Match`` semantics: ``*``, or any listed tag equal to ``etag`` by weak comparison."""
    tags = [t.strip() for t in header.split(",") if t.strip()]
    bare = etag.removeprefix("W/")
    return "*" in tags or any(t.removeprefix("W/") == bare for t in tags)


async def _download(kind: str, subnet_id: str, request: Request, state: AppState) -> Response:
    name = DOWNLOADS[kind][0]
    suffix = os.path.splitext(name)[1]
    cache, offload = state.cache, state.offload
    key = subnet_id.split("-")[0]
    record = await offload.io(cache.get_record, subnet_id)
    if record is None and await offload.io(cache.get_pending, subnet_id) is not None:
        # an answer whose build is in flight: a file it has published already (the weights), or its entry once
        # complete (before the answer's record is stored with it)
        opened = await offload.io(cache.open_early, key, name) or await offload.io(cache.open_file, key, name)
    else:
        if record is None:  # a build that ended between the two reads stored the record, then dropped the pending
            record = await offload.io(cache.get_record, subnet_id)
        opened = await offload.io(cache.open_file, key, name) if record is not None else None
    if opened is None:
        await _not_ready_or_unknown(subnet_id, state)
    entry, handle = opened
    etag = f'"{entry.files[name]["sha256"]}"'
    if _etag_matches(request.headers.get("if-none-match", ""), etag):
        handle.close()
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers={"ETag": etag})
    # Starlette serves it (Range, If-Range, HEAD) from the very file the cache checked: /dev/fd/N opens the handle's
    # file, not whatever the path names by now
    return FileResponse(
        f"/dev/fd/{handle.fileno()}",
        stat_result=os.fstat(handle.fileno()),
        media_type="application/xml" if suffix == ".xml" else "application/octet-stream",
        filename=f"easnet-{subnet_id}{suffix}",
        headers={"ETag": etag, "Cache-Control": IMMUTABLE if kind == "weights" else REVALIDATE},
        background=BackgroundTask(handle.close),
    )


async def _not_ready_or_unknown(subnet_id: str, app_state: AppState) -> NoReturn:
    """Raise 503 with Retry-After for an answer whose files are not built yet (or whose build failed), else 404."""
    if await app_state.offload.io(app_state.cache.get_pending, subnet_id) is None:
        raise _unknown_id(subnet_id)
    state, reason = app_state.builds.state(subnet_id.split("-")[0])
    detail = {
        "building": "the files are being built; retry after Retry-After seconds, or poll GET /subnet/{id}",
        "failed": f"building the files failed ({reason}); POST /subnet again to retry",
        "not_built": "the files are not built; POST /subnet again to build them",
    }[state]
    raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=detail, headers={"Retry-After": "5"})


FILE_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}},
    206: {"description": "the byte ranges asked for with Range (several: multipart/byteranges; If-Range honoured)"},
    304: {"description": "not modified (If-None-Match matched the ETag, weakly, or was *)"},
    416: {"description": "the Range starts past the end of the file"},
    503: {"model": ErrorBody, "description": "the files are not built yet (Retry-After), or their build failed"},
    **NOT_FOUND,
}


def _download_route(kind: str) -> Callable[[str, Request, AppState], Awaitable[Response]]:
    async def download(subnet_id: str, request: Request, state: StateDep) -> Response:
        return await _download(kind, subnet_id, request, state)

    return download


for _kind, (_, _description) in DOWNLOADS.items():
    router.add_api_route(
        f"/{{subnet_id}}/{_kind.replace('_', '.')}",
        _download_route(_kind),
        methods=["GET"],
        name=f"get_subnet_{_kind}",
        description=f"The sub-network's {_description}.",
        response_class=Response,
        responses=FILE_RESPONSES,
    )
