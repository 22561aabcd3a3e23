"""FastAPI dependencies: everything a route needs comes from the app's ``AppState`` through these (tests override
them); no route reads ``app.state`` itself."""

from __future__ import annotations

import hmac
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, Security, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from easnet_search.latency.catalog import TableCatalog
from easnet_search.service.answers import Planner
from easnet_search.service.builds import BuildTracker
from easnet_search.service.cache import ArtifactCache
from easnet_search.service.machine_checks import MachineChecks
from easnet_search.service.offload import Offload
from easnet_search.service.services import Services
from easnet_search.service.settings import Settings
from easnet_search.service.state import AppState

#: the attribute of ``app.state`` holding the ``AppState`` (set in the lifespan)
STATE_KEY = "easnet"

bearer_scheme = HTTPBearer(auto_error=False, description="the EASNET_API_TOKEN setting")

# The dependencies are ``async def`` although none awaits: FastAPI runs a plain ``def`` dependency in a worker
# thread, and those hops were a tenth of a cached POST /subnet's time on the event loop (py-spy, session 7).


async def get_state(request: Request) -> AppState:
    """The app's state (made in the lifespan)."""
    state: AppState = getattr(request.app.state, STATE_KEY)
    return state


StateDep = Annotated[AppState, Depends(get_state)]


async def get_settings(state: StateDep) -> Settings:
    """The app's settings."""
    return state.settings


async def get_services(state: StateDep) -> Services:
    """The loaded services; 503 while they load or if loading failed."""
    if state.services is None:
        error = state.load_error
        detail = f"the service failed to load: {error}" if error else "the service is still loading; retry shortly"
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=detail, headers={"Retry-After": "5"})
    return state.services


async def get_cache(state: StateDep) -> ArtifactCache:
    """The sub-network cache."""
    return state.cache


async def get_executor(state: StateDep) -> Executor:
    """The thread pool for CPU-heavy work."""
    return state.executor


async def get_offload(state: StateDep) -> Offload:
    """A runner of blocking work in the app's thread pools (searches and builds apart)."""
    return state.offload


async def get_builds(state: StateDep) -> BuildTracker:
    """The builds running behind the answers."""
    return state.builds


async def get_machine_checks(state: StateDep) -> MachineChecks:
    """This machine's fingerprint checks of its tables."""
    return state.machine_checks


async def get_catalog(
    services: Annotated[Services, Depends(get_services)], offload: Annotated[Offload, Depends(get_offload)]
) -> TableCatalog:
    """The table catalog, reloaded first (off the event loop) if a tables folder changed, e.g. by another worker."""
    catalog = services.catalog
    if catalog.changed():
        await offload.io(catalog.refresh)
    return catalog


@dataclass(frozen=True)
class SubnetContext:
    """Everything ``POST /subnet`` needs, resolved as one dependency: FastAPI pays per dependency and request
    (py-spy put a fifth of a cached answer's event-loop samples in solving the eight it had)."""

    settings: Settings
    services: Services
    catalog: TableCatalog
    cache: ArtifactCache
    planner: Planner
    offload: Offload
    builds: BuildTracker


async def get_subnet_context(state: StateDep) -> SubnetContext:
    """The loaded services (503 while loading, as ``get_services``), the fresh catalog and the app's caches."""
    services = await get_services(state)
    catalog = await get_catalog(services, state.offload)
    return SubnetContext(state.settings, services, catalog, state.cache, state.planner, state.offload, state.builds)


async def require_upload_token(
    settings: Annotated[Settings, Depends(get_settings)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Security(bearer_scheme)],
) -> None:
    """Allow the request only with ``Authorization: Bearer <EASNET_API_TOKEN>`` (403 when uploads are disabled)."""
    token = settings.token()
    if not token:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            detail="table uploads are disabled: the server has no EASNET_API_TOKEN setting",
        )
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


SettingsDep = Annotated[Settings, Depends(get_settings)]
ServicesDep = Annotated[Services, Depends(get_services)]
CacheDep = Annotated[ArtifactCache, Depends(get_cache)]
BuildsDep = Annotated[BuildTracker, Depends(get_builds)]
ExecutorDep = Annotated[Executor, Depends(get_executor)]
OffloadDep = Annotated[Offload, Depends(get_offload)]
CatalogDep = Annotated[TableCatalog, Depends(get_catalog)]
MachineChecksDep = Annotated[MachineChecks, Depends(get_machine_checks)]
SubnetContextDep = Annotated[SubnetContext, Depends(get_subnet_context)]
