"""Faults injected into the service: no 5xx for valid requests afterwards, nothing served that differs from its
advertised sha256, and the cache repaired. A real ``easnet serve`` where it matters (kill -9, files, tables)."""

from __future__ import annotations

import errno
import hashlib
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from conftest import TOKEN
from fastapi.testclient import TestClient
from serve_process import TABLE, ServeProcess, slower_table_json, start_server
from service_fakes import FakeBuild, leftovers, make_app, real_table_json, wait_ready

from easnet_search.latency import LatencyTable
from easnet_search.service import cache_records as records_module
from easnet_search.service.builder import ONNX_FILE, WEIGHTS_FILE


def _check_downloads(http: httpx.Client | TestClient, out: dict) -> None:
    """Both downloads answer 200 with exactly the advertised bytes."""
    for kind in ("weights", "onnx"):
        r = http.get(out[f"{kind}_url"])
        assert r.status_code == 200, r.text
        assert hashlib.sha256(r.content).hexdigest() == out["sha256"][kind]


# in process: a full disk ----------------------------------------------------------------------------------------
class FullDiskBuild(FakeBuild):
    """Writes half the weights, then the disk is full (once)."""

    def __init__(self) -> None:
        super().__init__()
        self.full = True

    def __call__(self, arch, resolution, folder, **options):  # type: ignore[no-untyped-def]
        if self.full:
            self.full = False
            (folder / WEIGHTS_FILE).write_bytes(b"half")
            raise OSError(errno.ENOSPC, "No space left on device")
        super().__call__(arch, resolution, folder, **options)


def test_a_full_disk_during_a_build_fails_the_files_and_nothing_is_kept(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, build=FullDiskBuild())
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        # the answer stands; its files failed, saying why, and their downloads say so with Retry-After
        assert r.status_code == 200 and r.json()["files"] == "failed" and "No space left" in r.json()["files_error"]
        download = client.get(r.json()["weights_url"])
        assert download.status_code == 503 and download.headers["retry-after"]
        assert "No space left" in download.json()["detail"]
        assert client.get(f"/subnet/{r.json()['subnet_id']}").json()["files"] == "failed"
        assert leftovers(tmp_path / "data") == [] and not [p for p in (tmp_path / "data" / "cache").glob("[0-9a-f]*")]
        again = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        assert again.status_code == 200
        _check_downloads(client, again.json())


@pytest.mark.parametrize("where", [".pending", "records"])
def test_a_full_disk_when_the_answer_is_stored(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, where: str) -> None:
    """The answer cannot be kept: 503 with Retry-After; its files' record cannot be: the files failed."""
    app, _ = make_app(tmp_path)
    real = records_module.atomic_write_bytes

    def full_there(path, data, durable=True):  # type: ignore[no-untyped-def]
        if where in str(path):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, data, durable)

    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        monkeypatch.setattr(records_module, "atomic_write_bytes", full_there)
        r = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        if where == ".pending":
            assert r.status_code == 503 and r.headers["retry-after"]
        else:
            assert r.status_code == 200 and r.json()["files"] == "failed" and "cannot be written" in r.text
        monkeypatch.setattr(records_module, "atomic_write_bytes", real)
        out = client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100})
        assert out.status_code == 200
        _check_downloads(client, out.json())


# a real server ---------------------------------------------------------------------------------------------------
def _env(root: Path, fronts: Path) -> dict[str, str]:
    """The settings of a real server with its state under ``root``, one small table, and its stored fronts."""
    uploads = root / "tables"
    LatencyTable.from_json(real_table_json(), name=TABLE).save(uploads / f"{TABLE}.json")
    return {
        "EASNET_DATA_DIR": str(root / "data"),
        "EASNET_UPLOAD_DIR": str(uploads),
        "EASNET_TABLES_DIR": str(root / "no-such-dir"),
        "EASNET_FRONTS_DIR": str(fronts),  # answered by lookup: no front is built beside the builds under test
        "EASNET_RECALIBRATE": "2",  # a build of a few seconds: long enough to be interrupted
        "EASNET_BUILD_THREADS": "1",
        "EASNET_API_TOKEN": TOKEN,
        "EASNET_ANSWER_WAIT_S": "600",  # these tests are about the files: answers wait for them
    }


@pytest.fixture
def env(tmp_path: Path, real_fronts: Path) -> dict[str, str]:
    return _env(tmp_path, real_fronts)


@pytest.fixture(scope="module")
def shared_server(tmp_path_factory: pytest.TempPathFactory, real_fronts: Path) -> Iterator[tuple[ServeProcess, Path]]:
    """One real server (and its state folder) for the fault tests that leave it serving: each starts from what the
    others left (entries built, the table's profile replaced), as a long-running server does."""
    root = tmp_path_factory.mktemp("faults-server")
    server = start_server(root, _env(root, real_fronts))
    try:
        yield server, root
    finally:
        assert server.stop() == 0, server.log()


def _budget(http: httpx.Client, factor: float = 1.02) -> float:
    device = next(d for d in http.get("/devices").json()["devices"] if d["name"] == TABLE)
    return device["latency_ms"]["min"] * factor


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_kill_9_during_a_build_then_restart(tmp_path: Path, env: dict[str, str]) -> None:
    server = start_server(tmp_path, env)
    cache = tmp_path / "data" / "cache"
    with httpx.Client(base_url=server.base, timeout=300) as http:
        budget = _budget(http)
        threading.Thread(target=lambda: _swallow(http, budget), daemon=True).start()
        deadline = time.monotonic() + 120
        while not list(cache.glob(".staging-*")):
            assert time.monotonic() < deadline, server.log()
            time.sleep(0.02)
    server.kill_hard()  # mid-build: a staging folder is on disk
    server = start_server(tmp_path, env, "server2.log")
    try:
        assert leftovers(cache) == []
        with httpx.Client(base_url=server.base, timeout=300) as http:
            r = http.post("/subnet", json={"device": TABLE, "latency_ms": _budget(http)})
            assert r.status_code == 200, r.text
            _check_downloads(http, r.json())
    finally:
        assert server.stop() == 0, server.log()


def _swallow(http: httpx.Client, budget: float) -> None:
    try:
        http.post("/subnet", json={"device": TABLE, "latency_ms": budget})
    except httpx.HTTPError:
        pass  # the server is killed under it


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_damaged_cache_files_on_a_real_server_are_never_served_and_are_repaired(
    shared_server: tuple[ServeProcess, Path],
) -> None:
    server, root = shared_server
    with httpx.Client(base_url=server.base, timeout=300) as http:
        body = {"device": TABLE, "latency_ms": _budget(http)}
        first = http.post("/subnet", json=body)
        assert first.status_code == 200, first.text
        out = first.json()
        folder = root / "data" / "cache" / out["subnet_id"].split("-")[0]
        weights = folder / WEIGHTS_FILE
        weights.write_bytes(weights.read_bytes()[:1000])  # truncated
        for kind in ("weights", "onnx"):  # the truncated entry is moved aside at the first read: both 404
            assert http.get(out[f"{kind}_url"]).status_code == 404
        again = http.post("/subnet", json=body)
        assert again.status_code == 200
        _check_downloads(http, again.json())
        (folder / ONNX_FILE).unlink()  # deleted behind the server's back
        third = http.post("/subnet", json=body)
        assert third.status_code == 200
        _check_downloads(http, third.json())


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_table_replaced_while_requests_run(shared_server: tuple[ServeProcess, Path]) -> None:
    server, root = shared_server
    path = root / "tables" / f"{TABLE}.json"
    versions = [real_table_json(), slower_table_json(1.05)]  # a second, 5 % slower profile of the same device
    statuses: list[int] = []
    with httpx.Client(base_url=server.base, timeout=300) as http:
        budget = _budget(http, 1.1)  # both versions meet it (the second is 5 % slower); a short search
        stop = threading.Event()

        def ask() -> None:
            i = 0
            while not stop.is_set():
                i += 1
                r = http.post("/subnet", json={"device": TABLE, "latency_ms": budget + i * 1e-3})
                statuses.append(r.status_code)

        worker = threading.Thread(target=ask)
        worker.start()
        for k in range(20):
            LatencyTable.from_json(versions[k % 2], name=TABLE).save(path)  # atomic replace
            time.sleep(0.1)
        stop.set()
        worker.join(120)
        assert statuses and all(s == 200 for s in statuses), statuses
        r = http.post("/subnet", json={"device": TABLE, "latency_ms": budget})
        assert r.status_code == 200
        _check_downloads(http, r.json())
