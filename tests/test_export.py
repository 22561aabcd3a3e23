"""ONNX export of extracted sub-networks, checked against PyTorch with onnxruntime."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from net_helpers import randomise_
from torch import nn

from easnet_search import Arch, EASNet, EASNetSubnet, normalize_image
from easnet_search.export import export_onnx
from easnet_search.stereo import parse_resolution

pytestmark = pytest.mark.filterwarnings("ignore::torch.jit.TracerWarning", "ignore:Constant folding:UserWarning")


def _sampled_small() -> Arch:
    """The first seeded sample with at most three scales (keeps the export quick)."""
    rng = np.random.default_rng(7)
    while True:
        arch = Arch.sample(rng)
        if arch.s <= 3:
            return arch


SAMPLED = _sampled_small()
CASES = {
    "S-96x144": (Arch.preset("S"), (96, 144)),
    "sampled-96x144": (SAMPLED, (96, 144)),
    "S-100x150": (Arch.preset("S"), (100, 150)),
    "S-R0-96x144": (Arch.preset("S").with_refinement(0), (96, 144)),
    "S-R1-100x150": (Arch.preset("S").with_refinement(1), (100, 150)),
}


def images(h: int, w: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    base = torch.rand(1, 3, h, w + 8, generator=g)
    left = base[..., 8:].contiguous()
    right = (base[..., :-8] * 0.9 + 0.1 * torch.rand(1, 3, h, w, generator=g)).contiguous()
    return normalize_image(left), normalize_image(right)


@pytest.fixture(scope="module")
def net() -> EASNet:
    torch.manual_seed(0)
    return randomise_(EASNet()).eval()


@pytest.fixture(scope="module")
def exported(net: EASNet, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[EASNetSubnet, Path]]:
    """Each case exported once; the tests below share the files."""
    folder = tmp_path_factory.mktemp("onnx")
    out = {}
    for name, (arch, res) in CASES.items():
        sub = net.extract(arch, recalibrate=None)
        path = folder / f"{name}.onnx"
        export_onnx(sub, path, resolution=res)
        out[name] = (sub, path)
    return out


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.slow
def test_onnx_matches_pytorch(exported: dict, case: str) -> None:
    sub, path = exported[case]
    _, (h, w) = CASES[case]
    assert path.is_file() and path.stat().st_size > 0
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    inputs = session.get_inputs()
    assert [i.name for i in inputs] == ["left", "right"]
    for i in inputs:
        assert list(i.shape) == [1, 3, h, w]
    assert [o.name for o in session.get_outputs()] == ["disparity"]
    assert list(session.get_outputs()[0].shape) == [1, h, w]

    left, right = images(h, w, seed=1)
    with torch.no_grad():
        want = sub.eval()(left, right).numpy()
    (got,) = session.run(["disparity"], {"left": left.numpy(), "right": right.numpy()})
    assert got.shape == want.shape == (1, h, w)
    assert np.linalg.norm(want) > 0
    rel = np.linalg.norm(got.astype(np.float64) - want) / np.linalg.norm(want)
    assert rel < 1e-3, rel


@pytest.mark.slow
def test_onnx_model_is_valid(exported: dict) -> None:
    _, path = exported["S-96x144"]
    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    assert [i.name for i in model.graph.input] == ["left", "right"]
    assert [o.name for o in model.graph.output] == ["disparity"]
    # BN is folded before export
    assert not any(node.op_type == "BatchNormalization" for node in model.graph.node)


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_graph_has_no_control_flow(exported: dict, case: str) -> None:
    # a fixed-size graph needs no If on run-time shapes; NNCF quantizes each If body as a graph of its own
    # (squeeze(1) exported as one cost a third of EASNet-S's INT8 quantization time)
    _, path = exported[case]
    assert [n.name for n in onnx.load(str(path)).graph.node if n.op_type in ("If", "Loop")] == []


@pytest.mark.slow
def test_export_leaves_module_unchanged(exported: dict) -> None:
    sub, _ = exported["S-96x144"]
    assert any(isinstance(m, nn.BatchNorm2d) for m in sub.modules())


@pytest.mark.parametrize(
    "resolution",
    [(47, 96), (96, 40), (0, 0), (-96, 144), (96,), (96, 144, 3), "96x144", (96.0, 144), (True, 96), None, [96, None]],
)
def test_bad_resolution_raises(net: EASNet, tmp_path: Path, resolution: object) -> None:
    path = tmp_path / "bad.onnx"
    with pytest.raises(ValueError):
        export_onnx(net.extract(Arch.preset("S"), recalibrate=None), path, resolution=resolution)  # type: ignore[arg-type]
    assert not path.exists()


def test_export_requires_extracted_subnet(net: EASNet, tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        export_onnx(net, tmp_path / "supernet.onnx", resolution=(96, 144))  # type: ignore[arg-type]


@pytest.mark.parametrize(("text", "expected"), [("540x960", (540, 960)), ("96x144", (96, 144)), ("48X48", (48, 48))])
def test_parse_resolution(text: str, expected: tuple[int, int]) -> None:
    assert parse_resolution(text) == expected
    assert all(type(v) is int for v in parse_resolution(text))


@pytest.mark.parametrize(
    "text",
    ["", "540", "540x", "x960", "540x960x3", "-540x960", "540x-960", "54.0x960", "abc", "axb", "10x10", "540,960"],
)
def test_parse_resolution_rejects(text: str) -> None:
    with pytest.raises(ValueError):
        parse_resolution(text)
