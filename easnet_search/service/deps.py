"""FastAPI dependencies: everything a route needs comes from ``app.state`` through these (tests override them)."""

from __future__ import annotations

import asyncio
import contextvars
import functools
import hmac
from collections.abc import Callable
from concurrent.futures import Executor
from typing import Annotated, Any, TypeVar

from fastapi import Depends, HTTPException, Request, Security, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from easnet_search.latency.catalog import TableCatalog
from easnet_search.service.builds import BuildTracker
from easnet_search.service.cache import ArtifactCache, MemoLRU
from easnet_search.service.services import Services
from easnet_search.service.settings import Settings

T = TypeVar("T")

bearer_scheme = HTTPBearer(auto_error=False, description="the EASNET_API_TOKEN setting")

# The dependencies are ``async def`` although none awaits: FastAPI runs a plain ``def`` dependency in a worker
# thread, and those hops were a tenth of a cached POST /subnet's time on the event loop (py-spy, session 7).


async def get_settings(request: Request) -> Settings:
    """The app's settings."""
    return request.app.state.settings


async def get_services(request: Request) -> Services:
    """The loaded services; 503 while they load or if loading failed."""
    services = request.app.state.services
    if services is None:
        error = request.app.state.load_error
        detail = f"the service failed to load: {error}" if error else "the service is still loading; retry shortly"
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=detail, headers={"Retry-After": "5"})
    return services


async def get_cache(request: Request) -> ArtifactCache:
    """The sub-network cache."""
    return request.app.state.cache


async def get_search_memo(request: Request) -> MemoLRU[Any, Any]:
    """The in-memory memo of search results."""
    return request.app.state.search_memo


async def get_executor(request: Request) -> Executor:
    """The thread pool for CPU-heavy work."""
    return request.app.state.executor


class Offload:
    """Runs blocking work off the event loop: CPU-heavy work in the app's bounded pool, small file I/O apart.

    Keeping the two apart means a pool busy extracting and exporting never delays cached answers.
    """

    def __init__(self, executor: Executor, builds: Executor | None = None) -> None:
        self.executor = executor
        #: the threads that wait on builds: apart, so that searches never queue behind builds
        self.builds = builds if builds is not None else executor

    async def cpu(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` in the pool for search, extraction and export (``EASNET_WORKER_THREADS``)."""
        # with the caller's context, so log lines of the work carry the request's id
        call = functools.partial(contextvars.copy_context().run, fn, *args)
        return await asyncio.get_running_loop().run_in_executor(self.executor, call)

    async def io(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` (quick file work) in asyncio's default thread pool."""
        return await asyncio.to_thread(fn, *args)


async def get_offload(request: Request, executor: Annotated[Executor, Depends(get_executor)]) -> Offload:
    """A runner of blocking work in the app's thread pools (searches and builds apart)."""
    return Offload(executor, getattr(request.app.state, "build_executor", None))


async def get_builds(request: Request) -> BuildTracker:
    """The builds running behind the answers."""
    return request.app.state.builds


async def get_catalog(
    services: Annotated[Services, Depends(get_services)], offload: Annotated[Offload, Depends(get_offload)]
) -> TableCatalog:
    """The table catalog, reloaded first (off the event loop) if a tables folder changed, e.g. by another worker."""
    catalog = services.catalog
    if catalog.changed():
        await offload.io(catalog.refresh)
    return catalog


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
SearchMemoDep = Annotated[MemoLRU[Any, Any], Depends(get_search_memo)]
BuildsDep = Annotated[BuildTracker, Depends(get_builds)]
ExecutorDep = Annotated[Executor, Depends(get_executor)]
OffloadDep = Annotated[Offload, Depends(get_offload)]
CatalogDep = Annotated[TableCatalog, Depends(get_catalog)]
