"""Tiny stand-ins for a stereo network: a constant-disparity module, and its ONNX graph and OpenVINO IR files."""

from __future__ import annotations

from pathlib import Path

import torch

from easnet_search.export import onnx_bytes


class Const(torch.nn.Module):
    """A "network" answering ``value`` px everywhere, at the size it is given."""

    def __init__(self, value: float = 8.0) -> None:
        super().__init__()
        self.value = value

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return left[:, 0] * 0.0 + right[:, 0] * 0.0 + self.value


def const_onnx(path: Path, value: float = 4.0, size: tuple[int, int] = (48, 96)) -> Path:
    """``Const(value)`` exported as a fixed-size graph ``left``, ``right`` -> ``disparity``, as easnet export writes."""
    x = torch.zeros(1, 3, *size)
    path.write_bytes(onnx_bytes(Const(value), (x, x), ["left", "right"], ["disparity"]))
    return path


def const_ir(path: Path, value: float = 4.0, size: tuple[int, int] = (48, 96)) -> Path:
    """``Const(value)`` as an OpenVINO IR (``path`` .xml + .bin)."""
    from easnet_search.openvino_ir import read_onnx, save_ir

    onnx = const_onnx(path.with_suffix(".onnx"), value, size)
    save_ir(read_onnx(onnx), path)
    return path
