"""Liveness, readiness while loading / after a failed load, settings and the OpenAPI page."""

from __future__ import annotations

import gc
import threading
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from service_fakes import make_app, wait_ready

from easnet_search.service import Settings


def wait_settled(client: TestClient, timeout: float = 10.0) -> httpx.Response:
    """Poll ``/readyz`` (briefly sleeping between tries) until loading has ended either way; its last answer."""
    deadline = time.monotonic() + timeout
    while True:
        r = client.get("/readyz")
        if r.json()["status"] != "loading":
            return r
        if time.monotonic() > deadline:
            raise AssertionError(f"still loading after {timeout} s: {r.status_code} {r.text}")
        time.sleep(0.01)


def test_healthz_answers_while_loading_and_readyz_waits(tmp_path: Path) -> None:
    gate = threading.Event()
    app, fakes = make_app(tmp_path, gate=gate)
    with TestClient(app) as client:
        assert client.get("/healthz").json() == {"status": "ok"}
        r = client.get("/readyz")
        assert r.status_code == 503 and r.json()["status"] == "loading"
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        assert r.status_code == 503 and "loading" in r.json()["detail"] and r.headers["retry-after"]
        assert client.get("/devices").status_code == 503
        gate.set()
        wait_ready(client)
        body = client.get("/readyz").json()
        assert body["status"] == "ready" and body["tables"] == 3 and body["supernet_sha256"] == "f" * 64
    assert len(fakes.loads) == 1


def test_a_failed_load_is_reported_not_hidden(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, fail_loading=True)
    with TestClient(app) as client:
        r = wait_settled(client)
        assert r.status_code == 503 and r.json()["status"] == "failed" and "unreadable" in r.json()["detail"]
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        assert r.status_code == 503 and "failed to load" in r.json()["detail"]
        assert client.get("/healthz").status_code == 200


def test_no_tables_is_not_ready(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, tables=[])
    with TestClient(app) as client:
        r = wait_settled(client)
        assert r.status_code == 503 and r.json()["status"] == "no-tables"
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        assert r.status_code == 404 and "none" in r.json()["detail"]


def test_docs_and_openapi(client: TestClient) -> None:
    assert client.get("/docs").status_code == 200
    schema = client.get("/openapi.json").json()
    assert set(schema["paths"]) == {
        "/subnet", "/subnet/{subnet_id}", "/subnet/{subnet_id}/weights", "/subnet/{subnet_id}/onnx",
        "/subnet/{subnet_id}/openvino.xml", "/subnet/{subnet_id}/openvino.bin",
        "/devices", "/devices/{name}/latency-table", "/devices/{name}/calibrate", "/healthz", "/readyz",
    }  # fmt: skip
    for path in schema["paths"].values():
        for op in path.values():
            assert op.get("description") or op.get("summary")


def test_settings_come_from_easnet_variables(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("EASNET_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("EASNET_API_TOKEN", "abc")
    monkeypatch.setenv("EASNET_EXTRA_TABLES_DIRS", f"{tmp_path / 'a'}:{tmp_path / 'b'}")
    monkeypatch.setenv("EASNET_CACHE_MAX_BYTES", "12345")
    s = Settings()
    assert s.token() == "abc" and "abc" not in repr(s)
    assert s.extra_tables_dirs == [tmp_path / "a", tmp_path / "b"]
    assert s.resolved_cache_dir == tmp_path / "cache" and s.resolved_upload_dir == tmp_path / "latency_tables"
    assert s.cache_max_bytes == 12345
    monkeypatch.setenv("EASNET_WORKER_THREADS", "0")
    with pytest.raises(ValidationError, match="worker_threads"):
        Settings()


def test_the_limits_on_builds_and_connections_are_settings_with_clear_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EASNET_BUILD_MEMORY_MB", "2048")
    monkeypatch.setenv("EASNET_KEEP_ALIVE_S", "3")
    assert Settings().build_memory_mb == 2048 and Settings().keep_alive_s == 3
    monkeypatch.setenv("EASNET_BUILD_MEMORY_MB", "0")  # no ceiling
    assert Settings().build_memory_mb == 0
    monkeypatch.setenv("EASNET_BUILD_MEMORY_MB", "100")
    with pytest.raises(ValidationError, match="(?s)build_memory_mb.*at least 1024 MiB"):
        Settings()
    monkeypatch.delenv("EASNET_BUILD_MEMORY_MB")
    monkeypatch.setenv("EASNET_KEEP_ALIVE_S", "0")
    with pytest.raises(ValidationError, match="keep_alive_s"):
        Settings()


def test_the_service_refuses_a_predictor_of_another_supernet(tmp_path) -> None:
    """EASNET_SUPERNET_WEIGHTS without its own EASNET_ACCURACY_PREDICTOR would rank another supernet's
    sub-networks with the shipped predictor: loading stops first, saying how to make the right one."""
    import pytest

    from easnet_search.search.predictor import PredictorMismatch
    from easnet_search.service.services import load_services

    other = tmp_path / "other.safetensors"
    other.write_bytes(b"not the shipped supernet")
    settings = Settings(data_dir=tmp_path / "data", supernet_weights=other, build_fronts=False, build_processes=0)
    with pytest.raises(PredictorMismatch, match="EASNET_ACCURACY_PREDICTOR"):
        load_services(settings)


def test_the_loaded_heap_is_kept_out_of_garbage_collection(tmp_path: Path) -> None:
    # a full collection of a real server's ~200k loaded objects stalled every request in flight for ~90 ms
    app, _ = make_app(tmp_path)
    assert gc.get_freeze_count() == 0
    with TestClient(app) as client:
        wait_ready(client)
        assert gc.get_freeze_count() > 0
    assert gc.get_freeze_count() == 0  # unfrozen with the app: what it held can be collected
