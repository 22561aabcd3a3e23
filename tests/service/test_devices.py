"""GET /devices and table uploads: listing, authentication, validation, conflicts, atomic writes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import TOKEN
from fastapi.testclient import TestClient
from service_fakes import Fakes, FakeTable, leftovers, make_app, wait_ready

Served = tuple[TestClient, Fakes, Path]
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def table_json(name: str, **kw: object) -> dict:
    return FakeTable(name, meta={"device": "phone", "backend": "tflite"}, **kw).to_json()  # type: ignore[arg-type]


def upload(client: TestClient, name: str, doc: object, replace: bool | None = None, headers: dict | None = None):
    params = {} if replace is None else {"replace": str(replace).lower()}
    return client.post(
        f"/devices/{name}/latency-table", json=doc, params=params, headers=AUTH if headers is None else headers
    )


def test_devices_lists_every_table_with_its_figures(client: TestClient) -> None:
    devices = {d["name"]: d for d in client.get("/devices").json()["devices"]}
    assert sorted(devices) == ["board-fake", "board-fake-192x384", "cpu-fake"]
    cpu = devices["cpu-fake"]
    table = FakeTable("cpu-fake")
    assert cpu["device"] == "cpu" and cpu["backend"] == "onnxruntime" and cpu["dtype"] == "fp32"
    assert cpu["resolution"] == "96x192" and cpu["source"] == "shipped" and cpu["validation"] == {"n": 5}
    assert cpu["latency_ms"] == {"min": pytest.approx(table.fastest()[1]), "max": pytest.approx(table.slowest()[1])}
    assert devices["board-fake-192x384"]["resolution"] == "192x384"


def test_an_uploaded_table_is_written_atomically_and_usable(served: Served) -> None:
    client, _, data = served
    r = upload(client, "phone-tflite", table_json("phone-tflite", scale=2.0))
    assert r.status_code == 201, r.text
    assert r.json()["replaced"] is False and r.json()["device"]["source"] == "local"
    path = data / "latency_tables" / "phone-tflite.json"
    assert json.loads(path.read_text())["scale"] == 2.0
    assert leftovers(data) == []
    names = [d["name"] for d in client.get("/devices").json()["devices"]]
    assert "phone-tflite" in names
    out = client.post("/subnet", json={"device": "phone-tflite", "latency_ms": 200})
    assert out.status_code == 200 and out.json()["predicted_latency_ms"] <= 200


def test_an_existing_table_is_replaced_only_when_asked(served: Served) -> None:
    client, fakes, data = served
    assert upload(client, "phone-tflite", table_json("phone-tflite", scale=2.0)).status_code == 201
    first = client.post("/subnet", json={"device": "phone-tflite", "latency_ms": 200}).json()
    r = upload(client, "phone-tflite", table_json("phone-tflite", scale=4.0))
    assert r.status_code == 409 and "replace=true" in r.json()["detail"]
    assert json.loads((data / "latency_tables" / "phone-tflite.json").read_text())["scale"] == 2.0
    r = upload(client, "phone-tflite", table_json("phone-tflite", scale=4.0), replace=True)
    assert r.status_code == 200 and r.json()["replaced"] is True
    assert json.loads((data / "latency_tables" / "phone-tflite.json").read_text())["scale"] == 4.0
    second = client.post("/subnet", json={"device": "phone-tflite", "latency_ms": 200}).json()
    assert second["predicted_latency_ms"] <= 200 and second["arch"] != first["arch"]  # the new table is used
    assert leftovers(data) == []


def test_a_shipped_table_is_shadowed_only_when_asked(client: TestClient) -> None:
    r = upload(client, "cpu-fake", table_json("cpu-fake", scale=5.0))
    assert r.status_code == 409 and "shipped" in r.json()["detail"] and "replace=true" in r.json()["detail"]
    r = upload(client, "cpu-fake", table_json("cpu-fake", scale=5.0), replace=True)
    assert r.status_code == 200 and r.json()["device"]["source"] == "local"
    cpu = next(d for d in client.get("/devices").json()["devices"] if d["name"] == "cpu-fake")
    assert cpu["latency_ms"]["min"] == pytest.approx(5 * FakeTable("cpu-fake").fastest()[1])


@pytest.mark.parametrize(
    ("headers", "code"),
    [({}, 401), ({"Authorization": "Bearer wrong"}, 401), ({"Authorization": f"Basic {TOKEN}"}, 401)],
)
def test_uploads_need_the_token(client: TestClient, headers: dict, code: int) -> None:
    r = upload(client, "phone-tflite", table_json("phone-tflite"), headers=headers)
    assert r.status_code == code
    assert "token" in r.json()["detail"] or "Authorization" in r.json()["detail"]
    assert r.headers.get("www-authenticate", "").startswith("Bearer")
    assert "phone-tflite" not in [d["name"] for d in client.get("/devices").json()["devices"]]


def test_uploads_are_disabled_without_a_token_setting(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path)
    with TestClient(app) as client:
        wait_ready(client)
        r = upload(client, "phone-tflite", table_json("phone-tflite"))
        assert r.status_code == 403 and "EASNET_API_TOKEN" in r.json()["detail"]
    assert not (tmp_path / "data" / "latency_tables" / "phone-tflite.json").exists()


@pytest.mark.parametrize(
    ("doc", "words"),
    [
        ({"format": "other"}, "format"),
        ({**table_json("phone-tflite"), "resolution": [10, 10]}, "resolution"),
        ([1, 2, 3], "JSON object"),
        ("a string", "JSON object"),
    ],
)
def test_invalid_tables_are_422_naming_the_problem(served: Served, doc: object, words: str) -> None:
    client, _, data = served
    r = upload(client, "phone-tflite", doc)
    assert r.status_code == 422 and words in r.json()["detail"], r.text
    assert not (data / "latency_tables" / "phone-tflite.json").exists()


def test_non_json_uploads_are_422(client: TestClient) -> None:
    r = client.post("/devices/x/latency-table", content=b"{oops", headers={**AUTH, "content-type": "application/json"})
    assert r.status_code == 422 and "not JSON" in r.json()["detail"]


@pytest.mark.parametrize("name", [".hidden", "a b", "-x", "x" * 129, "tab%09le", "%C3%A9t%C3%A9", "nl%0A"])
def test_bad_table_names_are_422(client: TestClient, name: str) -> None:
    r = upload(client, name, table_json(name))
    assert r.status_code == 422 and "not accepted" in r.json()["detail"]


@pytest.mark.parametrize(
    ("body", "status"),
    [
        ({"device": "\ud800", "latency_ms": 100}, 422),  # not a valid string (pydantic refuses it)
        ({"device": "cpu-fake", "latency_ms": 100, "\ud800": 1}, 422),  # an unknown field
        ({"device": "cpu-fake", "latency_ms": 100, "resolution": "\ud800"}, 422),  # not HxW
    ],
)
def test_a_lone_surrogate_is_a_4xx_never_a_500(client: TestClient, body: dict, status: int) -> None:
    """Error messages echo the client's text; a lone surrogate in it is escaped JSON, not a UnicodeEncodeError."""
    r = client.post("/subnet", content=json.dumps(body).encode(), headers={"content-type": "application/json"})
    assert r.status_code == status, r.text
    assert "\\ud800" in r.text or "ud800" in r.text


def test_big_uploads_are_413(tmp_path: Path) -> None:
    app, _ = make_app(tmp_path, api_token=TOKEN, max_body_bytes=1000)
    with TestClient(app) as client:
        wait_ready(client)
        doc = {**table_json("phone-tflite"), "meta": {"notes": "x" * 2000}}
        r = upload(client, "phone-tflite", doc)
        assert r.status_code == 413 and "1000" in r.json()["detail"]


def test_tables_written_by_another_worker_are_picked_up(served: Served) -> None:
    client, _, data = served
    FakeTable("late-table").save(data / "latency_tables" / "late-table.json")
    assert "late-table" in [d["name"] for d in client.get("/devices").json()["devices"]]
    assert client.post("/subnet", json={"device": "late-table", "latency_ms": 100}).status_code == 200


def test_extra_table_folders_are_read(tmp_path: Path) -> None:
    extra = tmp_path / "extra"
    extra.mkdir()
    FakeTable("extra-table").save(extra / "extra-table.json")
    app, _ = make_app(tmp_path, extra_tables_dirs=str(extra))
    with TestClient(app) as client:
        wait_ready(client)
        assert "extra-table" in [d["name"] for d in client.get("/devices").json()["devices"]]
