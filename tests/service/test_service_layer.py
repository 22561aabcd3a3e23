"""The service layer without HTTP: uploads and calibrations raise typed errors (one HTTP status each, mapped in
one place), and the answer of POST /subnet is ``choose_subnet``'s record, the one ``easnet-search --json`` prints."""

from __future__ import annotations

import asyncio
import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from service_fakes import FakeBuild, Fakes, FakeSearch, FakeTable, default_tables, parse_fake_table

from easnet_search.arch import Arch
from easnet_search.latency.catalog import TableCatalog
from easnet_search.search.find import choose_subnet
from easnet_search.service.device_tables import Uploaded, calibrate_here, upload_table
from easnet_search.service.handlers import (
    SERVICE_ERROR_STATUS,
    CalibrationUnavailable,
    NotCalibratable,
    ServiceError,
    TableExists,
    TableNotFound,
    TableRejected,
    UploadsUnavailable,
)
from easnet_search.service.offload import Offload
from easnet_search.service.services import Services
from easnet_search.service.settings import Settings


def catalog_of(tmp_path: Path, uploads: bool = True) -> TableCatalog:
    """A catalog of the fake tables shipped under ``tmp_path``, with an upload folder unless ``uploads`` is false."""
    shipped = tmp_path / "shipped"
    shipped.mkdir(exist_ok=True)
    for table in default_tables():
        table.save(shipped / f"{table.name}.json")
    catalog = TableCatalog([shipped], [], tmp_path / "uploads" if uploads else None, parse=parse_fake_table)
    catalog.load()
    return catalog


def upload(catalog: TableCatalog, name: str, body: Any, replace: bool = False, **settings: Any) -> Uploaded:
    """``upload_table`` of ``body`` (bytes as sent, anything else as its JSON) run to its end."""
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()

    async def run() -> Uploaded:
        with ThreadPoolExecutor(2) as pool:
            config = Settings(data_dir=catalog.dirs[0].parent / "data", **settings)
            return await upload_table(catalog, Offload(pool), config, asyncio.Lock(), name, raw, replace)

    return asyncio.run(run())


def phone(name: str = "phone", **kw: Any) -> dict[str, Any]:
    return FakeTable(name, meta={"device": "phone"}, **kw).to_json()


def test_an_upload_over_an_existing_table_raises_table_exists_unless_it_replaces(tmp_path: Path) -> None:
    catalog = catalog_of(tmp_path)
    added = upload(catalog, "phone", phone())
    assert not added.replaced and added.path == tmp_path / "uploads" / "phone.json" and added.path.is_file()
    assert added.entry.source == "local" and catalog.get("phone") is not None
    with pytest.raises(TableExists, match="a local latency table 'phone' exists"):
        upload(catalog, "phone", phone(scale=2.0))
    with pytest.raises(TableExists, match="a shipped latency table 'cpu-fake' exists; pass \\?replace=true"):
        upload(catalog, "cpu-fake", phone("cpu-fake"))
    assert catalog.get("cpu-fake").source == "shipped"  # a refused upload writes nothing
    replaced = upload(catalog, "cpu-fake", phone("cpu-fake", scale=2.0), replace=True)
    assert replaced.replaced and replaced.entry.source == "local" and replaced.entry.table.scale == 2.0


@pytest.mark.parametrize(
    ("name", "body", "words"),
    [
        ("nl\n", phone(), "is not accepted"),
        ("phone", b"{not json", "not JSON"),
        ("phone", b"[1, 2]", "must be a JSON object"),
        ("phone", {"format": "other"}, "not a valid latency table"),
    ],
)
def test_a_bad_upload_raises_table_rejected(tmp_path: Path, name: str, body: Any, words: str) -> None:
    catalog = catalog_of(tmp_path)
    with pytest.raises(TableRejected, match=words):
        upload(catalog, name, body)
    assert not (tmp_path / "uploads").exists()


def test_uploads_over_the_pixel_limit_or_without_an_upload_folder_are_refused(tmp_path: Path) -> None:
    with pytest.raises(TableRejected, match="EASNET_MAX_PIXELS"):
        upload(catalog_of(tmp_path), "phone", phone(), max_pixels=96 * 192 - 1)
    with pytest.raises(UploadsUnavailable, match="no upload folder"):
        upload(catalog_of(tmp_path, uploads=False), "phone", phone())


def test_calibrate_here_raises_typed_errors(tmp_path: Path) -> None:
    catalog = catalog_of(tmp_path)
    services = Services(catalog, FakeSearch(), FakeBuild(), "f" * 64, 0, calibrate=None)

    def calibrate(name: str) -> dict[str, Any]:
        async def run() -> dict[str, Any]:
            with ThreadPoolExecutor(1) as pool:
                return await calibrate_here(catalog, services, Offload(pool), asyncio.Lock(), name)

        return asyncio.run(run())

    with pytest.raises(TableNotFound, match="no latency table 'no-such'"):
        calibrate("no-such")
    with pytest.raises(NotCalibratable, match="only refits CPU tables of this machine's key"):
        calibrate("board-fake")
    here = FakeTable("here-cpu", meta={"device": "cpu", "device_model": _cpu_model(), "machine_key": _key()})
    here.save(tmp_path / "shipped" / "here-cpu.json")
    catalog.load()
    with pytest.raises(CalibrationUnavailable, match="cannot calibrate"):
        calibrate("here-cpu")


def _key() -> dict[str, Any]:
    from easnet_search.latency.machine import this_machine

    return this_machine("").to_json()  # the fake table names no backend


def _cpu_model() -> str:
    from easnet_search.latency.machine import machine_model

    return machine_model("cpu")


def test_every_service_error_has_its_status() -> None:
    assert set(SERVICE_ERROR_STATUS) == set(ServiceError.__subclasses__())
    assert SERVICE_ERROR_STATUS[TableExists] == 409 and SERVICE_ERROR_STATUS[TableNotFound] == 404
    assert SERVICE_ERROR_STATUS[TableRejected] == SERVICE_ERROR_STATUS[NotCalibratable] == 422
    assert SERVICE_ERROR_STATUS[UploadsUnavailable] == 403 and SERVICE_ERROR_STATUS[CalibrationUnavailable] == 503


def test_the_answer_is_choose_subnets_record(served: tuple[TestClient, Fakes, Path]) -> None:
    client, fakes, data = served
    catalog = TableCatalog([data.parent / "shipped-tables"], parse=parse_fake_table)
    catalog.load()
    for device, budget in (("cpu-fake", 100.0), ("board", 1000.0)):
        body = client.post("/subnet", json={"device": device, "latency_ms": budget}).json()
        family = catalog.resolve_family(device, None, allow_paths=False)
        expected = choose_subnet(family, budget, search=fakes.search)[0].to_json()
        assert Arch.from_json(body.pop("arch")) == Arch.from_json(expected.pop("arch"))  # the schema fills r in
        assert {k: body[k] for k in expected} == expected
