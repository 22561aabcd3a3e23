"""HTTP details clients and proxies rely on: HEAD, ranges, weak ETags, public URLs, trusted hosts, timeouts, logs."""

from __future__ import annotations

import asyncio
import hashlib
import importlib
import json
import logging
from pathlib import Path

import pytest
from conftest import TOKEN
from fastapi.testclient import TestClient
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from service_fakes import FakeBuild, FakeSearch, make_app, wait_ready

from easnet_search.cli.serve import log_config
from easnet_search.service.middleware import BodyLimitMiddleware, RequestIdFilter

BODY = {"device": "cpu-fake", "latency_ms": 100}


def _client(tmp_path: Path, **settings: object) -> TestClient:
    app, _ = make_app(tmp_path, api_token=TOKEN, **settings)
    return TestClient(app, raise_server_exceptions=False)


@pytest.mark.parametrize("path", ["/healthz", "/readyz", "/devices", "/openapi.json"])
def test_head_answers_every_get_route_without_a_body(tmp_path: Path, path: str) -> None:
    with _client(tmp_path) as client:
        wait_ready(client)
        get, head = client.get(path), client.head(path)
        assert head.status_code == get.status_code == 200 and head.content == b""
        assert head.headers["content-length"] == get.headers["content-length"]


def test_head_on_a_download_gives_its_headers(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        head = client.head(out["weights_url"])
        full = client.get(out["weights_url"])
        assert head.status_code == 200 and head.content == b""
        assert head.headers["etag"] == full.headers["etag"] and head.headers["content-length"] == str(len(full.content))


def test_only_bytes_fixed_by_the_id_are_cached_as_immutable(tmp_path: Path) -> None:
    """Safetensors bytes are deterministic; an ONNX export may differ when rebuilt, so it is revalidated."""
    with _client(tmp_path) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        assert "immutable" in client.get(out["weights_url"]).headers["cache-control"]
        onnx = client.get(out["onnx_url"])
        assert "immutable" not in onnx.headers["cache-control"] and "no-cache" in onnx.headers["cache-control"]
        assert client.get(out["onnx_url"], headers={"If-None-Match": onnx.headers["etag"]}).status_code == 304


def test_byte_ranges_resume_a_download(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        url = out["onnx_url"]
        full = client.get(url)
        data, size = full.content, len(full.content)
        assert full.headers["accept-ranges"] == "bytes"
        for header, part in (("bytes=0-9", data[:10]), ("bytes=10-", data[10:]), ("bytes=-7", data[-7:])):
            r = client.get(url, headers={"Range": header})
            assert r.status_code == 206 and r.content == part, header
            start = size - len(part) if header.startswith("bytes=-") else int(header[6:].split("-")[0])
            assert r.headers["content-range"] == f"bytes {start}-{start + len(part) - 1}/{size}"
            assert r.headers["content-length"] == str(len(part))
        assert (
            hashlib.sha256(data[:10] + client.get(url, headers={"Range": "bytes=10-"}).content).hexdigest()
            == (out["sha256"]["onnx"])
        )
        past = client.get(url, headers={"Range": f"bytes={size}-"})
        assert past.status_code == 416 and past.headers["content-range"] == f"bytes */{size}"
        several = client.get(url, headers={"Range": "bytes=0-1,4-5"})  # Starlette: multipart/byteranges
        assert several.status_code == 206 and several.headers["content-type"].startswith("multipart/byteranges")
        assert data[:2] in several.content and data[4:6] in several.content
        for bad in ("items=0-1", "bytes=abc", "bytes=\xb2-\xb3", "bytes=-\u00b9"):
            # superscript digits pass str.isdigit() but not int(): they once made a 500
            r = client.get(url, headers={"Range": bad.encode("latin-1")})
            assert r.status_code in (200, 400) and (r.status_code == 400 or r.content == data), bad
        stale = client.get(url, headers={"Range": "bytes=0-9", "If-Range": '"not-this-file"'})
        assert stale.status_code == 200 and stale.content == data
        fresh = client.get(url, headers={"Range": "bytes=0-9", "If-Range": full.headers["etag"]})
        assert fresh.status_code == 206


@pytest.mark.parametrize("tag", ["W/{etag}", "*", '"x", {etag}'])
def test_if_none_match_takes_weak_tags_and_star(tmp_path: Path, tag: str) -> None:
    with _client(tmp_path) as client:
        wait_ready(client)
        url = client.post("/subnet", json=BODY).json()["weights_url"]
        etag = client.get(url).headers["etag"]
        r = client.get(url, headers={"If-None-Match": tag.format(etag=etag)})
        assert r.status_code == 304 and r.headers["etag"] == etag


def test_links_use_the_public_url_not_the_host_header(tmp_path: Path) -> None:
    with _client(tmp_path, public_url="https://easnet.example.org/api") as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY, headers={"Host": "evil.example"}).json()
        for kind in ("weights", "onnx"):
            assert out[f"{kind}_url"] == f"https://easnet.example.org/api/subnet/{out['subnet_id']}/{kind}"


def test_without_a_public_url_links_are_relative_whatever_the_host_header(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY, headers={"Host": "evil.example"}).json()
        for kind in ("weights", "onnx"):
            assert out[f"{kind}_url"] == f"/subnet/{out['subnet_id']}/{kind}"
            assert client.get(out[f"{kind}_url"]).status_code == 200


def test_a_bad_public_url_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="public_url"):
        make_app(tmp_path, public_url="javascript:alert(1)")


def test_only_trusted_hosts_are_answered(tmp_path: Path) -> None:
    with _client(tmp_path, trusted_hosts="easnet.example.org,testserver") as client:
        wait_ready(client)
        assert client.get("/healthz", headers={"Host": "evil.example"}).status_code == 400
        assert client.get("/healthz", headers={"Host": "easnet.example.org"}).status_code == 200


@pytest.mark.parametrize("value", ["easnet.example.org:8000,testserver", "easnet.example.org , testserver:80"])
def test_a_trusted_host_with_a_port_means_the_host(tmp_path: Path, value: str) -> None:
    """The Host header is matched without its port: a configured port used to refuse every request."""
    with _client(tmp_path, trusted_hosts=value) as client:
        wait_ready(client)
        assert client.get("/healthz", headers={"Host": "easnet.example.org:8000"}).status_code == 200
        assert client.get("/healthz", headers={"Host": "evil.example:8000"}).status_code == 400


def test_the_default_trusted_hosts_follow_the_bind_address() -> None:
    from easnet_search.service.settings import derived_trusted_hosts

    assert set(derived_trusted_hosts("127.0.0.1")) == {"127.0.0.1", "localhost", "::1"}
    assert "127.0.0.2" in derived_trusted_hosts("127.0.0.2") and "*" not in derived_trusted_hosts("localhost")
    assert derived_trusted_hosts("0.0.0.0") == ["*"] and derived_trusted_hosts("10.1.2.3") == ["*"]


def test_headers_over_the_limit_are_431_naming_the_setting(tmp_path: Path) -> None:
    with _client(tmp_path, max_header_bytes=4096) as client:
        wait_ready(client)
        assert client.get("/healthz", headers={"X-Pad": "x" * 3000}).status_code == 200
        r = client.get("/healthz", headers={"X-Pad": "x" * 5000})
        assert r.status_code == 431 and "EASNET_MAX_HEADER_BYTES" in r.json()["detail"]
        r = client.get("/subnet/" + "a" * 5000)  # the request line counts too
        assert r.status_code == 431


def test_a_body_that_does_not_arrive_in_time_is_408() -> None:
    reached: list[bool] = []

    async def app(scope, receive, send):  # type: ignore[no-untyped-def]
        reached.append(True)

    async def slow_receive():  # type: ignore[no-untyped-def]
        await asyncio.sleep(10)

    sent: list[dict] = []

    async def send(message):  # type: ignore[no-untyped-def]
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": "/subnet", "headers": []}
    asyncio.run(BodyLimitMiddleware(app, 1000, timeout_s=0.05)(scope, slow_receive, send))
    assert sent[0]["status"] == 408 and b"did not arrive" in sent[1]["body"] and not reached


def test_every_request_gets_a_structured_access_line(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.INFO, logger="easnet_search"), _client(tmp_path) as client:
        wait_ready(client)
        client.post("/subnet", json=BODY)
        client.get("/subnet/nope")
    lines = [json.loads(r.getMessage()) for r in caplog.records if r.name == "easnet_search.access"]
    post = next(line for line in lines if line["method"] == "POST")
    assert post["path"] == "/subnet" and post["status"] == 200 and post["ms"] >= 0 and post["bytes"] > 0
    assert any(line["path"] == "/subnet/nope" and line["status"] == 404 for line in lines)
    assert any(r.name == "easnet_search.service.cache" and " in " in r.getMessage() for r in caplog.records)


class _Records(logging.Handler):
    """The records of the ``easnet_search`` loggers, through the request-id filter ``easnet serve`` installs."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.addFilter(RequestIdFilter())
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@pytest.fixture
def records():
    handler, logger = _Records(), logging.getLogger("easnet_search")
    old = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.DEBUG)
    try:
        yield handler.records
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old)


def test_every_answer_and_log_line_of_a_request_carries_its_id(tmp_path: Path, records) -> None:
    with _client(tmp_path) as client:
        wait_ready(client)
        mine = client.post("/subnet", json=BODY, headers={"X-Request-ID": "trace-42.a_b"})
        assert mine.headers["x-request-id"] == "trace-42.a_b"
        for hostile in ("a b", "x" * 65, "\u00e9t\u00e9"):
            r = client.get("/healthz", headers={"X-Request-ID": hostile.encode("utf-8")})
            assert r.headers["x-request-id"] != hostile and len(r.headers["x-request-id"]) == 16
        other = client.get("/devices").headers["x-request-id"]
    assert other != "trace-42.a_b"
    # the build ran in the thread pool for this request: its lines carry the id too
    build_lines = [r for r in records if r.name == "easnet_search.service.cache"]
    assert {r.getMessage().split()[0] for r in build_lines} >= {"building", "built"}
    assert all(r.request_id == "trace-42.a_b" for r in build_lines)
    access = [json.loads(r.getMessage()) for r in records if r.name == "easnet_search.access"]
    assert any(a["request_id"] == "trace-42.a_b" and a["path"] == "/subnet" for a in access)


def test_probes_are_logged_at_debug_and_other_requests_at_info(tmp_path: Path, records) -> None:
    with _client(tmp_path) as client:
        wait_ready(client)
        client.get("/readyz")
        client.get("/devices")
    levels = {json.loads(r.getMessage())["path"]: r.levelno for r in records if r.name == "easnet_search.access"}
    assert levels["/readyz"] == logging.DEBUG and levels["/devices"] == logging.INFO


def test_a_500_names_its_request_id_and_the_traceback_is_logged_under_it(tmp_path: Path, records) -> None:
    class BrokenSearch(FakeSearch):
        def __call__(self, table, budget_ms):  # type: ignore[no-untyped-def]
            raise RuntimeError("a bug")

    app, _ = make_app(tmp_path, api_token=TOKEN, search=BrokenSearch())
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        r = client.post("/subnet", json={**BODY, "latency_ms": 123.4}, headers={"X-Request-ID": "bug-1"})
    assert r.status_code == 500 and r.json()["request_id"] == "bug-1" and "a bug" not in r.text
    errors = [rec for rec in records if rec.levelno == logging.ERROR and rec.exc_info]
    assert errors and errors[0].request_id == "bug-1"


def test_a_failed_build_has_its_log_line(tmp_path: Path, records) -> None:
    app, _ = make_app(tmp_path, api_token=TOKEN, build=FakeBuild(fail=True))
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        client.post("/subnet", json=BODY)
    assert any(r.getMessage().startswith("build of ") and "failed after" in r.getMessage() for r in records)


def test_serve_routes_the_service_logs_to_stderr() -> None:
    config = log_config("INFO")
    handler = config["handlers"][config["loggers"]["easnet_search"]["handlers"][0]]
    assert "request_id" in handler["filters"] and "%(request_id)s" in config["formatters"]["easnet"]["fmt"]
    # the filter is importable from the dotted path logging's dictConfig resolves (not applied here: it would
    # reconfigure logging for every later test)
    module, _, name = config["filters"]["request_id"]["()"].rpartition(".")
    assert issubclass(getattr(importlib.import_module(module), name), logging.Filter)
    assert config["loggers"]["easnet_search"]["level"] == "INFO"
    assert config["handlers"][config["loggers"]["easnet_search"]["handlers"][0]]["stream"] == "ext://sys.stderr"


#: printable Latin-1 (what an HTTP header can carry), and byte ranges with odd numbers and units
_HEADER_TEXT = st.text(st.characters(min_codepoint=32, max_codepoint=255, exclude_characters="\x7f"), max_size=30)
_RANGE_TEXT = st.one_of(
    _HEADER_TEXT,
    st.builds(
        lambda a, b, unit: f"{unit}={a}-{b}",
        st.one_of(st.integers(-5, 10**6).map(str), _HEADER_TEXT.map(lambda t: t[:4])),
        st.one_of(st.integers(-5, 10**6).map(str), _HEADER_TEXT.map(lambda t: t[:4])),
        st.sampled_from(["bytes", "Bytes", "items", ""]),
    ),
)


def test_any_range_header_gets_the_file_a_valid_range_400_or_416(tmp_path: Path) -> None:
    """Never a 500 for any Range header: the whole file, a 206 whose bytes are those its Content-Range names, a 400
    for a malformed one or a 416 (Starlette's FileResponse parses it)."""
    with _client(tmp_path) as client:
        wait_ready(client)
        url = client.post("/subnet", json=BODY).json()["onnx_url"]
        data = client.get(url).content

        @given(header=_RANGE_TEXT)
        @hsettings(max_examples=150, deadline=None, database=None)
        def check(header: str) -> None:
            r = client.get(url, headers={"Range": header.strip().encode("latin-1")})
            assert r.status_code in (200, 206, 400, 416), (header, r.status_code)
            if r.status_code == 200:
                assert r.content == data
            elif r.status_code == 206 and not r.headers["content-type"].startswith("multipart/"):
                first, last = map(int, r.headers["content-range"].split()[1].split("/")[0].split("-"))
                assert r.content == data[first : last + 1]

        check()
