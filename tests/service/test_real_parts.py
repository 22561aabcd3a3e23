"""The service on its real parts: LatencyTable uploads, the real registry, and the real extract-and-export builder."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from conftest import TOKEN
from fastapi.testclient import TestClient
from service_fakes import fake_choice, leftovers, real_table_json, wait_ready

from easnet_search import Arch, EASNet, load_subnet, normalize_image
from easnet_search.latency import LatencyTable, TableCatalog
from easnet_search.search.find import SubnetChoice
from easnet_search.service import Settings, create_app
from easnet_search.service.builder import ARTIFACT_FORMAT, IR_XML_FILE, ONNX_FILE, SubnetBuilder, state_dict_sha256
from easnet_search.service.services import SearchAdapter, SearchFn, Services

pytestmark = pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning")
AUTH = {"Authorization": f"Bearer {TOKEN}"}


class SmallestSearch:
    """Always the smallest arch (preset S) with the table's predicted latency: keeps the one real export quick."""

    def __call__(self, table: LatencyTable, budget_ms: float) -> SubnetChoice:
        arch = Arch.preset("S")
        return fake_choice(table, arch, 2.0, table.predict(arch), 1, 1)


class CountingPredictor:
    """Predicted EPE falling with FLOPs (bigger is better), counting the archs it scored."""

    def __init__(self) -> None:
        self.scored = 0

    def predict(self, archs: list[Arch]) -> np.ndarray:
        from easnet_search.search.encoding import arch_flops

        self.scored += len(archs)
        return np.array([1e12 / arch_flops(a, (96, 192)) for a in archs])


def real_app(tmp_path: Path, net: EASNet | None = None, search: SearchFn | None = None) -> tuple[object, Settings]:
    settings = Settings(data_dir=tmp_path / "data", api_token=TOKEN, recalibrate=0, worker_threads=2, answer_wait_s=600)
    net = net if net is not None else EASNet().eval()

    def loader(s: Settings) -> Services:
        catalog = TableCatalog([], s.extra_tables_dirs, s.resolved_upload_dir)
        catalog.load()
        return Services(
            catalog=catalog,
            search=search if search is not None else SmallestSearch(),
            build=SubnetBuilder(net, s.recalibrate),
            supernet_id=state_dict_sha256(net),
            recalibrate=s.recalibrate,
        )

    return create_app(settings, loader=loader), settings


def test_real_latency_tables_upload_and_validate(tmp_path: Path) -> None:
    predictor = CountingPredictor()
    app, settings = real_app(tmp_path, search=SearchAdapter(predictor, seed=0))
    with TestClient(app) as client:
        wait_ready(client, allow_no_tables=True)
        doc = real_table_json()
        r = client.post("/devices/test-cpu-96x192/latency-table", json=doc, headers=AUTH)
        assert r.status_code == 201, r.text
        info = r.json()["device"]
        table = LatencyTable.load(settings.resolved_upload_dir / "test-cpu-96x192.json")
        assert table.name == "test-cpu-96x192" and table.to_json() == LatencyTable.from_json(doc).to_json()
        assert info["latency_ms"]["min"] == pytest.approx(table.fastest()[1])
        assert info["validation"]["kendall_tau"] == 0.8 and info["backend"] == "torch"
        broken = {**doc, "entries": dict(list(doc["entries"].items())[:10])}
        r = client.post("/devices/broken/latency-table", json=broken, headers=AUTH)
        assert r.status_code == 422 and "entries are missing" in r.json()["detail"]
        r = client.post("/devices/v2/latency-table", json={**doc, "version": 2}, headers=AUTH)
        assert r.status_code == 422 and "version" in r.json()["detail"]
        fastest = table.fastest()[1]
        r = client.post("/subnet", json={"device": "test-cpu-96x192", "latency_ms": fastest * 0.9})
        assert r.status_code == 422 and r.json()["fastest_ms"] == pytest.approx(fastest)
        assert r.json()["device"] == "test-cpu-96x192" and f"{fastest:.3f}" in r.json()["detail"]
        assert predictor.scored == 0  # the real search checks the budget before scoring anything
    assert leftovers(tmp_path / "data") == []


def test_the_real_search_adapter_answers_within_the_budget(tmp_path: Path) -> None:
    table = LatencyTable.from_json(real_table_json(), name="tiny")
    predictor = CountingPredictor()
    budget = (table.fastest()[1] + table.slowest()[1]) / 2
    choice = SearchAdapter(predictor, seed=0)(table, budget)
    assert choice.predicted_latency_ms <= budget and choice.table_name == "tiny" and predictor.scored > 0
    assert choice.predicted_latency_ms == pytest.approx(table.predict(choice.arch))


@pytest.mark.slow
def test_real_build_downloads_load_and_run(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = EASNet().eval()
    app, settings = real_app(tmp_path, net)
    LatencyTable.from_json(real_table_json(), name="tiny").save(settings.resolved_upload_dir / "tiny.json")
    with TestClient(app) as client:
        wait_ready(client)
        out = client.post("/subnet", json={"device": "tiny", "latency_ms": 1000}).json()
        assert out["resolution"] == "96x192" and Arch.from_json(out["arch"]) == Arch.preset("S")
        weights = client.get(out["weights_url"])
        onnx_file = client.get(out["onnx_url"])
    for r, kind in ((weights, "weights"), (onnx_file, "onnx")):
        assert r.status_code == 200 and hashlib.sha256(r.content).hexdigest() == out["sha256"][kind]
    (tmp_path / "s.safetensors").write_bytes(weights.content)
    sub = load_subnet(tmp_path / "s.safetensors")
    g = torch.Generator().manual_seed(1)
    left = normalize_image(torch.rand(1, 3, 96, 192, generator=g))
    right = normalize_image(torch.rand(1, 3, 96, 192, generator=g))
    with torch.no_grad():
        expected = net.extract(Arch.preset("S"), recalibrate=None).eval()(left, right)
        got = sub(left, right)
    torch.testing.assert_close(got, expected)
    session = ort.InferenceSession(onnx_file.content, providers=["CPUExecutionProvider"])
    (disp,) = session.run(None, {"left": left.numpy(), "right": right.numpy()})
    assert disp.shape == (1, 96, 192) and np.isfinite(disp).all()
    np.testing.assert_allclose(disp, expected.numpy(), rtol=1e-3, atol=1e-2)


def test_the_search_adapter_answers_from_a_built_front_without_scoring(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "search"))
    from search_fakes import linear_predictor

    from easnet_search.search.find import find_subnet

    table = LatencyTable.from_json(real_table_json(), name="tiny")
    predictor = linear_predictor()
    adapter = SearchAdapter(predictor, seed=0, fronts_dir=tmp_path / "fronts")
    assert not adapter.looks_up([table])  # no front yet: a budget would be searched
    assert adapter.build_missing_fronts([table]) == 1 and adapter.build_missing_fronts([table]) == 0
    assert adapter.looks_up([table])  # the front in memory: the service may answer on its event loop
    assert not SearchAdapter(predictor, seed=1, fronts_dir=tmp_path / "fronts").looks_up([table])  # seeds search
    assert list((tmp_path / "fronts").glob("tiny-*.json"))
    scored: list[int] = []
    real_predict = type(predictor).predict
    monkeypatch.setattr(
        type(predictor), "predict", lambda self, archs: scored.append(len(archs)) or real_predict(self, archs)
    )
    lo, hi = table.fastest()[1], table.slowest()[1]
    for budget in np.linspace(lo * 1.01, hi, 12):
        choice = adapter(table, float(budget))
        assert choice.predicted_latency_ms <= budget and choice.table_name == "tiny"
    assert scored == []  # every budget answered by lookup
    monkeypatch.undo()
    searched, _ = find_subnet(table, float(hi * 0.5), predictor)
    looked = adapter(table, float(hi * 0.5))
    assert looked.predicted_epe <= searched.predicted_epe + 0.05


@pytest.mark.slow
def test_the_builder_writes_an_openvino_ir_that_answers_as_the_onnx_graph(tmp_path: Path) -> None:
    from easnet_search import openvino_ir

    torch.manual_seed(0)
    SubnetBuilder(EASNet().eval(), recalibrate=0)(Arch.preset("S"), (96, 192), tmp_path, openvino="float32:deformconv")
    assert (tmp_path / "model.bin").stat().st_size > 0
    g = torch.Generator().manual_seed(1)
    left = normalize_image(torch.rand(1, 3, 96, 192, generator=g)).numpy()
    right = normalize_image(torch.rand(1, 3, 96, 192, generator=g)).numpy()
    session = ort.InferenceSession(str(tmp_path / ONNX_FILE), providers=["CPUExecutionProvider"])
    (expected,) = session.run(None, {"left": left, "right": right})
    compiled = openvino_ir.compile_model(openvino_ir.load_ir(tmp_path / IR_XML_FILE), "float32")
    got = next(iter(compiled({"left": left, "right": right}).values()))
    assert got.shape == expected.shape
    assert float(np.abs(got - expected).max()) < 1e-2 * max(1.0, float(np.abs(expected).max()))


def test_an_int8_or_columns_table_gets_its_own_ir_variant_and_key() -> None:
    from types import SimpleNamespace

    from easnet_search.service.answers import artifact_key, wants_openvino_ir

    def entry(meta: dict) -> SimpleNamespace:
        return SimpleNamespace(table=SimpleNamespace(meta=meta))

    bf16 = {"backend": "openvino", "dtype": "bfloat16", "backend_options": {"threads_hint": 0}}
    assert wants_openvino_ir(entry(bf16)) == "float32:deformconv"  # bf16 is chosen when the IR is compiled
    int8 = {"backend": "openvino", "dtype": "int8", "backend_options": {"deform": "columns"}}
    assert wants_openvino_ir(entry(int8)) == "int8:columns:Add+GroupConvolution"  # no keep said: the shipped set
    int8["backend_options"]["keep"] = ["Add"]  # quantized as the table was profiled
    assert wants_openvino_ir(entry(int8)) == "int8:columns:Add"
    assert wants_openvino_ir(entry({"backend": "torch", "dtype": "float32"})) is None
    args = (Arch.preset("S"), "sha", (96, 192), 8)
    plain, default, quantized = (artifact_key(*args, None, v) for v in (None, "float32:deformconv", "int8:columns"))
    assert len({plain, default, quantized}) == 3
    # the default variant keeps the key entries had before variants existed
    old = f"{ARTIFACT_FORMAT}|{Arch.preset('S').id}|sha|96x192|recalibrate=8|openvino-ir"
    assert default == hashlib.sha256(old.encode()).hexdigest()[:24]
    # the builds' thread count decides the weights' last bits, so it is in the key when the service knows it
    assert artifact_key(*args, threads=2) != artifact_key(*args, threads=1) != artifact_key(*args)


@pytest.mark.parametrize(
    ("variant", "expected"),
    [
        ("int8:columns:Add+GroupConvolution", ("int8", "columns", ("Add", "GroupConvolution"))),
        ("int8:deformconv:", ("int8", "deformconv", ())),  # everything quantized
        ("int8:deformconv", ("int8", "deformconv", None)),  # a variant from before kept types: the shipped set
    ],
)
def test_the_builder_quantizes_an_int8_variant_as_it_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, variant: str, expected: tuple
) -> None:
    from easnet_search import openvino_ir

    made: list[tuple] = []
    monkeypatch.setattr(openvino_ir, "subnet_model", lambda sub, res, *args: made.append(args) or "model")
    monkeypatch.setattr(
        openvino_ir,
        "save_ir",
        lambda model, path: made.append((model, Path(path).name)) or (Path(path), Path(path).with_suffix(".bin")),
    )
    SubnetBuilder(EASNet().eval(), recalibrate=0)(Arch.preset("S"), (96, 192), tmp_path, openvino=variant)
    assert made == [expected, ("model", IR_XML_FILE)]
