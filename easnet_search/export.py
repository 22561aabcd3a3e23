"""ONNX export of extracted sub-networks (BN folded, fixed input resolution)."""

from __future__ import annotations

import io
import logging
import os

import torch

from easnet_search.io import atomic_write_bytes
from easnet_search.subnet import EASNetSubnet

log = logging.getLogger(__name__)
OPSET = 17  # GridSample (deformable conv, warp) needs opset 16 or newer


def export_onnx(module: EASNetSubnet, path: str | os.PathLike[str], resolution: tuple[int, int] = (540, 960)) -> None:
    """Write ``module`` as an ONNX graph taking ``left``, ``right`` ``[1, 3, H, W]`` and giving ``disparity`` ``[1, H, W]``."""
    if not isinstance(module, EASNetSubnet):
        raise ValueError(
            f"export_onnx takes an extracted sub-network (EASNet.extract(arch)), got {type(module).__name__}"
        )
    h, w = _check_resolution(resolution)
    fused = module.fuse().float().eval()
    x = torch.zeros(1, 3, h, w)
    buf = io.BytesIO()
    with torch.no_grad():
        torch.onnx.export(
            fused,
            (x, x),
            buf,
            input_names=["left", "right"],
            output_names=["disparity"],
            opset_version=OPSET,
            dynamo=False,
        )
    atomic_write_bytes(path, buf.getvalue())
    log.info("exported %s at %dx%d to %s", module.arch.summary(), h, w, path)


def _check_resolution(resolution: object) -> tuple[int, int]:
    if (
        not isinstance(resolution, (tuple, list))
        or len(resolution) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in resolution)
    ):
        raise ValueError(f"resolution must be a pair of ints (H, W), got {resolution!r}")
    h, w = resolution
    if h < 48 or w < 48:
        raise ValueError(f"resolution must be at least 48x48, got {h}x{w}")
    return h, w


def parse_resolution(text: str) -> tuple[int, int]:
    """``"540x960"`` -> ``(540, 960)``; anything else is a ``ValueError`` naming the accepted form."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"resolution {text!r} is not of the form HxW, e.g. 540x960")
    return _check_resolution((int(parts[0]), int(parts[1])))
