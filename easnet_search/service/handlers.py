"""The service layer's typed errors and the one map from typed exceptions to HTTP answers (``install_handlers``)."""

from __future__ import annotations

import json
import logging
import math
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from easnet_search.latency.entry import ResolutionNotProfiled, UnknownDevice
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.service.cache_entry import CacheUnavailable
from easnet_search.service.middleware import HEADER, REQUEST_ID

log = logging.getLogger(__name__)


class ServiceError(Exception):
    """A request the service layer refuses (it never raises an HTTP error itself); ``str(exc)`` is the message."""


class TableRejected(ServiceError):
    """An upload that is not an acceptable latency table (bad name, not JSON, invalid, too large)."""


class UploadsUnavailable(ServiceError):
    """This server has no folder to store uploaded tables in."""


class TableExists(ServiceError):
    """A table of the uploaded name exists and the upload did not ask to replace it."""


class TableNotFound(ServiceError):
    """No latency table of the name asked for."""


class NotCalibratable(ServiceError):
    """The table was not profiled on this machine's CPU model, so it cannot be timed here."""


class CalibrationUnavailable(ServiceError):
    """This server cannot calibrate tables (no calibrator, or no upload folder to write the refit into)."""


#: the status of each of the service layer's errors
SERVICE_ERROR_STATUS: dict[type[ServiceError], int] = {
    TableRejected: 422,
    UploadsUnavailable: 403,
    TableExists: 409,
    TableNotFound: 404,
    NotCalibratable: 422,
    CalibrationUnavailable: 503,
}


def _finite(value: Any) -> Any:
    """``value`` with non-finite floats (NaN, infinities: not JSON) replaced by their names."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


class SafeJSONResponse(JSONResponse):
    """JSON with non-ASCII escaped: a lone surrogate from a client (``"\\ud800"``) echoed in an error message is
    valid escaped JSON, where Starlette's UTF-8 encoding raised and turned the 4xx into a 500."""

    def render(self, content: Any) -> bytes:
        """``content`` as compact ASCII JSON (NaN refused, as Starlette does)."""
        return json.dumps(content, ensure_ascii=True, allow_nan=False, separators=(",", ":")).encode("ascii")


async def validation_error(request: Request, exc: Exception) -> JSONResponse:
    """422 with FastAPI's error list, made JSON-safe (a NaN input must not turn the 422 into a 500)."""
    errors = exc.errors() if isinstance(exc, RequestValidationError) else [{"msg": str(exc)}]
    return SafeJSONResponse({"detail": _finite(jsonable_encoder(errors, custom_encoder={float: _finite}))}, 422)


async def typed_error(request: Request, exc: Exception) -> JSONResponse:
    """The answer of each typed error of the search, the catalog, the cache and the service layer."""
    if isinstance(exc, UnknownDevice):
        return SafeJSONResponse({"detail": str(exc), "known": exc.known}, 404)
    if isinstance(exc, ResolutionNotProfiled):
        return SafeJSONResponse({"detail": str(exc), "device": exc.device}, 422)
    if isinstance(exc, NoFeasibleArch):
        fastest = exc.fastest_ms if math.isfinite(exc.fastest_ms) else None
        return SafeJSONResponse({"detail": str(exc), "fastest_ms": fastest, "device": exc.table_name}, 422)
    if isinstance(exc, CacheUnavailable):  # a full or read-only disk: the same request succeeds once there is room
        detail = f"{exc.strerror}; nothing was stored, retry later"
        return SafeJSONResponse({"detail": detail}, 503, headers={"Retry-After": "30"})
    code = next((c for cls, c in SERVICE_ERROR_STATUS.items() if isinstance(exc, cls)), None)
    if code is None:
        return await internal_error(request, exc)
    return SafeJSONResponse({"detail": str(exc)}, code)


async def internal_error(request: Request, exc: Exception) -> JSONResponse:
    """500 naming the request id, with the traceback logged once under that id (the client can quote it)."""
    rid = REQUEST_ID.get() or "-"
    log.error("unhandled %s serving %s %s", type(exc).__name__, request.method, request.url.path, exc_info=exc)
    body = {"detail": "internal server error; the server's log has the details", "request_id": rid}
    return SafeJSONResponse(body, 500, headers={HEADER: rid})


def install_handlers(app: FastAPI) -> None:
    """Answer each typed error with its status, anything else with a 500."""
    app.add_exception_handler(RequestValidationError, validation_error)
    for cls in (UnknownDevice, ResolutionNotProfiled, NoFeasibleArch, CacheUnavailable, ServiceError):
        app.add_exception_handler(cls, typed_error)
    app.add_exception_handler(Exception, internal_error)
