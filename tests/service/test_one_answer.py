"""The CLI, Python and HTTP give the same answer for the same request: all three run ``search.find.subnet_for``
on the shipped tables, predictor and fronts (``easnet-search --json``, ``easnet_search.lookup_subnet``,
``POST /subnet``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from service_fakes import FakeBuild, wait_ready

import easnet_search
from easnet_search import Arch
from easnet_search.cli import search_main
from easnet_search.latency import TableCatalog
from easnet_search.search.predictor import AccuracyPredictor
from easnet_search.service import Settings, create_app
from easnet_search.service.search import SearchAdapter
from easnet_search.service.services import Services

#: (device, budget in ms, camera): a family with the default camera, a device with a lowered camera
REQUESTS = [("cpu", 1000.0, None), ("cpu", 700.0, "360x640")]


def _http_answers(tmp_path: Path) -> list[dict[str, Any]]:
    settings = Settings(data_dir=tmp_path / "data", recalibrate=0, worker_threads=2, build_fronts=False)

    def loader(s: Settings) -> Services:
        catalog = TableCatalog(local_dirs=s.extra_tables_dirs, upload_dir=s.resolved_upload_dir)
        catalog.load()
        search = SearchAdapter(AccuracyPredictor.default(), s.search_seed, s.data_dir / "fronts")
        return Services(catalog, search, FakeBuild(), "f" * 64, s.recalibrate)  # the files are not compared

    with TestClient(create_app(settings, loader=loader)) as client:
        wait_ready(client, timeout=120)
        out = []
        for device, budget, camera in REQUESTS:
            body = {"device": device, "latency_ms": budget, **({"resolution": camera} if camera else {})}
            r = client.post("/subnet", json=body)
            assert r.status_code == 200, r.text
            out.append(r.json())
        return out


def _cli_answer(capsys: pytest.CaptureFixture[str], device: str, budget: float, camera: str | None) -> dict[str, Any]:
    argv = ["--device", device, "--budget", f"{budget:g}ms", "--json", "--no-machine-check"]
    assert search_main([*argv, *(["--resolution", camera] if camera else [])]) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_python_and_http_give_the_same_answer(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    http = _http_answers(tmp_path)
    for (device, budget, camera), served in zip(REQUESTS, http):
        python = easnet_search.lookup_subnet(device, budget, camera).to_json()
        cli = _cli_answer(capsys, device, budget, camera)
        assert cli == python, (device, budget, camera)
        # the service's arch always names its refinement stages (``r``): the same arch, spelt in full
        assert Arch.from_json(served["arch"]) == Arch.from_json(python["arch"])
        same = {k: served[k] for k in python if k != "arch"}
        assert same == json.loads(json.dumps({k: v for k, v in python.items() if k != "arch"})), (device, budget)
