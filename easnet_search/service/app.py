"""The FastAPI app: ``create_app(settings)``; its ``AppState`` is made in the lifespan, where the heavy services
load in the background; the middlewares bound and log every request."""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import time
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from easnet_search import __version__
from easnet_search.service.answers import Planner
from easnet_search.service.builds import BuildTracker
from easnet_search.service.cache import ArtifactCache, MemoLRU
from easnet_search.service.deps import STATE_KEY
from easnet_search.service.handlers import SafeJSONResponse, install_handlers
from easnet_search.service.request_id import HEADER, REQUEST_ID, request_id_for
from easnet_search.service.routers import devices, health, subnet
from easnet_search.service.services import ServicesLoader, load_services
from easnet_search.service.settings import Settings
from easnet_search.service.state import AppState

log = logging.getLogger(__name__)
access_log = logging.getLogger("easnet_search.access")

DESCRIPTION = (
    "Hardware-aware sub-network search over the EASNet stereo-matching supernet: POST a device (latency table) "
    "and a latency budget, get the most accurate sub-network within it, with its safetensors weights and ONNX export."
)


class BodyLimitMiddleware:
    """Answer 413 to request bodies over ``max_bytes`` (by Content-Length, or counted when streamed), and 408 to
    bodies that do not arrive within ``timeout_s`` (a slow client must not hold a connection open for ever)."""

    def __init__(self, app: ASGIApp, max_bytes: int, timeout_s: float = 10.0) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.timeout_s = timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Check the declared size, then buffer at most ``max_bytes`` of the body before passing it on."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None:
            try:
                size = int(declared)
            except ValueError:
                await self._reject(send, 400, f"Content-Length {declared.decode(errors='replace')!r} is not a number")
                return
            if size > self.max_bytes:
                await self._reject(send, 413, self._message(size))
                return
        messages: list[Message] = []
        received = 0
        deadline = asyncio.get_running_loop().time() + self.timeout_s
        while True:
            try:
                message = await asyncio.wait_for(receive(), max(deadline - asyncio.get_running_loop().time(), 0.0))
            except TimeoutError:
                await self._reject(send, 408, f"the request body did not arrive within {self.timeout_s:g} s")
                return
            messages.append(message)
            if message["type"] != "http.request":
                break
            received += len(message.get("body", b""))
            if received > self.max_bytes:
                await self._reject(send, 413, self._message(received, at_least=True))
                return
            if not message.get("more_body", False):
                break

        async def replay() -> Message:
            return messages.pop(0) if messages else await receive()

        await self.app(scope, replay, send)

    def _message(self, size: int, at_least: bool = False) -> str:
        return (
            f"request body is {'over ' if at_least else ''}{size} bytes; the limit is {self.max_bytes} bytes "
            "(EASNET_MAX_BODY_BYTES)"
        )

    @staticmethod
    async def _reject(send: Send, code: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        await send({"type": "http.response.start", "status": code, "headers": headers + [(b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})


class HeaderLimitMiddleware:
    """431 for a request line plus headers over ``max_bytes``: uvicorn bounds only what is still incomplete, so a
    large header block that arrives at once got through (EASNET_MAX_HEADER_BYTES is the documented limit)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Count the request line and every header as sent (name, value, separators) before anything runs."""
        if scope["type"] == "http":
            size = len(scope.get("raw_path") or b"") + len(scope.get("query_string") or b"") + len(scope["method"])
            size += sum(len(k) + len(v) + 4 for k, v in scope.get("headers") or [])
            if size > self.max_bytes:
                await BodyLimitMiddleware._reject(
                    send,
                    431,
                    f"the request line and headers are {size} bytes; the limit is {self.max_bytes} bytes "
                    "(EASNET_MAX_HEADER_BYTES)",
                )
                return
        await self.app(scope, receive, send)


class HeadMiddleware:
    """HEAD on every GET route: run the GET and send its status and headers without the body."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Rewrite HEAD to GET and drop the body bytes on the way out (Content-Length stays the GET's)."""
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return

        async def headers_only(message: Message) -> None:
            if message["type"] == "http.response.body":
                if message.get("more_body", False):
                    return
                message = {"type": "http.response.body", "body": b""}
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, headers_only)


#: health probes answered 200 are logged at DEBUG: a load balancer polling them must not flood the INFO log
PROBE_PATHS = frozenset({"/healthz", "/readyz"})


class AccessLogMiddleware:
    """One structured (JSON) line per request on the ``easnet_search.access`` logger, with the request's id
    (``X-Request-ID``: the client's when sane, else a new one; sent back on the answer)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Time the request and log method, path, status, bytes sent, milliseconds and client."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        loop = asyncio.get_running_loop()
        start = loop.time()
        seen = {"status": 500, "bytes": 0}
        rid = request_id_for(dict(scope.get("headers") or []).get(HEADER.encode()))
        REQUEST_ID.set(rid)  # each request runs in a task of its own: this is its context

        async def counting(message: Message) -> None:
            if message["type"] == "http.response.start":
                seen["status"] = message["status"]
                headers = [(k, v) for k, v in message.get("headers", []) if k.lower() != HEADER.encode()]
                message = {**message, "headers": [*headers, (HEADER.encode(), rid.encode())]}
            elif message["type"] == "http.response.body":
                seen["bytes"] += len(message.get("body", b""))
            await send(message)

        try:
            await self.app(scope, receive, counting)
        finally:
            client = scope.get("client")
            record = {
                "request_id": rid,
                "method": scope["method"],
                "path": scope["path"],
                "status": seen["status"],
                "bytes": seen["bytes"],
                "ms": round((loop.time() - start) * 1000.0, 2),
                "client": f"{client[0]}:{client[1]}" if client else None,
            }
            probe = scope["path"] in PROBE_PATHS and seen["status"] == 200
            access_log.log(logging.DEBUG if probe else logging.INFO, json.dumps(record, ensure_ascii=True))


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

        state.calibrating = loop.run_in_executor(state.executor, calibrate_on_start, services, services.catalog)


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
            builds=BuildTracker(),
        )
        await asyncio.get_running_loop().run_in_executor(executor, cache.prepare)
        setattr(app.state, STATE_KEY, state)
        state.refusals.install()
        loading = asyncio.create_task(_load(state, loader))
        state.loading = loading
        if not settings.background_load:
            await loading
        try:
            yield
        finally:
            loading.cancel()
            state.refusals.uninstall()
            gc.unfreeze()  # what this app froze can be collected once it is gone (tests start many apps)
            await state.builds.close()
            await state.offload.drain()
            cache.sync_records()  # what the answers wrote without fsync
            services = state.services
            if services is not None and services.close is not None:
                services.close()
            build_executor.shutdown(wait=True, cancel_futures=True)
            executor.shutdown(wait=True, cancel_futures=True)

    # Swagger UI and ReDoc from the assets fastapi-offline packages (FastAPI's defaults load them from a CDN,
    # which leaves /docs blank on an offline machine)
    app: FastAPI = FastAPIOffline(
        title="easnet-search",
        version=__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        openapi_url="/openapi.json",
        docs_url="/docs",
        redoc_url="/redoc",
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
