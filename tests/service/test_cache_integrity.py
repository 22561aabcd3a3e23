"""Cached files are verified before they are served: a damaged entry is never sent, and the next POST rebuilds it."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import TOKEN
from fastapi.testclient import TestClient
from service_fakes import leftovers, make_app, wait_ready

from easnet_search.service.builder import ONNX_FILE, WEIGHTS_FILE

BODY = {"device": "cpu-fake", "latency_ms": 100}


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _flip(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _flip_keeping_mtime(path: Path) -> None:
    """A bit flipped and the file's times put back: only its ctime tells."""
    st = path.stat()
    _flip(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


def _forge_sha(path: Path) -> None:
    """``entry.json`` claims another SHA-256 for the weights, in the same valid format."""
    doc = json.loads(path.read_text())
    doc["files"][WEIGHTS_FILE]["sha256"] = "0" * 64
    path.write_text(json.dumps(doc))


DAMAGE: dict[str, tuple[str, Callable[[Path], None]]] = {
    "truncated weights": (WEIGHTS_FILE, _truncate),
    "flipped onnx byte": (ONNX_FILE, _flip),
    "flipped weights byte, mtime put back": (WEIGHTS_FILE, _flip_keeping_mtime),
    "forged sha256 in entry.json": ("entry.json", _forge_sha),
    "deleted onnx": (ONNX_FILE, Path.unlink),
    "truncated entry.json": ("entry.json", _truncate),
    "garbage entry.json": ("entry.json", lambda p: p.write_bytes(b"\xff{not json")),
    "entry.json of another key": ("entry.json", lambda p: p.write_text(p.read_text().replace('"key": "', '"key": "0'))),
}


def _entry_dir(data: Path, out: dict) -> Path:
    return data / "cache" / out["subnet_id"].split("-")[0]


def _check_ready(client: TestClient, out: dict) -> None:
    for kind in ("weights", "onnx"):
        r = client.get(out[f"{kind}_url"])
        assert r.status_code == 200 and hashlib.sha256(r.content).hexdigest() == out["sha256"][kind]
        assert int(r.headers["content-length"]) == len(r.content) and r.headers["etag"] == f'"{out["sha256"][kind]}"'


def _downloads_are_404(client: TestClient, out: dict) -> None:
    """A damaged entry is moved aside at the first read: both files answer 404 (never other bytes under the
    advertised sha), until the next POST builds them again."""
    for kind in ("weights", "onnx"):
        r = client.get(out[f"{kind}_url"])
        assert r.status_code == 404, (r.status_code, r.text[:200])


@pytest.mark.parametrize("damage", list(DAMAGE))
@pytest.mark.parametrize("restart", [False, True], ids=["same-process", "after-restart"])
def test_a_damaged_entry_is_never_served_and_is_rebuilt(tmp_path: Path, damage: str, restart: bool) -> None:
    name, hurt = DAMAGE[damage]
    app, fakes = make_app(tmp_path, api_token=TOKEN)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        hurt(_entry_dir(tmp_path / "data", out) / name)
        if not restart:
            _downloads_are_404(client, out)
            again = client.post("/subnet", json=BODY)
            assert again.status_code == 200, again.text
            _check_ready(client, again.json())
            assert len(fakes.build.counter) == 2  # rebuilt once
            assert all(client.get(again.json()[f"{k}_url"]).status_code == 200 for k in ("weights", "onnx"))
    if restart:
        app, fakes = make_app(tmp_path, api_token=TOKEN)
        with TestClient(app, raise_server_exceptions=False) as client:
            wait_ready(client)
            _downloads_are_404(client, out)
            again = client.post("/subnet", json=BODY)
            assert again.status_code == 200, again.text
            assert len(fakes.build.counter) == 1
            for kind in ("weights", "onnx"):
                r = client.get(again.json()[f"{kind}_url"])
                assert r.status_code == 200 and hashlib.sha256(r.content).hexdigest() == again.json()["sha256"][kind]
    assert leftovers(tmp_path / "data") == []


def test_an_intact_entry_is_hashed_once_unless_it_changes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from easnet_search.service import cache as cache_module

    calls: list[Path] = []
    real = cache_module.sha256_file
    monkeypatch.setattr(cache_module, "sha256_file", lambda p: calls.append(p) or real(p))
    app, _ = make_app(tmp_path, api_token=TOKEN)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        built = len(calls)  # the build hashes what it wrote
        for _ in range(3):
            client.post("/subnet", json=BODY)
            client.get(out["weights_url"])
        assert len(calls) == built == 2  # each file once, when it was built
        weights = _entry_dir(tmp_path / "data", out) / WEIGHTS_FILE
        st = weights.stat()
        os.utime(weights, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # touched: verified again, still intact
        assert client.get(out["weights_url"]).status_code == 200
        assert len(calls) == 3


def test_a_forged_sha256_is_never_advertised_nor_revalidated(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, api_token=TOKEN)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        _forge_sha(_entry_dir(tmp_path / "data", out) / "entry.json")
        # a client holding the forged tag is not told its copy is current
        r = client.get(out["weights_url"], headers={"If-None-Match": '"' + "0" * 64 + '"'})
        assert r.status_code != 304
        again = client.post("/subnet", json=BODY).json()
        assert again["sha256"]["weights"] == out["sha256"]["weights"] != "0" * 64


def _record(data: Path, out: dict) -> Path:
    return _entry_dir(data, out) / "records" / f"{out['subnet_id']}.json"


@pytest.mark.parametrize("restart", [False, True], ids=["same-process", "after-restart"])
@pytest.mark.parametrize("damage", ["garbage record", "record not an object", "records folder removed"])
def test_a_damaged_record_is_never_a_500_and_the_next_post_repairs_it(tmp_path: Path, damage: str, restart: bool):
    def hurt(out: dict) -> None:
        record = _record(tmp_path / "data", out)
        if damage == "garbage record":
            record.write_bytes(b"\xff{not json")
        elif damage == "record not an object":
            record.write_text("[1, 2]")
        else:
            shutil.rmtree(record.parent)

    def check(client: TestClient, out: dict) -> None:
        got = client.get(f"/subnet/{out['subnet_id']}")
        assert got.status_code in (200, 404), got.text
        assert client.get(out["weights_url"]).status_code in (200, 404)
        again = client.post("/subnet", json=BODY)
        assert again.status_code == 200, again.text
        assert again.json()["subnet_id"] == out["subnet_id"]
        assert client.get(f"/subnet/{out['subnet_id']}").status_code == 200
        assert client.get(out["weights_url"]).status_code == 200

    app, fakes = make_app(tmp_path, api_token=TOKEN)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        out = client.post("/subnet", json=BODY).json()
        hurt(out)
        if not restart:
            check(client, out)
            assert len(fakes.build.counter) == 1  # the entry itself was intact: nothing rebuilt
    if restart:
        app, fakes = make_app(tmp_path, api_token=TOKEN)
        with TestClient(app, raise_server_exceptions=False) as client:
            wait_ready(client)
            check(client, out)
        assert len(fakes.build.counter) == 0
