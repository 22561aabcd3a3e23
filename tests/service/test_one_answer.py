"""On the shipped tables, predictor and fronts: the CLI, Python and HTTP give the same answer for the same request
(all three run ``search.find.subnet_for``: ``easnet-search --json``, ``easnet_search.lookup_subnet``, ``POST
/subnet``), and the examples of service/README.md are what the service answers today."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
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
from easnet_search.service.services import SearchAdapter, Services

#: (device, budget in ms, camera): a family with the default camera, a device with a lowered camera
REQUESTS = [("cpu", 1000.0, None), ("cpu", 700.0, "360x640")]


@pytest.fixture(scope="module")
def shipped(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """A ready client of the service on the shipped tables, predictor and fronts (builds faked: files not compared)."""
    data = tmp_path_factory.mktemp("shipped") / "data"
    settings = Settings(data_dir=data, recalibrate=0, worker_threads=2, build_fronts=False)

    def loader(s: Settings) -> Services:
        catalog = TableCatalog(local_dirs=s.extra_tables_dirs, upload_dir=s.resolved_upload_dir)
        catalog.load()
        search = SearchAdapter(AccuracyPredictor.default(), s.search_seed, s.data_dir / "fronts")

        def objective_search(objective: str) -> SearchAdapter:
            return SearchAdapter(AccuracyPredictor.for_objective(objective), s.search_seed, s.data_dir / "fronts")

        return Services(
            catalog, search, FakeBuild(), "f" * 64, s.recalibrate, objective_search=objective_search
        )  # fmt: skip

    with TestClient(create_app(settings, loader=loader)) as client:
        wait_ready(client, timeout=120)
        yield client


def _http_answers(client: TestClient) -> list[dict[str, Any]]:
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


def test_cli_python_and_http_give_the_same_answer(shipped: TestClient, capsys: pytest.CaptureFixture[str]) -> None:
    http = _http_answers(shipped)
    for (device, budget, camera), served in zip(REQUESTS, http):
        python = easnet_search.lookup_subnet(device, budget, camera).to_json()
        cli = _cli_answer(capsys, device, budget, camera)
        assert cli == python, (device, budget, camera)
        # the service's arch always names its refinement stages (``r``): the same arch, spelt in full
        assert Arch.from_json(served["arch"]) == Arch.from_json(python["arch"])
        same = {k: served[k] for k in python if k != "arch"}
        assert same == json.loads(json.dumps({k: v for k, v in python.items() if k != "arch"})), (device, budget)


def test_an_objective_is_answered_alike_by_the_three_and_has_its_own_id(
    shipped: TestClient, capsys: pytest.CaptureFixture[str]
) -> None:
    epe = shipped.post("/subnet", json={"device": "cpu", "latency_ms": 1000.0}).json()
    r = shipped.post("/subnet", json={"device": "cpu", "latency_ms": 1000.0, "objective": "bad3"})
    assert r.status_code == 200, r.text
    served = r.json()
    python = easnet_search.lookup_subnet("cpu", 1000.0, objective="bad3").to_json()
    assert search_main(["--device", "cpu", "--budget", "1000ms", "--objective", "bad3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == python
    assert served["objective"] == python["objective"] == "bad3" and served["predicted_epe_unit"].startswith("%")
    assert served["predicted_epe"] == pytest.approx(python["predicted_epe"])
    assert Arch.from_json(served["arch"]) == Arch.from_json(python["arch"])
    assert served["subnet_id"] != epe["subnet_id"] and epe["objective"] == "epe"
    bad = shipped.post("/subnet", json={"device": "cpu", "latency_ms": 1000.0, "objective": "mse"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "objective"]


README = Path(__file__).resolve().parents[2] / "service" / "README.md"


def _close(shown: str, value: float) -> bool:
    """``value`` rounded as the README shows it (its number of decimals)."""
    decimals = len(shown.partition(".")[2])
    return round(value, decimals) == float(shown)


def test_the_readme_examples_are_what_the_service_answers(shipped: TestClient) -> None:
    text = README.read_text()
    # POST /subnet
    device, budget = re.search(r"""-d '\{"device": "([^"]+)", "latency_ms": (\d+)\}'\n""", text).groups()  # type: ignore[union-attr]
    got = shipped.post("/subnet", json={"device": device, "latency_ms": float(budget)}).json()
    for field in ("predicted_epe", "predicted_latency_ms", "params", "flops"):
        shown = re.search(rf'^  "{field}": ([\d.]+),$', text, re.M).group(1)  # type: ignore[union-attr]
        assert _close(shown, got[field]), (field, shown, got[field])
    ks = re.search(r'"arch": \{"ks": \[([\d, ]+), \.\.\.\]', text).group(1)  # type: ignore[union-attr]
    assert got["arch"]["ks"][: len(ks.split(","))] == [int(k) for k in ks.split(",")]
    # the 422 of a budget nothing meets
    line = re.search(r"^# 422 (\{.*)$\n#\s+(.*)$", text, re.M)
    assert line is not None
    detail = json.loads(line.group(1) + line.group(2))
    small = shipped.post("/subnet", json={"device": detail["device"], "latency_ms": 1})
    assert small.status_code == 422 and small.json()["detail"] == detail["detail"]
    assert _close(str(detail["fastest_ms"]), small.json()["fastest_ms"])
    # GET /devices: a table's latency range, a family's camera and its first run resolution
    devices = shipped.get("/devices").json()
    name, low, high = re.search(r'"name": "([^"]+)".*?"min": ([\d.]+), "max": ([\d.]+)', text, re.S).groups()  # type: ignore[union-attr]
    table = next(d for d in devices["devices"] if d["name"] == name)
    assert _close(low, table["latency_ms"]["min"]) and _close(high, table["latency_ms"]["max"]), table["latency_ms"]
    family, camera, fastest, run_table, resize = re.search(  # type: ignore[union-attr]
        r'"family": "([^"]+)", "camera": "([^"]+)", "fastest_ms": ([\d.]+),\s+"runs": \[\{"table": "([^"]+)".*?'
        r'"resize_ms": ([\d.]+)',
        text,
        re.S,
    ).groups()
    offer = next(f for f in devices["families"] if f["family"] == family and f["camera"] == camera)
    run = next(r for r in offer["runs"] if r["table"] == run_table)
    assert _close(fastest, offer["fastest_ms"]) and _close(resize, run["resize_ms"]), offer
