"""The FastAPI app: ``create_app(settings)``; its ``AppState`` is made in the lifespan, where the heavy services
load in the background."""

from __future__ import annotations

import asyncio
import gc
import logging
import time
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline
from starlette.middleware.trustedhost import TrustedHostMiddleware

from easnet_search import __version__
from easnet_search.service.answers import Planner
from easnet_search.service.cache import ArtifactCache
from easnet_search.service.deps import STATE_KEY, AppState
from easnet_search.service.handlers import SafeJSONResponse, install_handlers
from easnet_search.service.middleware import (
    AccessLogMiddleware,
    BodyLimitMiddleware,
    HeaderLimitMiddleware,
    HeadMiddleware,
)
from easnet_search.service.offload import MemoLRU
from easnet_search.service.routers import devices, health, subnet
from easnet_search.service.services import ServicesLoader, load_services
from easnet_search.service.settings import Settings

log = logging.getLogger(__name__)

DESCRIPTION = (
    "Hardware-aware sub-network search over the EASNet stereo-matching supernet: POST a device (latency table) "
    "and a latency budget, get the most accurate sub-network within it, with its safetensors weights and ONNX export."
)


def _freeze_heap() -> None:
    """Collect once, then move every surviving object to the permanent generation (``gc.freeze``)."""
    started = time.perf_counter()
    gc.collect()
    gc.freeze()
    log.info(
        "froze %d loaded objects out of garbage collection in %.0f ms",
        gc.get_freeze_count(),
        1000 * (time.perf_counter() - started),
    )


async def _load(state: AppState, loader: ServicesLoader) -> None:
    """Build the services in the thread pool and publish them on ``state`` (or the error)."""
    loop = asyncio.get_running_loop()
    try:
        services = await loop.run_in_executor(state.executor, loader, state.settings)
    except Exception as exc:
        log.exception("loading the service failed")
        state.load_error = f"{type(exc).__name__}: {exc}"
        return
    # The loaded heap (torch, the supernet, tables, predictor: ~200k objects) never becomes garbage; a full
    # collection walked it in 90-120 ms, stalling every request in flight (rare, but 20 answers at once each
    # time). Frozen, collections skip it.
    await loop.run_in_executor(state.executor, _freeze_heap)
    state.services = services
    log.info("service ready")
    if state.settings.calibrate_on_start and services.calibrate is not None:
        from easnet_search.service.device_tables import calibrate_on_start

        state.executor.submit(calibrate_on_start, services, services.catalog)


def create_app(settings: Settings | None = None, loader: ServicesLoader | None = None) -> FastAPI:
    """The service app with ``settings`` (default: from ``EASNET_*`` variables); ``loader`` builds its services."""
    settings = settings if settings is not None else Settings()
    loader = loader if loader is not None else load_services

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        """Start the thread pools and the cache, load the services in the background, clean up at shutdown."""
        cache = ArtifactCache(settings.resolved_cache_dir, settings.cache_max_bytes)
        executor = ThreadPoolExecutor(settings.worker_threads, thread_name_prefix="easnet-service")
        # builds wait in threads of their own: a search never queues behind them
        build_executor = ThreadPoolExecutor(
            max(1, settings.build_processes or settings.worker_threads), thread_name_prefix="easnet-build"
        )
        state = AppState(
            settings=settings,
            cache=cache,
            planner=Planner(MemoLRU(settings.search_cache_size)),
            executor=executor,
            build_executor=build_executor,
        )
        await asyncio.get_running_loop().run_in_executor(executor, cache.prepare)
        setattr(app.state, STATE_KEY, state)
        state.refusals.install()
        loading = asyncio.create_task(_load(state, loader))
        if not settings.background_load:
            await loading
        try:
            yield
        finally:
            loading.cancel()
            state.refusals.uninstall()
            gc.unfreeze()  # what this app froze can be collected once it is gone (tests start many apps)
            services = state.services
            if services is not None and services.close is not None:
                services.close()  # first: the builds in flight end with their workers, not after them
            await state.builds.close()
            await state.offload.drain()
            cache.sync_records()  # what the answers wrote without fsync
            build_executor.shutdown(wait=True, cancel_futures=True)
            executor.shutdown(wait=True, cancel_futures=True)

    # Swagger UI and ReDoc from the assets fastapi-offline packages (FastAPI's defaults load them from a CDN,
    # which leaves /docs blank on an offline machine)
    app: FastAPI = FastAPIOffline(
        title="easnet-search",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        default_response_class=SafeJSONResponse,
    )
    install_handlers(app)
    # Added innermost first: the access log sees every answer, HEAD becomes GET before anything else runs.
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes, timeout_s=settings.body_timeout_s)
    if settings.trusted_hosts != ["*"]:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=settings.trusted_hosts)
    app.add_middleware(HeadMiddleware)
    app.add_middleware(HeaderLimitMiddleware, max_bytes=settings.max_header_bytes)
    app.add_middleware(AccessLogMiddleware)
    app.include_router(subnet.router)
    app.include_router(devices.router)
    app.include_router(health.router)
    return app
