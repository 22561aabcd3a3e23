"""A sub-network deployed for a camera: it takes the camera's pair, runs at its run resolution inside, and gives
the camera's disparity, the same in torch, in its safetensors, in ONNX and in OpenVINO IR."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from easnet_search.arch import Arch
from easnet_search.evaluate import predict_disparity
from easnet_search.subnet import EASNetSubnet, load_subnet
from easnet_search.supernet import EASNet

CAMERA = (144, 240)
RUN = (96, 160)


@pytest.fixture(scope="module")
def sub() -> EASNetSubnet:
    return EASNet.from_pretrained().eval().extract(Arch.preset("S"), None).eval()


@pytest.fixture(scope="module")
def pair() -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    return torch.randn(1, 3, *CAMERA, generator=gen), torch.randn(1, 3, *CAMERA, generator=gen)


@torch.no_grad()
def test_running_at_is_predict_disparity_at_that_resolution(sub: EASNetSubnet, pair: tuple) -> None:
    left, right = pair
    deployed = sub.running_at(RUN)
    out = deployed(left, right)
    assert out.shape == (1, *CAMERA)
    assert torch.equal(out, predict_disparity(sub, left, right, RUN))
    assert sub.run_resolution is None and deployed.features is sub.features  # a view sharing the weights
    assert torch.equal(deployed(*(resize_to(t, RUN) for t in pair)), sub(*(resize_to(t, RUN) for t in pair)))


def resize_to(t: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    return torch.nn.functional.interpolate(t, size=size, mode="bilinear", align_corners=False)


def test_train_mode_ignores_the_run_resolution(sub: EASNetSubnet) -> None:
    deployed = sub.running_at(RUN)
    deployed.train()
    try:
        with pytest.raises(ValueError, match="multiple of 48"):
            deployed(torch.zeros(1, 3, 100, 100), torch.zeros(1, 3, 100, 100))
    finally:
        deployed.eval()


@pytest.mark.parametrize("bad", [(10, 10), (96,), "96x160", (96.0, 160)])
def test_a_bad_run_resolution_is_refused(sub: EASNetSubnet, bad: object) -> None:
    with pytest.raises(ValueError, match="resolution"):
        sub.running_at(bad)  # type: ignore[arg-type]


@torch.no_grad()
def test_the_safetensors_carry_the_run_resolution_and_none_keeps_the_bytes(
    sub: EASNetSubnet, pair: tuple, tmp_path: Path
) -> None:
    sub.save(tmp_path / "plain.safetensors")
    sub.running_at(None).save(tmp_path / "again.safetensors")
    assert (tmp_path / "plain.safetensors").read_bytes() == (tmp_path / "again.safetensors").read_bytes()
    sub.running_at(RUN).save(tmp_path / "camera.safetensors")
    back = load_subnet(tmp_path / "camera.safetensors")
    assert back.run_resolution == RUN and load_subnet(tmp_path / "plain.safetensors").run_resolution is None
    assert '"run_resolution": "96x160"' in (tmp_path / "camera.json").read_text()
    assert torch.equal(back(*pair), predict_disparity(sub, *pair, RUN))


@pytest.mark.slow
def test_onnx_and_openvino_graphs_take_the_camera_pair(sub: EASNetSubnet, pair: tuple, tmp_path: Path) -> None:
    import onnxruntime as ort

    from easnet_search.export import subnet_onnx
    from easnet_search.openvino_ir import OpenVinoSubnet, compile_model, export_openvino, load_ir

    with torch.no_grad():
        reference = predict_disparity(sub.fuse(), *pair, RUN).numpy()
    graph = subnet_onnx(sub.running_at(RUN), CAMERA)
    session = ort.InferenceSession(graph, providers=["CPUExecutionProvider"])
    feeds = {"left": pair[0].numpy(), "right": pair[1].numpy()}
    out = session.run(None, feeds)[0]
    assert out.shape == (1, *CAMERA) and np.abs(out - reference).max() < 1e-3
    export_openvino(sub.running_at(RUN), tmp_path / "sub.xml", CAMERA)
    ir = OpenVinoSubnet(compile_model(load_ir(tmp_path / "sub.xml"), "float32"), sub.arch)
    assert np.abs(ir(*pair).numpy() - reference).max() < 1e-3
