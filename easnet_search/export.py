"""ONNX export of extracted sub-networks (BN folded, fixed input resolution)."""

from __future__ import annotations

import io
import logging
import os

import torch

from easnet_search.io import atomic_write_bytes
from easnet_search.stereo import check_resolution as _check_resolution
from easnet_search.subnet import EASNetSubnet

__all__ = ["export_onnx", "onnx_bytes", "subnet_onnx"]

log = logging.getLogger(__name__)
OPSET = 19  # DeformConv needs opset 19 (GridSample, the warp, 16)


def onnx_bytes(
    module: torch.nn.Module,
    inputs: tuple[torch.Tensor, ...],
    input_names: list[str] | None = None,
    output_names: list[str] | None = None,
) -> bytes:
    """ONNX bytes of ``module`` traced in fp32 at ``inputs``' shapes: the one exporter every backend and file uses."""
    buf = io.BytesIO()
    names = input_names or [f"input{i}" for i in range(len(inputs))]
    with torch.no_grad():
        torch.onnx.export(
            module.eval().float(),
            inputs,
            buf,
            input_names=names,
            output_names=output_names,
            opset_version=OPSET,
            dynamo=False,
        )
    return buf.getvalue()


def export_onnx(module: EASNetSubnet, path: str | os.PathLike[str], resolution: tuple[int, int] = (540, 960)) -> None:
    """Write ``module`` as an ONNX graph taking ``left``, ``right`` ``[1, 3, H, W]`` and giving ``disparity`` ``[1, H, W]``."""
    if not isinstance(module, EASNetSubnet):
        raise ValueError(
            f"export_onnx takes an extracted sub-network (EASNet.extract(arch)), got {type(module).__name__}"
        )
    h, w = _check_resolution(resolution)
    atomic_write_bytes(path, subnet_onnx(module, (h, w)))
    log.info("exported %s at %dx%d to %s", module.arch.summary(), h, w, path)


def subnet_onnx(module: EASNetSubnet, resolution: tuple[int, int], deform: str = "deformconv") -> bytes:
    """The deployed graph of ``module`` (BN folded) at ``resolution``: ``left``, ``right`` -> ``disparity``;
    ``deform`` is the deformable convolutions' form (``ops.deform_conv.EXPORT_FORMS``)."""
    from easnet_search.ops.deform_conv import export_form

    h, w = _check_resolution(resolution)
    x = torch.zeros(1, 3, h, w)
    with export_form(deform):
        return onnx_bytes(module.fuse(), (x, x), ["left", "right"], ["disparity"])
