"""The audit of what protects ``easnet serve`` from hostile clients, all through uvicorn's public settings
(``server_limits.uvicorn_options``): idle keep-alive connections close, an unfinished head is bounded in size, the
connection limit answers 503 and its refusals are counted (``/readyz``) and logged once per interval. The one
protection uvicorn lacks, a deadline on a request head still arriving, is the reverse proxy's (service/README.md)."""

from __future__ import annotations

import ast
import logging
import re
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from serve_process import free_port, start_server
from service_fakes import make_app

from easnet_search.service import Settings
from easnet_search.service.server_limits import RateLimitedCounter, uvicorn_options

ROOT = Path(__file__).resolve().parents[2]
#: generous bounds on waiting for the server: the tests assert what happens, not how soon
WAIT_S = 20.0


def _read_until_closed(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection (``socket.timeout`` if it never does)."""
    sock.settimeout(WAIT_S)
    got = b""
    while chunk := sock.recv(4096):
        got += chunk
    return got


@pytest.fixture
def server(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """The service on fakes under uvicorn in a thread, with ``easnet serve``'s options for the settings given as
    an indirect parameter; its address."""
    overrides: dict[str, Any] = {"keep_alive_s": 1, **getattr(request, "param", {})}
    app, _ = make_app(tmp_path, **overrides)
    port = free_port()
    options = uvicorn_options(Settings(data_dir=tmp_path / "data", **overrides))
    uv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", **options))
    thread = threading.Thread(target=uv.run, daemon=True)
    thread.start()
    address = f"127.0.0.1:{port}"
    for _ in range(int(WAIT_S / 0.05)):
        try:
            if uv.started and httpx.get(f"http://{address}/readyz", timeout=WAIT_S).status_code == 200:
                break
        except httpx.TransportError:
            pass
        threading.Event().wait(0.05)
    else:
        raise AssertionError("the server did not become ready")
    try:
        yield address
    finally:
        uv.should_exit = True
        thread.join(WAIT_S)


def _connect(address: str) -> socket.socket:
    host, port = address.split(":")
    return socket.create_connection((host, int(port)), timeout=WAIT_S)


def test_an_idle_keep_alive_connection_is_closed(server: str) -> None:
    with _connect(server) as sock:
        sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        got = b""
        while not got.endswith(b'{"status":"ok"}'):
            chunk = sock.recv(4096)
            assert chunk, f"closed after {got!r}"
            got += chunk
        assert got.startswith(b"HTTP/1.1 200 ")
        assert _read_until_closed(sock) == b""  # EASNET_KEEP_ALIVE_S after the answer, nothing more sent


@pytest.mark.parametrize("server", [{"max_header_bytes": 4096}], indirect=True)
def test_an_unfinished_head_over_the_size_limit_is_refused(server: str) -> None:
    with _connect(server) as sock:  # sent in pieces, so that no piece holds a complete head
        try:
            sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            for _ in range(40):
                sock.sendall(b"X-Big: " + b"a" * 1000 + b"\r\n")
                threading.Event().wait(0.005)
        except (BrokenPipeError, ConnectionResetError):
            pass  # refused while still sending
        got = _read_until_closed(sock)
    assert got.startswith(b"HTTP/1.1 400 "), got[:80]  # h11's answer to a head over its incomplete-event size


@pytest.mark.parametrize("server", [{"max_header_bytes": 4096}], indirect=True)
def test_a_complete_head_over_the_size_limit_is_431_naming_the_setting(server: str) -> None:
    r = httpx.get(f"http://{server}/healthz", headers={"X-Big": "a" * 5000}, timeout=WAIT_S)
    assert r.status_code == 431 and "EASNET_MAX_HEADER_BYTES" in r.json()["detail"]


@pytest.mark.parametrize("server", [{"max_connections": 2}], indirect=True)
def test_refusals_over_the_connection_limit_are_counted_and_logged_once_per_interval(
    server: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING)
    with _connect(server):  # holds a connection: the next one reaches the limit
        codes = [httpx.get(f"http://{server}/healthz", timeout=WAIT_S).status_code for _ in range(3)]
    assert codes == [503, 503, 503]
    assert httpx.get(f"http://{server}/readyz", timeout=WAIT_S).json()["rejected_connections"] == 3
    lines = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert [line for line in lines if "EASNET_MAX_CONNECTIONS" in line] == [
        "refused a request over the connection limit with 503 (EASNET_MAX_CONNECTIONS) "
        "(1 in this server process so far, 1 since the last such line)"
    ]
    assert "Exceeded concurrency limit." not in lines  # uvicorn's line per refusal is replaced by the counted one


def test_the_counter_logs_the_first_event_then_at_most_once_per_interval(caplog: pytest.LogCaptureFixture) -> None:
    now = [100.0]
    counter = RateLimitedCounter("refused", every_s=10.0, clock=lambda: now[0])
    caplog.set_level(logging.WARNING, logger="easnet_search.service.server_limits")
    logged = [counter.add("a"), counter.add("b")]
    now[0] += 11.0
    logged += [counter.add("c"), counter.add("d")]
    assert logged == [True, False, True, False] and counter.count == 4
    assert [r.getMessage() for r in caplog.records] == [
        "refused (1 in this server process so far, 1 since the last such line): a",
        "refused (3 in this server process so far, 2 since the last such line): c",
    ]


def test_the_service_uses_no_server_internals_and_the_pin_is_a_range() -> None:
    for path in (ROOT / "easnet_search").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not [n for n in names if n.startswith(("uvicorn.protocols", "uvicorn.server"))], path
    pin = re.search(r'"uvicorn>=0\.(\d+)[^,"]*,<([\d.]+)"', (ROOT / "pyproject.toml").read_text())
    assert pin is not None, "uvicorn is required as a range: >=0.A,<B"
    low, high = int(pin.group(1)), [int(x) for x in pin.group(2).split(".")]
    assert high[0] >= 1 or high[1] - low >= 2, pin.group(0)  # at least two minor releases


def test_the_head_deadline_left_to_the_proxy_is_documented() -> None:
    readme = (ROOT / "service" / "README.md").read_text()
    for directive in ("client_header_timeout", "client_body_timeout", "large_client_header_buffers", "limit_conn"):
        assert directive in readme, directive


# a real easnet serve --------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_easnet_serve_applies_its_limits_and_reports_its_refusals(tmp_path: Path) -> None:
    """``easnet serve`` passes its settings to uvicorn: over ``EASNET_MAX_CONNECTIONS`` the 503s are counted in
    ``/readyz`` and the log; an idle connection closes after ``EASNET_KEEP_ALIVE_S``; a Ctrl-C with a build in flight
    stops it cleanly (no traceback, no leaked semaphore)."""
    from service_fakes import real_table_json

    from easnet_search.latency import LatencyTable

    uploads = tmp_path / "tables"
    LatencyTable.from_json(real_table_json(), name="tiny-cpu-96x192").save(uploads / "tiny-cpu-96x192.json")
    env = {
        "EASNET_DATA_DIR": str(tmp_path / "data"),
        "EASNET_UPLOAD_DIR": str(uploads),
        "EASNET_TABLES_DIR": str(tmp_path / "no-such-dir"),
        "EASNET_BUILD_FRONTS": "false",
        "EASNET_KEEP_ALIVE_S": "1",
        "EASNET_MAX_CONNECTIONS": "2",
    }
    server = start_server(tmp_path, env)
    try:
        address = server.base.removeprefix("http://")
        with _connect(address) as sock:
            sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            assert _read_until_closed(sock).startswith(b"HTTP/1.1 200 ")  # then closed, idle
        with _connect(address), _connect(address):  # two held connections: the limit is reached
            assert httpx.get(f"{server.base}/healthz", timeout=WAIT_S).status_code == 503
        ready = httpx.get(f"{server.base}/readyz", timeout=WAIT_S).json()
        assert ready["rejected_connections"] == 1, ready
        body = {"device": "tiny-cpu-96x192", "latency_ms": 10_000}
        assert httpx.post(f"{server.base}/subnet", json=body, timeout=WAIT_S).json()["files"] == "building"
    finally:
        code = server.stop()
    log = server.log()
    assert code == 0, log
    assert "EASNET_MAX_CONNECTIONS" in log and "1 in this server process so far" in log, log
    assert "leaked semaphore" not in log and "Traceback" not in log and "KeyboardInterrupt" not in log, log
