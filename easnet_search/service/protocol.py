"""The HTTP protocols ``easnet serve`` runs: uvicorn's httptools (default) or h11 protocol with a deadline on the
request head, a bound on its size, and the refusals of its connection limit counted.

uvicorn (0.58) bounds an idle keep-alive connection (``timeout_keep_alive``) and the size of an unfinished head
(``h11_max_incomplete_event_size``), but not the time a head takes: its keep-alive timer is first armed after a
response and is cancelled by the first byte of the next request, so a client that opens a connection and sends
nothing, or sends its head a byte at a time, holds the connection (and a slot of ``limit_concurrency``) for ever.
ASGI middleware runs only once the head is complete, too late. Here a timer is armed whenever the connection
waits for a request head (when it opens, and after each response) and cancelled once the head is complete; when
it fires the connection is closed (with a 408 if part of a head had arrived).

The limit on connections is uvicorn's own test, made where the refusal can be counted and logged at WARNING
once per ``connection_stats.LOG_EVERY_S`` with the running count (uvicorn logs every refusal, uncounted).

httptools (llhttp, in C) parses a request in a fraction of h11's time (pure Python), the largest share of a
cached answer's server time after the app's own (BENCHMARKS.md, "HTTP service under load"); it bounds neither
an unfinished head's size nor its time, so both are bounded here. h11 stays available
(``EASNET_HTTP_PARSER=h11``).
"""

from __future__ import annotations

import asyncio
import functools
import logging
from typing import Any

import h11
from uvicorn.config import Config
from uvicorn.protocols.http.flow_control import service_unavailable
from uvicorn.protocols.http.h11_impl import H11Protocol
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol
from uvicorn.server import ServerState

from easnet_search.service.connection_stats import HEAD_TIMEOUTS, REJECTED

log = logging.getLogger(__name__)

#: what a client that began a head and did not finish it in time is told before the connection closes
REQUEST_TIMEOUT = (
    b"HTTP/1.1 408 Request Timeout\r\ncontent-type: text/plain; charset=utf-8\r\nconnection: close\r\n"
    b"content-length: 15\r\n\r\nRequest Timeout"
)
#: what a client whose unfinished head outgrew the limit is told before the connection closes
HEAD_TOO_LARGE = (
    b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-type: text/plain; charset=utf-8\r\n"
    b"connection: close\r\ncontent-length: 31\r\n\r\nRequest Header Fields Too Large"
)
#: ``uvicorn.run(http=...)`` takes an import path: ``--workers`` processes import the class themselves
PROTOCOL_PATHS = {
    "httptools": "easnet_search.service.protocol:GuardedHttpToolsProtocol",
    "h11": "easnet_search.service.protocol:GuardedH11Protocol",
}


@functools.cache
def configured_head_limits() -> tuple[float, int]:
    """``EASNET_HEADER_TIMEOUT_S`` and ``EASNET_MAX_HEADER_BYTES`` of this process (each uvicorn worker reads its
    settings from the environment)."""
    from easnet_search.service.settings import Settings

    settings = Settings()
    return settings.header_timeout_s, settings.max_header_bytes


class _Guards:
    """What both protocols add to uvicorn's: the head deadline and the counted connection-limit gate. A subclass
    says whether the connection waits for a request head and how many bytes of one have arrived."""

    #: seconds a request head may take (None: ``EASNET_HEADER_TIMEOUT_S``)
    head_timeout_s: float | None = None
    # uvicorn's protocol attributes the guards use (set by its __init__ / connection_made)
    app: Any
    loop: asyncio.AbstractEventLoop
    transport: asyncio.Transport
    client: tuple[str, int] | None
    connections: set[Any]
    tasks: set[Any]
    limit_concurrency: int | None

    def __init__(
        self,
        config: Config,
        server_state: ServerState,
        app_state: dict[str, Any],
        _loop: asyncio.AbstractEventLoop | None = None,
    ) -> None:
        super().__init__(config, server_state, app_state, _loop)  # type: ignore[call-arg]
        self._init_guards()

    def _init_guards(self) -> None:
        timeout_s, self._max_head_bytes = configured_head_limits()
        self._head_timeout = self.head_timeout_s if self.head_timeout_s is not None else timeout_s
        self._head_timer: asyncio.TimerHandle | None = None
        # uvicorn's own test refuses without a trace we can count: the gate below makes the same test instead
        self._connection_limit, self.limit_concurrency = self.limit_concurrency, None
        self.app = functools.partial(self._gate, self.app)

    async def _gate(self, app: Any, scope: Any, receive: Any, send: Any) -> None:
        """uvicorn's ``limit_concurrency`` test (503 over it), counted; run inside the request's task."""
        limit = self._connection_limit
        # uvicorn tests before it adds the request's task to ``tasks``; this runs in it, so it is one more here
        if limit is not None and (len(self.connections) >= limit or len(self.tasks) - 1 >= limit):
            REJECTED.add(
                f"{len(self.connections)} connections, {len(self.tasks) - 1} requests in flight; {self._client()}"
            )
            await service_unavailable(scope, receive, send)
            return
        await app(scope, receive, send)

    def _client(self) -> str:
        return f"{self.client[0]}:{self.client[1]}" if self.client else "unknown client"

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        """Open the connection and give its first request head ``head_timeout_s`` to arrive."""
        super().connection_made(transport)  # type: ignore[misc]
        self._watch_head()

    def on_response_complete(self) -> None:
        """After a response the connection waits for the next head: a fresh deadline for it."""
        super().on_response_complete()  # type: ignore[misc]
        self._watch_head()

    def connection_lost(self, exc: Exception | None) -> None:
        """Close as uvicorn does, and stop the timer."""
        self._stop_head_timer()
        super().connection_lost(exc)  # type: ignore[misc]

    def _waiting_for_head(self) -> bool:
        raise NotImplementedError

    def _head_bytes(self) -> int:
        """Bytes of an unfinished request head received so far (0: none began)."""
        raise NotImplementedError

    def _watch_head(self) -> None:
        """Arm the timer while a head is awaited (never re-armed by more bytes of it), stop it once it is in."""
        if self.transport is None or self.transport.is_closing() or not self._waiting_for_head():
            self._stop_head_timer()
        elif self._head_timer is None:
            self._head_timer = self.loop.call_later(self._head_timeout, self._head_timed_out)

    def _stop_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        """Close a connection whose head did not arrive in time (408 first when part of one had)."""
        self._head_timer = None
        if self.transport.is_closing() or not self._waiting_for_head():
            return
        started = self._head_bytes()
        what = f"{started} bytes of a head" if started else "no request"
        HEAD_TIMEOUTS.add(f"{what} in {self._head_timeout:g} s from {self._client()}")
        if started:  # nothing else is being written on this connection: no response is in flight
            self.transport.write(REQUEST_TIMEOUT)
        self.transport.close()


class GuardedH11Protocol(_Guards, H11Protocol):
    """uvicorn's ``H11Protocol`` with a request-head deadline and counted connection-limit refusals (h11 bounds
    an unfinished head's size itself: ``h11_max_incomplete_event_size``)."""

    def data_received(self, data: bytes) -> None:
        """Parse as uvicorn does; a complete head stops the timer (a partial one leaves it running)."""
        super().data_received(data)
        self._watch_head()

    def _waiting_for_head(self) -> bool:
        return self.conn.their_state is h11.IDLE and self.conn.our_state is h11.IDLE

    def _head_bytes(self) -> int:
        return len(self.conn.trailing_data[0])


class GuardedHttpToolsProtocol(_Guards, HttpToolsProtocol):
    """uvicorn's ``HttpToolsProtocol`` with a request-head deadline, a bound on an unfinished head's size
    (``EASNET_MAX_HEADER_BYTES``: 431) and counted connection-limit refusals."""

    #: bytes received since the last complete head while a head is awaited
    _partial = 0

    def data_received(self, data: bytes) -> None:
        """Parse as uvicorn does; count what arrives of an unfinished head (431 over the limit); a complete head
        stops the timer."""
        waiting = self._waiting_for_head()
        super().data_received(data)
        if self.transport.is_closing():
            self._stop_head_timer()
            return
        if waiting and self._waiting_for_head():  # still no complete head: all of it is head so far
            self._partial += len(data)
            if self._partial > self._max_head_bytes:
                self.transport.write(HEAD_TOO_LARGE)
                self.transport.close()
                self._stop_head_timer()
                return
        self._watch_head()

    def on_headers_complete(self) -> None:
        """A head is in: its bytes no longer count against the next one."""
        self._partial = 0
        super().on_headers_complete()

    def _waiting_for_head(self) -> bool:
        # uvicorn's own test in ``shutdown``: no request yet, or the latest one answered (a pipelined head that
        # is in has made a new cycle)
        return self.cycle is None or self.cycle.response_complete

    def _head_bytes(self) -> int:
        return self._partial
