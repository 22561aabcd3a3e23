"""``/healthz`` (the process answers) and ``/readyz`` (the supernet and the latency tables are loaded)."""

from __future__ import annotations

from fastapi import APIRouter, status
from fastapi.responses import JSONResponse

from easnet_search.service.deps import StateDep
from easnet_search.service.schemas import Health, Readiness

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> Health:
    """Liveness: the server answers (it does not wait for loading)."""
    return Health(status="ok")


@router.get(
    "/readyz",
    response_model=Readiness,
    responses={503: {"model": Readiness, "description": "loading, failed to load, or no latency tables"}},
)
async def readyz(state: StateDep) -> Readiness | JSONResponse:
    """Readiness: the supernet, the predictor and at least one latency table are loaded; with the connections this
    server process refused (over ``EASNET_MAX_CONNECTIONS``)."""
    refused = state.refusals.refused.count
    services = state.services
    if services is None:
        detail = state.load_error or "loading the supernet, predictor and latency tables"
        body = Readiness(
            status="failed" if state.load_error else "loading", detail=detail, rejected_connections=refused
        )
        return JSONResponse(body.model_dump(), status.HTTP_503_SERVICE_UNAVAILABLE, headers={"Retry-After": "5"})
    tables, sha = len(services.catalog.names()), services.supernet_id
    if tables == 0:
        detail = "no latency tables: upload one with POST /devices/{name}/latency-table"
        body = Readiness(status="no-tables", detail=detail, tables=0, supernet_sha256=sha, rejected_connections=refused)
        return JSONResponse(body.model_dump(), status.HTTP_503_SERVICE_UNAVAILABLE)
    return Readiness(status="ready", tables=tables, supernet_sha256=sha, rejected_connections=refused)
