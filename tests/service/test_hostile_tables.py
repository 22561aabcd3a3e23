"""Hostile latency tables: bounded before they are written, and one bad file never breaks the listing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import TOKEN
from fastapi.testclient import TestClient
from service_fakes import real_table_json, wait_ready

from easnet_search.latency import LatencyTable, TableCatalog
from easnet_search.latency.table_bounds import MAX_NESTING, MAX_SIDE, TableError
from easnet_search.service import Settings, create_app
from easnet_search.service.routers import devices
from easnet_search.service.services import Services

AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _nested(depth: int) -> object:
    value: object = 1
    for _ in range(depth):
        value = [value]
    return value


def _app(tmp_path: Path, **overrides: object) -> tuple[object, Settings]:
    settings = Settings(data_dir=tmp_path / "data", api_token=TOKEN, recalibrate=0, worker_threads=2, **overrides)

    def loader(s: Settings) -> Services:
        catalog = TableCatalog([], s.extra_tables_dirs, s.resolved_upload_dir)
        catalog.load()
        return Services(catalog=catalog, search=None, build=None, supernet_id="f" * 64, recalibrate=0)  # type: ignore[arg-type]

    return create_app(settings, loader=loader), settings


def _with(**changes: object) -> dict:
    doc = real_table_json()
    for path, value in changes.items():
        section, _, key = path.partition("__")
        if key:
            doc[section][key] = value
        else:
            doc[section] = value
    return doc


HOSTILE = {
    "meta nested 300 deep": (_with(meta__extra=_nested(300)), "nests deeper"),
    "validation nested deep": (
        _with(validation={"n": 1, "within_10pct": 1, "mape": 1, "kendall_tau": 1, "x": _nested(50)}),
        "nests deeper",
    ),
    "huge resolution": (_with(meta__resolution=[100000, 100000]), "48.."),
    "huge meta": (_with(meta__extra="x" * 300_000), "limit is"),
    "NaN in meta": (_with(meta__extra=float("nan")), "standard JSON"),
    "Infinity in validation": (
        _with(validation={"n": 1, "within_10pct": 1, "mape": 1, "kendall_tau": 1, "x": float("inf")}),
        "standard JSON",
    ),
    "lone surrogate device name": (_with(meta__device="\ud800"), "valid Unicode"),
    "control characters in the device name": (_with(meta__device="cpu\x00\n"), "printable"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_the_parser_bounds_what_a_table_holds(case: str) -> None:
    doc, words = HOSTILE[case]
    with pytest.raises(TableError, match=words):
        LatencyTable.from_json(doc, "upload")


def test_the_bounds_leave_real_tables_alone() -> None:
    doc = _with(meta__extra=_nested(MAX_NESTING - 2), meta__resolution=[MAX_SIDE, MAX_SIDE])
    assert LatencyTable.from_json(doc, "upload").resolution == (MAX_SIDE, MAX_SIDE)


@pytest.mark.parametrize("case", list(HOSTILE))
def test_a_hostile_upload_is_422_and_written_nowhere(tmp_path: Path, case: str) -> None:
    app, settings = _app(tmp_path)
    doc, _ = HOSTILE[case]
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client, allow_no_tables=True)
        # json.dumps writes NaN and Infinity literals (httpx's json= refuses them), as a careless client would
        body = json.dumps(doc).encode()
        r = client.post(
            "/devices/evil/latency-table", content=body, headers={**AUTH, "content-type": "application/json"}
        )
        assert r.status_code == 422, r.text
        assert not (settings.resolved_upload_dir / "evil.json").exists()
        assert client.get("/devices").status_code == 200


def test_a_table_over_the_pixel_limit_is_422_naming_the_setting(tmp_path: Path) -> None:
    """A valid table whose builds would be too costly: refused at upload, accepted when the operator allows it."""
    doc = _with(meta__resolution=[2160, 3840])
    assert LatencyTable.from_json(doc, "upload").resolution == (2160, 3840)
    app, settings = _app(tmp_path)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client, allow_no_tables=True)
        r = client.post("/devices/big/latency-table", json=doc, headers=AUTH)
        assert r.status_code == 422 and "EASNET_MAX_PIXELS" in r.text and "2160x3840" in r.text
        assert not (settings.resolved_upload_dir / "big.json").exists()
    app, _ = _app(tmp_path, max_pixels=2160 * 3840)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client, allow_no_tables=True)
        assert client.post("/devices/big/latency-table", json=doc, headers=AUTH).status_code == 201


def test_a_saved_table_is_standard_json(tmp_path: Path) -> None:
    table = LatencyTable.from_json(real_table_json(), "upload")
    table.save(tmp_path / "t.json")
    json.loads((tmp_path / "t.json").read_text(), parse_constant=lambda c: pytest.fail(f"non-standard {c}"))


def test_a_very_deep_upload_body_is_422(tmp_path: Path) -> None:
    app, _ = _app(tmp_path)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client, allow_no_tables=True)
        body = b"[" * 100_000 + b"]" * 100_000
        r = client.post(
            "/devices/deep/latency-table", content=body, headers={**AUTH, "content-type": "application/json"}
        )
        assert r.status_code == 422 and "nests too deeply" in r.text


def test_a_bad_table_file_on_disk_is_skipped_and_the_rest_listed(tmp_path: Path) -> None:
    app, settings = _app(tmp_path)
    folder = settings.resolved_upload_dir
    folder.mkdir(parents=True)
    (folder / "good.json").write_text(json.dumps(real_table_json()))
    (folder / "deep.json").write_text(json.dumps(_with(meta__extra=_nested(300))))  # written past the API
    (folder / "broken.json").write_text('{"schema": ')
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        r = client.get("/devices")
        assert r.status_code == 200 and [d["name"] for d in r.json()["devices"]] == ["good"]


def test_a_table_that_cannot_be_described_is_left_out_of_the_listing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    app, settings = _app(tmp_path)
    folder = settings.resolved_upload_dir
    folder.mkdir(parents=True)
    for name in ("one", "two"):
        (folder / f"{name}.json").write_text(json.dumps(real_table_json()))
    real = devices.device_info

    def flaky(entry, *rest):  # type: ignore[no-untyped-def]
        if entry.name == "one":
            raise RuntimeError("cannot describe this one")
        return real(entry, *rest)

    monkeypatch.setattr(devices, "device_info", flaky)
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        r = client.get("/devices")
        assert r.status_code == 200 and [d["name"] for d in r.json()["devices"]] == ["two"]
