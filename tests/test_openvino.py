"""OpenVINO: the exported graph (with ONNX DeformConv) read into OpenVINO, IR round trips, the profiling backend."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import openvino as ov
import pytest
import torch
from net_helpers import randomise_

from easnet_search import (
    Arch,
    EASNet,
    openvino_ir,
)
from easnet_search.cli import main, search_main
from easnet_search.export import onnx_bytes
from easnet_search.openvino_ir import export_openvino
from easnet_search.ops.deform_conv import EXPORT_FORMS, ModulatedDeformConv2d, export_form

pytestmark = pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning", "ignore::DeprecationWarning")
RES = (96, 96)


def _rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _run(model, *inputs: torch.Tensor, dtype: str = "float32") -> np.ndarray:  # noqa: ANN001
    compiled = openvino_ir.compile_model(model, dtype)
    return np.asarray(compiled([x.numpy() for x in inputs])[compiled.output(0)])


@pytest.mark.parametrize("form", EXPORT_FORMS)
@pytest.mark.parametrize("groups,bias,size", [(2, True, (12, 16)), (1, False, (9, 21)), (4, True, (5, 7))])
def test_deform_conv_matches_torch(groups: int, bias: bool, size: tuple[int, int], form: str) -> None:
    """Either export form in OpenVINO (ONNX DeformConv -> DeformableConvolution, or the columns' GridSample and
    MatMul) gives the torch layer's output, border taps included."""
    torch.manual_seed(groups)
    layer = ModulatedDeformConv2d(8, 6, kernel_size=3, dilation=2, deform_groups=groups, bias=bias).eval()
    with torch.no_grad():
        # offsets of several pixels send many taps outside the image, where corners must read as zero
        layer.offset_conv.weight.normal_(0.0, 0.5)
        layer.offset_conv.bias.copy_(2.0 * torch.randn_like(layer.offset_conv.bias))
    x = torch.randn(2, 8, *size)
    with torch.no_grad():
        expected = layer(x).numpy()
    with export_form(form):
        graph = onnx_bytes(layer, (x,))
    model = openvino_ir.read_onnx(graph)
    types = {op.get_type_name() for op in model.get_ops()}
    assert ("DeformableConvolution" in types) == (form == "deformconv") and ("GridSample" in types) == (
        form == "columns"
    )
    got = _run(model, x)
    assert got.shape == expected.shape
    assert _rel_l2(got, expected) < 1e-5


@pytest.fixture(scope="module")
def net() -> EASNet:
    torch.manual_seed(0)
    return randomise_(EASNet()).eval()


@pytest.mark.slow
@pytest.mark.parametrize(
    "arch",
    [Arch.preset("S"), Arch.sample(np.random.default_rng(3)).with_refinement(2)]
    + [Arch.preset("S").with_refinement(r) for r in (0, 1)],
    ids=["S", "sampled", "S-R0", "S-R1"],
)
def test_ir_round_trip_matches_torch(net: EASNet, tmp_path: Path, arch: Arch) -> None:
    """``export_openvino`` writes .xml + .bin that load back and compute the fused sub-network's disparity."""
    sub = net.extract(arch, recalibrate=None).eval()
    xml = tmp_path / "ir" / "sub.xml"
    xml.parent.mkdir()
    written = export_openvino(sub, xml, RES)
    assert written == [xml, xml.with_suffix(".bin")] and all(p.stat().st_size > 0 for p in written)
    assert sorted(p.name for p in xml.parent.iterdir()) == ["sub.bin", "sub.xml"]  # no temporary left behind
    g = torch.Generator().manual_seed(1)
    left, right = torch.randn(1, 3, *RES, generator=g), torch.randn(1, 3, *RES, generator=g)
    with torch.no_grad():
        expected = sub.fuse()(left, right).numpy()
    model = openvino_ir.load_ir(xml)
    got = _run(model, left, right)
    assert got.shape == (1, *RES)
    assert _rel_l2(got, expected) < 1e-4
    if "BF16" in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"):
        assert _rel_l2(_run(model, left, right, dtype="bfloat16"), expected) < 0.05


def test_export_openvino_refuses_other_suffixes_and_supernets(net: EASNet, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"NAME\.xml"):
        export_openvino(net.extract(Arch.preset("S"), recalibrate=None), tmp_path / "sub.onnx", RES)
    with pytest.raises(ValueError, match="extracted sub-network"):
        export_openvino(net, tmp_path / "sub.xml", RES)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="accepted"):
        openvino_ir.compile_model(None, "float16")
    assert not list(tmp_path.iterdir())


def test_backend_runs_a_module() -> None:
    """The profiling backend compiles once and runs the same request again and again."""
    from easnet_search.latency.backends import make_backend

    backend = make_backend("openvino", "cpu", "float32")
    layer = torch.nn.Conv2d(3, 4, 3, padding=1).eval()
    x = torch.randn(1, 3, 16, 16)
    run = backend.prepare(layer, (x,))
    first = np.asarray(run()[0])
    np.testing.assert_allclose(first, layer(x).detach().numpy(), rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(run()[0]), first)
    with pytest.raises(ValueError, match="accepted: cpu"):
        make_backend("openvino", "cuda", "float32")


@pytest.mark.slow
def test_cli_exports_openvino(net: EASNet, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``easnet export -o S.xml`` and ``easnet-search --export-openvino`` write IR that OpenVINO runs."""
    weights = tmp_path / "supernet.safetensors"
    net.save(weights)
    out = tmp_path / "s.xml"
    argv = ["export", "--arch", "S", "--resolution", "96x96", "-o", str(out), "--supernet", str(weights)]
    argv += ["--recalibrate", "0"]  # statistics do not matter to the export (tests/test_deploy.py covers them)
    assert main(argv) == 0
    assert "openvino" in capsys.readouterr().out and out.with_suffix(".bin").is_file()
    x = torch.zeros(1, 3, *RES)
    assert _run(openvino_ir.load_ir(out), x, x).shape == (1, *RES)
    found = tmp_path / "found.xml"
    # another supernet needs a predictor of its own: the shipped one, recorded as this file's (the ranking does not
    # matter to the export)
    from dataclasses import replace

    from easnet_search.io import sha256_file
    from easnet_search.search.predictor import AccuracyPredictor

    own = tmp_path / "predictor.json"
    replace(AccuracyPredictor.default(), supernet_sha256=sha256_file(weights)).save(own)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        argv = ["--budget", "600s", "--supernet", str(weights), "--export-openvino", str(found), "--recalibrate", "0"]
        argv += ["--predictor", str(own)]
        code = search_main(argv)
    assert code == 0 and found.is_file() and found.with_suffix(".bin").is_file()
    assert search_main(["--budget", "600s", "--export-openvino", str(tmp_path / "x.onnx")]) == 2
    assert "--export-openvino writes a .xml file" in capsys.readouterr().err


def test_the_int8_backend_quantizes_what_it_prepares() -> None:
    from easnet_search.latency.backends import make_backend

    backend = make_backend("openvino", "cpu", "int8")
    layer = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.ReLU(), torch.nn.Conv2d(8, 4, 1)).eval()
    x = torch.randn(1, 3, 16, 16)
    got = np.asarray(backend.prepare(layer, (x,))()[0])
    with torch.no_grad():
        expected = layer(x).numpy()
    assert got.shape == expected.shape and _rel_l2(got, expected) < 0.1  # 8 bits of the same function
    with pytest.raises(ValueError, match="accepted"):
        make_backend("openvino", "cpu", "int4")
    with pytest.raises(ValueError, match="columns"):
        make_backend("openvino", "cpu", "float32", deform="im2col")


def test_a_table_brings_back_the_graph_options_it_was_profiled_with() -> None:
    from easnet_search.latency.backends import table_backend

    meta = {"backend": "openvino", "device": "cpu", "dtype": "int8"}
    options = {"deform": "columns", "threads_hint": 3, "name": "openvino", "gone": 1}
    backend = table_backend({**meta, "backend_options": options})
    assert backend.dtype == "int8" and backend.deform == "columns" and backend.threads_hint == 0
    assert table_backend(meta, "float32").deform == "deformconv" and table_backend(meta, "float32").dtype == "float32"
    assert table_backend({"backend": "torch", "device": "cpu", "dtype": "float32", "backend_options": options})
    # an int8 table says which operation types it kept in float; one that does not gets the shipped recipe's
    from easnet_search.quantize import KEEP

    assert backend.keep == KEEP and "GroupConvolution" in KEEP
    kept = table_backend({**meta, "backend_options": {**options, "keep": ["Add"]}})
    assert kept.keep == ("Add",) and dataclasses.asdict(kept)["keep"] == ("Add",)
    assert table_backend(meta, "float32").keep is None  # nothing is quantized


def test_compiling_an_unquantized_graph_as_int8_is_refused() -> None:
    layer = torch.nn.Conv2d(3, 4, 3, padding=1).eval()
    with pytest.raises(ValueError, match="quantized first"):
        openvino_ir.compile_model(openvino_ir.read_onnx(onnx_bytes(layer, (torch.randn(1, 3, 8, 8),))), "int8")


@pytest.mark.slow
def test_cli_exports_an_int8_ir(net: EASNet, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``easnet export --precision int8`` writes a quantized IR that computes the f32 one's disparity to 8 bits."""
    weights = tmp_path / "supernet.safetensors"
    net.save(weights)
    argv = ["export", "--arch", "S", "--resolution", "48x96", "--supernet", str(weights), "--recalibrate", "0"]
    assert main([*argv, "-o", str(tmp_path / "s.xml"), "--precision", "int8"]) == 0
    assert "int8" in capsys.readouterr().out
    int8 = openvino_ir.load_ir(tmp_path / "s.xml")
    assert any(op.get_type_name() == "FakeQuantize" for op in int8.get_ops())
    x = torch.rand(1, 3, 48, 96)
    with torch.no_grad():
        expected = net.extract(Arch.preset("S"), recalibrate=None).eval()(x, x).numpy()
    got = _run(int8, x, x, dtype="int8")
    assert got.shape == expected.shape == (1, 48, 96) and np.isfinite(got).all()
    assert np.abs(got - expected).mean() < 0.1 * np.abs(expected).mean() + 0.5
    assert main([*argv, "-o", str(tmp_path / "s.onnx"), "--precision", "int8"]) == 2  # ONNX files are float32
    assert "OpenVINO IR precision" in capsys.readouterr().err
