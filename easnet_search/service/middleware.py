"""The ASGI middlewares that bound and log every request, and the request id they give it.

A client may send its own ``X-Request-ID`` (a proxy's, to follow a request across services); one that is not
1-64 characters of letters, digits, ``.``, ``_`` and ``-`` is replaced, so that log lines stay one line each.
"""

from __future__ import annotations

import asyncio
import contextvars
import json
import logging
import re
import uuid

from starlette.types import ASGIApp, Message, Receive, Scope, Send

access_log = logging.getLogger("easnet_search.access")

HEADER = "x-request-id"
_SANE = re.compile(r"[A-Za-z0-9._-]{1,64}")
#: the id of the request being served in this task (or thread, when work is offloaded with its context)
REQUEST_ID: contextvars.ContextVar[str | None] = contextvars.ContextVar("easnet_request_id", default=None)
#: health probes answered 200 are logged at DEBUG: a load balancer polling them must not flood the INFO log
PROBE_PATHS = frozenset({"/healthz", "/readyz"})


def request_id_for(header: bytes | None) -> str:
    """The client's ``X-Request-ID`` when it is sane, else a fresh random id."""
    if header and _SANE.fullmatch(text := header.decode("latin-1")):
        return text
    return uuid.uuid4().hex[:16]


class RequestIdFilter(logging.Filter):
    """Adds ``request_id`` to every record ("-" outside a request), for ``%(request_id)s`` in a log format."""

    def filter(self, record: logging.LogRecord) -> bool:
        """Never drops a record; only annotates it."""
        record.request_id = REQUEST_ID.get() or "-"
        return True


async def reject(send: Send, code: int, detail: str) -> None:
    """Answer ``code`` with ``{"detail": detail}`` and close the connection."""
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": code, "headers": headers + [(b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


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
                await reject(send, 400, f"Content-Length {declared.decode(errors='replace')!r} is not a number")
                return
            if size > self.max_bytes:
                await reject(send, 413, self._message(size))
                return
        messages: list[Message] = []
        received = 0
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.timeout_s
        while True:
            try:
                message = await asyncio.wait_for(receive(), max(deadline - loop.time(), 0.0))
            except TimeoutError:
                await reject(send, 408, f"the request body did not arrive within {self.timeout_s:g} s")
                return
            messages.append(message)
            if message["type"] != "http.request":
                break
            received += len(message.get("body", b""))
            if received > self.max_bytes:
                await reject(send, 413, self._message(received, at_least=True))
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
                limit = f"the limit is {self.max_bytes} bytes (EASNET_MAX_HEADER_BYTES)"
                await reject(send, 431, f"the request line and headers are {size} bytes; {limit}")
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


class AccessLogMiddleware:
    """One JSON line per request on the ``easnet_search.access`` logger, with the request's id (sent back too)."""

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
