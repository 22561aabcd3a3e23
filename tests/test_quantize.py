"""INT8 through NNCF: the recipe's plumbing on a small graph (the sub-network figures are BENCHMARKS.md's)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from easnet_search import openvino_ir
from easnet_search.export import onnx_bytes
from easnet_search.quantize import QuantizeRecipe, calibration_inputs, quantize_model

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


class _Pair(torch.nn.Module):
    """A stand-in with the sub-network's interface: two images in, one map out, convolutions and a residual."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.a = torch.nn.Conv2d(6, 16, 3, padding=1)
        self.b = torch.nn.Conv2d(16, 16, 3, padding=1)
        self.c = torch.nn.Conv2d(16, 1, 1)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.a(torch.cat([left, right], 1)))
        return self.c(h + torch.relu(self.b(h)))[:, 0]


def _model(res: tuple[int, int]):  # noqa: ANN202
    x = torch.zeros(1, 3, *res)
    return openvino_ir.read_onnx(onnx_bytes(_Pair().eval(), (x, x), ["left", "right"], ["disparity"]))


def test_calibration_inputs_are_the_recipes_scenes_at_the_graphs_size() -> None:
    inputs = calibration_inputs((48, 96), 3)
    assert len(inputs) == 3 and all(len(pair) == 2 for pair in inputs)
    assert all(a.shape == (1, 3, 48, 96) and a.dtype == np.float32 for pair in inputs for a in pair)
    again = calibration_inputs((48, 96), 3)
    assert all(np.array_equal(a, b) for p, q in zip(inputs, again) for a, b in zip(p, q))  # deterministic


def test_quantize_inserts_fake_quantize_and_stays_close() -> None:
    res = (48, 96)
    inputs = calibration_inputs(res, 4)
    report = quantize_model(_model(res), inputs, QuantizeRecipe(samples=4))
    assert report.fake_quantize_nodes > 0 and report.seconds > 0
    ref = openvino_ir.compile_model(_model(res))(inputs[0])
    got = openvino_ir.compile_model(report.model)(inputs[0])
    ref, got = (np.asarray(next(iter(r.values()))) for r in (ref, got))
    assert got.shape == ref.shape
    assert float(np.linalg.norm(got - ref) / np.linalg.norm(ref)) < 0.05  # 8 bits, not a different network


def test_kept_types_stay_unquantized() -> None:
    res = (48, 96)
    inputs = calibration_inputs(res, 2)
    report = quantize_model(_model(res), inputs, QuantizeRecipe(samples=2, keep_types=("Convolution",)))
    assert report.kept == {"Convolution": 3}
    for op in report.model.get_ops():
        if op.get_type_name() == "Convolution":  # no quantized input feeds a kept operation's data port
            assert op.input_value(0).get_node().get_type_name() != "FakeQuantize"


@pytest.mark.parametrize("bad", [{"samples": 0}, {"preset": "fastest"}])
def test_a_bad_recipe_is_refused(bad: dict) -> None:
    with pytest.raises(ValueError):
        QuantizeRecipe(**bad)
