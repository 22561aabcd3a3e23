"""The app's typed state (one ``AppState`` per app, made in the lifespan) and the FastAPI dependencies that hand
it to the routes; no route reads ``app.state`` itself."""

from __future__ import annotations

import asyncio
import hmac
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Security, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from easnet_search.latency.catalog import TableCatalog
from easnet_search.service.answers import Planner
from easnet_search.service.cache import ArtifactCache
from easnet_search.service.device_tables import MachineChecks
from easnet_search.service.offload import BuildTracker, Offload
from easnet_search.service.server_limits import RefusalCounter
from easnet_search.service.services import Services
from easnet_search.service.settings import Settings

#: the attribute of ``app.state`` holding the ``AppState`` (set in the lifespan)
STATE_KEY = "easnet"

bearer_scheme = HTTPBearer(auto_error=False, description="the EASNET_API_TOKEN setting")


@dataclass
class AppState:
    """Everything the routes share: settings, the loaded services (None until loaded), caches, pools and locks."""

    settings: Settings
    cache: ArtifactCache
    planner: Planner
    #: the bounded pool for search, extraction, export and calibration
    executor: Executor
    #: the threads that wait on builds (apart, so that searches never queue behind them)
    build_executor: Executor
    builds: BuildTracker = field(default_factory=BuildTracker)
    offload: Offload = field(init=False)
    machine_checks: MachineChecks = field(default_factory=MachineChecks)
    #: uvicorn's refusals over ``EASNET_MAX_CONNECTIONS``, counted from its log while this app runs
    refusals: RefusalCounter = field(default_factory=RefusalCounter)
    #: one table upload at a time (the conflict check and the write are one step)
    upload_lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    #: one calibration at a time (it times the machine)
    calibrate_lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    services: Services | None = None
    #: why loading failed (``"<type>: <message>"``), None while loading or once loaded
    load_error: str | None = None

    def __post_init__(self) -> None:
        self.offload = Offload(self.executor, self.build_executor)


# The dependencies are ``async def`` although none awaits: FastAPI runs a plain ``def`` dependency in a worker
# thread, and those hops were a tenth of a cached POST /subnet's time on the event loop (py-spy, session 7).


async def get_state(request: Request) -> AppState:
    """The app's state (made in the lifespan)."""
    state: AppState = getattr(request.app.state, STATE_KEY)
    return state


StateDep = Annotated[AppState, Depends(get_state)]


async def get_services(state: StateDep) -> Services:
    """The loaded services; 503 while they load or if loading failed."""
    if state.services is None:
        error = state.load_error
        detail = f"the service failed to load: {error}" if error else "the service is still loading; retry shortly"
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=detail, headers={"Retry-After": "5"})
    return state.services


async def get_catalog(state: StateDep) -> TableCatalog:
    """The table catalog, reloaded first (off the event loop) if a tables folder changed, e.g. by another worker."""
    catalog = (await get_services(state)).catalog
    if catalog.changed():
        await state.offload.io(catalog.refresh)
    return catalog


async def require_upload_token(
    state: StateDep, credentials: Annotated[HTTPAuthorizationCredentials | None, Security(bearer_scheme)]
) -> None:
    """Allow the request only with ``Authorization: Bearer <EASNET_API_TOKEN>`` (403 when uploads are disabled)."""
    token = state.settings.token()
    if not token:
        detail = "table uploads are disabled: the server has no EASNET_API_TOKEN setting"
        raise HTTPException(status.HTTP_403_FORBIDDEN, detail=detail)
    if credentials is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="this endpoint needs the header 'Authorization: Bearer <token>' (the server's EASNET_API_TOKEN)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    if not hmac.compare_digest(credentials.credentials.encode(), token.encode()):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="the bearer token does not match the server's EASNET_API_TOKEN",
            headers={"WWW-Authenticate": 'Bearer error="invalid_token"'},
        )


ServicesDep = Annotated[Services, Depends(get_services)]
CatalogDep = Annotated[TableCatalog, Depends(get_catalog)]
