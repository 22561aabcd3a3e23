"""One device lookup: the same device strings give the same table, or the same kind of error, through the
Python API, ``easnet-search`` and ``POST /subnet`` (all three ask ``TableCatalog.resolve``)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from service_fakes import FakeBuild, FakeSearch, wait_ready

from easnet_search.cli import search_main
from easnet_search.latency import ResolutionNotProfiled, TableCatalog, UnknownDevice, resolve_table
from easnet_search.service import Settings, create_app
from easnet_search.service.services import Services

BF16 = "cpu-xeon-2c-torch-bf16"
OPENVINO = "cpu-xeon-2c-openvino-bf16"
CASES = [  # (device, resolution, the table chosen or the error)
    (f"{BF16}-540x960", None, f"{BF16}-540x960"),
    (f"{BF16}-540x960", "270x480", f"{BF16}-270x480"),  # a name's sibling at another resolution
    (BF16, None, f"{BF16}-540x960"),  # a family: 540x960 first
    (BF16, "270x480", f"{BF16}-270x480"),
    ("cpu", None, f"{OPENVINO}-540x960"),  # a device: 540x960, validated, then the fastest backend
    ("cpu", "270x480", f"{OPENVINO}-270x480"),
    ("cpu-xeon-2c-onnxruntime-fp32", None, "cpu-xeon-2c-onnxruntime-fp32-540x960"),
    ("toaster", None, UnknownDevice),
    ("cuda", None, UnknownDevice),  # no CUDA table is shipped
    ("cpu", "123x456", ResolutionNotProfiled),
    ("cpu-xeon-2c-torch-fp32", "270x480", ResolutionNotProfiled),
]
IDS = [f"{d}@{r or 'default'}" for d, r, _ in CASES]
HTTP_STATUS = {UnknownDevice: 404, ResolutionNotProfiled: 422}


def _resolution(text: str | None) -> tuple[int, int] | None:
    return None if text is None else tuple(int(v) for v in text.split("x"))  # type: ignore[return-value]


@pytest.fixture(autouse=True)
def shipped_tables_only(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("EASNET_TABLES_DIR", raising=False)


@pytest.fixture(scope="module")
def http() -> Iterator[TestClient]:
    """The service on the shipped tables (the real catalog), with a fake search and build."""

    def loader(s: Settings) -> Services:
        catalog = TableCatalog()
        catalog.load()
        return Services(catalog=catalog, search=FakeSearch(), build=FakeBuild(), supernet_id="f" * 64, recalibrate=0)

    tmp = Path(__import__("tempfile").mkdtemp(prefix="easnet-lookup-"))
    app = create_app(Settings(data_dir=tmp, worker_threads=2, recalibrate=0), loader=loader)
    with TestClient(app) as client:
        wait_ready(client)
        yield client


@pytest.mark.parametrize(("device", "resolution", "expected"), CASES, ids=IDS)
def test_the_python_api(device: str, resolution: str | None, expected: object) -> None:
    if isinstance(expected, str):
        assert resolve_table(device, _resolution(resolution)).name == expected
    else:
        with pytest.raises(expected):  # type: ignore[call-overload]
            resolve_table(device, _resolution(resolution))


@pytest.mark.parametrize(("device", "resolution", "expected"), CASES, ids=IDS)
def test_easnet_search(device: str, resolution: str | None, expected: object, capsys: pytest.CaptureFixture) -> None:
    argv = ["--budget", "600s", "--device", device, "--json"] + (["--resolution", resolution] if resolution else [])
    code = search_main(argv)
    out, err = capsys.readouterr()
    if isinstance(expected, str):
        # the device names the family and the camera; the run resolution (the answer's table) is the search's
        # choice among that family's tables at or below the camera's
        got = json.loads(out)["device"]
        family, res = got.rsplit("-", 1)
        want_family, want_res = expected.rsplit("-", 1)
        h, w = map(int, res.split("x"))
        wh, ww = map(int, want_res.split("x"))
        assert code == 0 and family == want_family and h * w <= wh * ww, (got, err)
    else:
        assert code == 2 and out == "" and err.count("\n") == 1 and device in err, err
        assert expected is UnknownDevice or "available" in err or "profiled at" in err


@pytest.mark.parametrize(("device", "resolution", "expected"), CASES, ids=IDS)
def test_post_subnet(http: TestClient, device: str, resolution: str | None, expected: object) -> None:
    body = {"device": device, "latency_ms": 600_00.0, **({"resolution": resolution} if resolution else {})}
    r = http.post("/subnet", json=body)
    if isinstance(expected, str):
        assert r.status_code == 200 and r.json()["device"] == expected, r.text
    else:
        assert r.status_code == HTTP_STATUS[expected] and device in r.json()["detail"], r.text  # type: ignore[index]


def test_a_path_is_a_device_for_the_cli_and_the_api_but_not_over_http(http: TestClient) -> None:
    path = str(TableCatalog().get(f"{BF16}-270x480").path)
    assert resolve_table(path).name == f"{BF16}-270x480"
    assert search_main(["--budget", "600s", "--device", path, "--json"]) == 0
    r = http.post("/subnet", json={"device": path, "latency_ms": 1000.0})
    assert r.status_code == 404  # the server never opens a file a client names


def test_a_camera_larger_than_a_table_is_served_below_it_over_http(http: TestClient) -> None:
    """The default device for a 540x960 camera: a budget the 540x960 table cannot meet runs lower, resizes
    included; GET /devices says which budgets each family answers per camera."""
    r = http.post("/subnet", json={"device": "cpu", "latency_ms": 150.0})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["resolution"] == "540x960" and out["run_resolution"] in {"270x480", "360x640"}
    assert out["device"] == f"{OPENVINO}-{out['run_resolution']}" and 0 < out["resize_ms"] < out["predicted_latency_ms"]
    assert out["predicted_latency_ms"] <= 150.0
    families = {(f["family"], f["camera"]): f for f in http.get("/devices").json()["families"]}
    camera = families[(OPENVINO, "540x960")]
    assert [run["run_resolution"] for run in camera["runs"]] == ["270x480", "360x640", "540x960"]
    assert camera["fastest_ms"] == min(run["fastest_ms"] for run in camera["runs"]) < 150.0
    r = http.post("/subnet", json={"device": "cpu", "latency_ms": camera["fastest_ms"] * 0.9})
    assert r.status_code == 422 and r.json()["fastest_ms"] == pytest.approx(camera["fastest_ms"])
