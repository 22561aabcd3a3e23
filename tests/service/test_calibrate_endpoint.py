"""POST /devices/{name}/calibrate and EASNET_CALIBRATE_ON_START, on fakes: token, refusals, the stored refit."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import pytest
from conftest import TOKEN
from fastapi.testclient import TestClient
from service_fakes import FakeTable, default_tables, make_app, wait_ready

from easnet_search.latency.machine import machine_model, this_machine

OPS = ("gemm", "conv3x3", "grid_sample", "memcopy")

AUTH = {"Authorization": f"Bearer {TOKEN}"}
HERE = FakeTable(
    "here-cpu",
    meta={
        "device": "cpu",
        "device_model": machine_model("cpu"),
        "machine_key": this_machine("torch").to_json(),
        "backend": "torch",
    },
)


class FakeCalibrator:
    """Refits by making the table 20 % slower (what a slower machine measures)."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def __call__(self, table: FakeTable, repetitions: int = 3):  # type: ignore[no-untyped-def]
        self.calls.append(table.name)
        figures = {
            "before": {"within_10pct": 0.0},
            "after": {"within_10pct": 1.0},
            "seconds": 0.1,
            "slope": 1.2,
            "intercept": 0.0,
        }
        return dataclasses.replace(table, scale=table.scale * 1.2), figures


def _app(tmp_path: Path, calibrator: FakeCalibrator | None, **settings: object):  # type: ignore[no-untyped-def]
    return make_app(tmp_path, tables=[*default_tables(), HERE], calibrate=calibrator, api_token=TOKEN, **settings)[0]


def test_calibrate_refits_and_stores_the_table_here(tmp_path: Path) -> None:
    calibrator = FakeCalibrator()
    with TestClient(_app(tmp_path, calibrator), raise_server_exceptions=False) as client:
        wait_ready(client)
        before = {d["name"]: d for d in client.get("/devices").json()["devices"]}["here-cpu"]
        r = client.post("/devices/here-cpu/calibrate", headers=AUTH)
        assert r.status_code == 200, r.text
        assert r.json()["name"] == "here-cpu" and r.json()["after"]["within_10pct"] == 1.0
        after = {d["name"]: d for d in client.get("/devices").json()["devices"]}["here-cpu"]
        assert after["source"] == "local" and after["latency_ms"]["min"] == pytest.approx(
            1.2 * before["latency_ms"]["min"]
        )
        assert (tmp_path / "data" / "latency_tables" / "here-cpu.json").is_file()
        assert calibrator.calls == ["here-cpu"]


@pytest.mark.parametrize(
    "name, headers, code, words",
    [
        ("here-cpu", {}, 401, "Authorization"),
        ("here-cpu", {"Authorization": "Bearer wrong"}, 401, "does not match"),
        ("no-such", AUTH, 404, "no latency table"),
        ("board-fake", AUTH, 422, "only refits CPU tables of this machine's key"),
    ],
)
def test_calibrate_refusals(tmp_path: Path, name: str, headers: dict, code: int, words: str) -> None:
    calibrator = FakeCalibrator()
    with TestClient(_app(tmp_path, calibrator), raise_server_exceptions=False) as client:
        wait_ready(client)
        r = client.post(f"/devices/{name}/calibrate", headers=headers)
        assert r.status_code == code and words in r.text
        assert calibrator.calls == []


def test_a_server_that_cannot_calibrate_says_so(tmp_path: Path) -> None:
    with TestClient(_app(tmp_path, None), raise_server_exceptions=False) as client:
        wait_ready(client)
        assert client.post("/devices/here-cpu/calibrate", headers=AUTH).status_code == 503


def test_calibrate_on_start_refits_this_machines_tables_in_the_background(tmp_path: Path) -> None:
    calibrator = FakeCalibrator()
    with TestClient(_app(tmp_path, calibrator, calibrate_on_start=True), raise_server_exceptions=False) as client:
        wait_ready(client)
        assert client.post("/subnet", json={"device": "cpu-fake", "latency_ms": 100}).status_code == 200
        deadline = time.monotonic() + 10
        while not (tmp_path / "data" / "latency_tables" / "here-cpu.json").is_file():
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert calibrator.calls == ["here-cpu"]  # only the table of this machine


def test_devices_show_how_far_this_machine_is_from_its_tables(tmp_path: Path, monkeypatch) -> None:
    from easnet_search.latency import fingerprint as fp

    # the measurement is injected: a timed one would make the ratio depend on what else the machine runs
    now = {**fp.measure_fingerprint((96, 192), "float32", repeats=1), "ops_ms": {k: 3.0 for k in OPS}}
    monkeypatch.setattr(fp, "measure_fingerprint", lambda resolution, dtype="float32", repeats=7: now)
    slow = {**now, "ops_ms": {k: 1.0 for k in OPS}}  # "measured" 3x faster when the table was made
    here = dataclasses.replace(HERE, meta={**HERE.meta, "fingerprint": slow})
    app = make_app(tmp_path, tables=[*default_tables(), here], api_token=TOKEN)[0]
    with TestClient(app, raise_server_exceptions=False) as client:
        wait_ready(client)
        deadline = time.monotonic() + 20
        while True:
            devices = {d["name"]: d for d in client.get("/devices").json()["devices"]}
            if devices["here-cpu"]["machine"] is not None or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        machine = devices["here-cpu"]["machine"]
        assert machine is not None and machine["ratio"] == pytest.approx(3.0)
        assert machine["off"] and "200 % slower" in machine["message"]
        assert devices["cpu-fake"]["machine"] is None  # a table of another machine is not checked
