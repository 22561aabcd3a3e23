"""Every kind of model behind one call: arch text, sub.json, a module, ONNX and OpenVINO IR files, and their errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from runner_fakes import Const, const_ir, const_onnx

from easnet_search import Arch, EASNet
from easnet_search.runners import StereoRunner, load_runner, runner_label

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # the legacy ONNX exporter's notice


@pytest.fixture(scope="module")
def supernet() -> EASNet:
    return EASNet()  # random weights: these tests check plumbing, not accuracy


def test_labels() -> None:
    assert runner_label(Arch.preset("M")) == "EASNet-M"
    arch = Arch.sample(np.random.default_rng(3))
    assert runner_label(arch) == f"EASNet {arch.id[:8]}"


@pytest.mark.parametrize("how", ["preset", "arch", "json-text", "sub.json"])
def test_an_arch_however_named_is_extracted(tmp_path: Path, supernet: EASNet, how: str) -> None:
    arch = Arch.preset("S")
    path = tmp_path / "sub.json"
    path.write_text(json.dumps({"arch": arch.to_json()}))
    model = {"preset": "s", "arch": arch, "json-text": json.dumps(arch.to_json()), "sub.json": str(path)}[how]
    runner = load_runner(model, supernet, recalibrate=None)
    assert runner.kind == "torch" and runner.arch == arch and runner.name == "EASNet-S" and runner.fixed is None
    x = torch.zeros(1, 3, 50, 100)
    assert runner.predict(x, x, (48, 96)).shape == (1, 50, 100)


def test_the_supernet_may_be_a_loader(supernet: EASNet) -> None:
    calls = []

    def load() -> EASNet:
        calls.append(1)
        return supernet

    assert load_runner("S", load, recalibrate=None).arch == Arch.preset("S") and calls == [1]


def test_a_module_runs_at_the_resolution_and_comes_back_rescaled() -> None:
    runner = load_runner(Const(4.0))
    assert runner.name == "Const" and runner.arch is None
    x = torch.zeros(1, 3, 48, 192)
    assert torch.allclose(runner.predict(x, x, (48, 96)), torch.full((1, 48, 192), 8.0))
    assert torch.allclose(runner.predict(x, x), torch.full((1, 48, 192), 4.0))
    assert load_runner(runner) is runner


@pytest.mark.parametrize("kind", ["onnx", "openvino"])
def test_an_exported_graph_runs_at_its_fixed_size(tmp_path: Path, kind: str) -> None:
    path = const_onnx(tmp_path / "c.onnx") if kind == "onnx" else const_ir(tmp_path / "c.xml")
    runner = load_runner(str(path))
    assert isinstance(runner, StereoRunner) and runner.kind == kind and runner.fixed == (48, 96)
    assert runner.name == path.name
    x = torch.zeros(1, 3, 96, 288)  # 3x the graph's width: the 4 px answer comes back as 12 px
    out = runner.predict(x, x, None)
    assert out.shape == (1, 96, 288) and torch.allclose(out, torch.full_like(out, 12.0))


def test_model_file_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no such model file"):
        load_runner(str(tmp_path / "gone.onnx"))
    (tmp_path / "junk.onnx").write_bytes(b"not a graph")
    with pytest.raises(ValueError, match="junk.onnx: cannot load the ONNX graph"):
        load_runner(str(tmp_path / "junk.onnx"))
    xml = const_ir(tmp_path / "c.xml")
    xml.with_suffix(".bin").unlink()
    with pytest.raises(FileNotFoundError, match=r"c\.bin"):
        load_runner(str(xml))


def test_a_graph_of_dynamic_size_is_refused(tmp_path: Path) -> None:
    x = torch.zeros(1, 3, 48, 96)
    buf = tmp_path / "dyn.onnx"
    torch.onnx.export(
        Const(),
        (x, x),
        str(buf),
        input_names=["left", "right"],
        dynamic_axes={"left": {2: "h", 3: "w"}, "right": {2: "h", 3: "w"}},
        opset_version=19,
        dynamo=False,
    )
    with pytest.raises(ValueError, match="fixed shape"):
        load_runner(str(buf))


def test_text_that_is_nothing_known_names_the_model_files() -> None:
    with pytest.raises(ValueError, match=r"nor a model file \(\.onnx, \.xml, \.safetensors\)"):
        load_runner("not-an-arch")


def test_saved_weights_load_as_a_torch_runner(tmp_path: Path, supernet: EASNet) -> None:
    supernet.extract(Arch.preset("S"), None).save(tmp_path / "s.safetensors")
    runner = load_runner(str(tmp_path / "s.safetensors"))
    assert runner.kind == "torch" and runner.arch == Arch.preset("S") and runner.name == "EASNet-S"
