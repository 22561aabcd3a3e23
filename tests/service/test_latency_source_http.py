"""``POST /subnet`` says whose latency its answer is, and ``GET /devices`` marks the tables of this machine."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient
from service_fakes import FakeTable, make_app, wait_ready

from easnet_search.latency.machine import this_machine

OTHER = {"vendor": "GenuineIntel", "model": "Elsewhere", "features": ["avx2"], "cores": 8, "backend": "onnxruntime",
         "backend_version": "1.0"}  # fmt: skip


def test_answers_and_devices_say_whose_latency(tmp_path: Path) -> None:
    here = this_machine("onnxruntime").to_json()
    tables = [
        FakeTable("here-fake", meta={"device": "cpu", "backend": "onnxruntime", "machine_key": here}),
        FakeTable("away-fake", meta={"device": "cpu", "backend": "onnxruntime", "machine_key": OTHER}),
    ]
    app, _ = make_app(tmp_path, tables=tables)
    with TestClient(app) as client:
        wait_ready(client)
        mine = client.post("/subnet", json={"device": "here-fake", "latency_ms": 100}).json()
        away = client.post("/subnet", json={"device": "away-fake", "latency_ms": 100}).json()
        devices = {d["name"]: d for d in client.get("/devices").json()["devices"]}
    assert mine["latency_source"] == "measured-here" and mine["profiled_on"] == here
    assert away["latency_source"] == "other-machine" and away["profiled_on"]["model"] == "Elsewhere"
    assert devices["here-fake"]["matches_this_machine"] and devices["here-fake"]["latency_source"] == "measured-here"
    assert not devices["away-fake"]["matches_this_machine"] and devices["away-fake"]["machine_key"] == OTHER
