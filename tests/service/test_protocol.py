"""The protocol ``easnet serve`` runs: a request head that does not arrive in time closes its connection, and the
connection limit's refusals are counted, logged (rate-limited) and reported by ``/readyz``."""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn
from serve_process import free_port, start_server

from easnet_search.service import connection_stats
from easnet_search.service.connection_stats import RateLimitedCounter
from easnet_search.service.protocol import GuardedH11Protocol, GuardedHttpToolsProtocol

#: generous bounds on waiting for the server: the tests assert what happens, not how soon
WAIT_S = 20.0


def _read_until_closed(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection (``socket.timeout`` if it never does)."""
    sock.settimeout(WAIT_S)
    got = b""
    while chunk := sock.recv(4096):
        got += chunk
    return got


async def _app(scope, receive, send):  # type: ignore[no-untyped-def]
    """A slow answer (longer than the head deadline: a request whose head is in is never cut off)."""
    if scope["type"] != "http":
        return
    await asyncio.sleep(0.5)
    await send({"type": "http.response.start", "status": 200, "headers": [(b"content-length", b"2")]})
    await send({"type": "http.response.body", "body": b"ok"})


@pytest.fixture(params=[GuardedHttpToolsProtocol, GuardedH11Protocol], ids=["httptools", "h11"])
def protocol(request: pytest.FixtureRequest) -> type:
    """Each protocol ``easnet serve`` can run (``EASNET_HTTP_PARSER``)."""
    return request.param


@pytest.fixture
def server(request: pytest.FixtureRequest, protocol: type) -> Iterator[str]:
    """uvicorn in a thread with ``protocol`` (head deadline and connection limit from an indirect parameter:
    ``head_timeout_s``, ``limit``); its address."""
    options = getattr(request, "param", {})
    protocol = type("TestProtocol", (protocol,), {"head_timeout_s": options.get("head_timeout_s", 0.3)})
    port = free_port()
    config = uvicorn.Config(
        _app,
        host="127.0.0.1",
        port=port,
        http=protocol,
        lifespan="off",
        log_level="warning",
        limit_concurrency=options.get("limit"),
        timeout_keep_alive=30,
    )
    uv = uvicorn.Server(config)
    thread = threading.Thread(target=uv.run, daemon=True)
    thread.start()
    for _ in range(int(WAIT_S / 0.05)):
        if uv.started:
            break
        threading.Event().wait(0.05)
    assert uv.started, "uvicorn did not start"
    try:
        yield f"127.0.0.1:{port}"
    finally:
        uv.should_exit = True
        thread.join(WAIT_S)


def _connect(address: str) -> socket.socket:
    host, port = address.split(":")
    return socket.create_connection((host, int(port)), timeout=WAIT_S)


def test_a_partial_head_gets_408_and_the_connection_closed(server: str) -> None:
    before = connection_stats.HEAD_TIMEOUTS.count
    with _connect(server) as sock:
        sock.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")  # the blank line that ends the head never comes
        got = _read_until_closed(sock)
    assert got.startswith(b"HTTP/1.1 408 ") and b"connection: close" in got
    assert connection_stats.HEAD_TIMEOUTS.count == before + 1


def test_a_head_sent_byte_by_byte_does_not_extend_the_deadline(server: str) -> None:
    with _connect(server) as sock:
        head = b"GET / HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 200
        closed = False
        for byte in head:  # one byte every 20 ms: the head would take 4 s, 13 times the deadline
            try:
                sock.sendall(bytes([byte]))
            except (BrokenPipeError, ConnectionResetError):
                closed = True
                break
            threading.Event().wait(0.02)
        got = b"" if closed else _read_until_closed(sock)
    assert closed or got.startswith(b"HTTP/1.1 408 ")


@pytest.mark.parametrize("server", [{"head_timeout_s": 30.0}], indirect=True)
def test_an_unfinished_head_over_the_size_limit_is_refused(server: str) -> None:
    # sent in pieces, so no piece holds a complete head: uvicorn's httptools protocol kept all of it
    with _connect(server) as sock:
        try:
            sock.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")
            for _ in range(40):
                sock.sendall(b"X-Big: " + b"a" * 1000 + b"\r\n")
                threading.Event().wait(0.005)
        except (BrokenPipeError, ConnectionResetError):
            pass  # refused while still sending
        got = _read_until_closed(sock)
    assert got.startswith((b"HTTP/1.1 431 ", b"HTTP/1.1 400 ")), got[:80]  # h11 answers its own 400


def test_a_connection_that_sends_nothing_is_closed_silently(server: str) -> None:
    with _connect(server) as sock:
        assert _read_until_closed(sock) == b""


def test_complete_requests_are_answered_however_long_they_take_and_keep_alive_works(server: str) -> None:
    with _connect(server) as sock:
        for _ in range(2):  # the answer takes longer than the head deadline; the second head gets a fresh one
            sock.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
            got = b""
            while not got.endswith(b"ok"):
                chunk = sock.recv(4096)
                assert chunk, f"closed after {got!r}"
                got += chunk
            assert got.startswith(b"HTTP/1.1 200 ")
        # and the idle connection after the answers is closed by the head deadline too (no 408: nothing began)
        assert _read_until_closed(sock) == b""


@pytest.mark.parametrize("server", [{"head_timeout_s": 30.0, "limit": 2}], indirect=True)
def test_refusals_over_the_connection_limit_are_counted_and_logged_once_per_interval(
    server: str, caplog: pytest.LogCaptureFixture
) -> None:
    before = connection_stats.REJECTED.count
    caplog.set_level(logging.WARNING, logger="easnet_search.service.connection_stats")
    with httpx.Client(base_url=f"http://{server}", timeout=WAIT_S) as client:
        assert client.get("/").status_code == 200
        with _connect(server):  # holds a connection: the next one reaches the limit
            codes = [httpx.get(f"http://{server}/", timeout=WAIT_S).status_code for _ in range(3)]
    assert codes == [503, 503, 503]
    assert connection_stats.REJECTED.count == before + 3
    lines = [r.getMessage() for r in caplog.records if "EASNET_MAX_CONNECTIONS" in r.getMessage()]
    assert len(lines) <= 1 and (before > 0 or len(lines) == 1)  # the first refusal of the process is logged
    if lines:
        assert "so far" in lines[0]


def test_the_counter_logs_the_first_event_then_at_most_once_per_interval(caplog: pytest.LogCaptureFixture) -> None:
    now = [100.0]
    counter = RateLimitedCounter("refused", every_s=10.0, clock=lambda: now[0])
    caplog.set_level(logging.WARNING, logger="easnet_search.service.connection_stats")
    logged = [counter.add("a"), counter.add("b")]
    now[0] += 11.0
    logged += [counter.add("c"), counter.add("d")]
    assert logged == [True, False, True, False] and counter.count == 4
    messages = [r.getMessage() for r in caplog.records]
    assert messages == [
        "refused (1 in this server process so far, 1 since the last such line): a",
        "refused (3 in this server process so far, 2 since the last such line): c",
    ]
    assert all(r.levelno == logging.WARNING for r in caplog.records)


# a real easnet serve --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_easnet_serve_closes_a_partial_head_and_reports_its_refusals(tmp_path: Path) -> None:
    """``easnet serve`` installs the protocol with its settings: a partial head is cut off after
    ``EASNET_HEADER_TIMEOUT_S``; over ``EASNET_MAX_CONNECTIONS`` the 503s are counted in ``/readyz`` and the log."""
    from service_fakes import real_table_json

    from easnet_search.latency import LatencyTable

    uploads = tmp_path / "tables"
    LatencyTable.from_json(real_table_json(), name="tiny-cpu-96x192").save(uploads / "tiny-cpu-96x192.json")
    env = {
        "EASNET_DATA_DIR": str(tmp_path / "data"),
        "EASNET_UPLOAD_DIR": str(uploads),
        "EASNET_TABLES_DIR": str(tmp_path / "no-such-dir"),
        "EASNET_BUILD_FRONTS": "false",
        "EASNET_HEADER_TIMEOUT_S": "1",
        "EASNET_MAX_CONNECTIONS": "2",
    }
    server = start_server(tmp_path, env)
    try:
        address = server.base.removeprefix("http://")
        with _connect(address) as sock:
            sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            assert _read_until_closed(sock).startswith(b"HTTP/1.1 408 ")
            with _connect(address) as idle:  # with the partial head's connection, the limit is reached
                assert httpx.get(f"{server.base}/healthz", timeout=WAIT_S).status_code == 503
                idle.close()
        ready = httpx.get(f"{server.base}/readyz", timeout=WAIT_S).json()
        assert ready["rejected_connections"] == 1 and ready["header_timeouts"] >= 1, ready
    finally:
        code = server.stop()
    log = server.log()
    assert code == 0, log
    assert "EASNET_MAX_CONNECTIONS" in log and "1 in this server process so far" in log, log
    assert "EASNET_HEADER_TIMEOUT_S" in log, log
