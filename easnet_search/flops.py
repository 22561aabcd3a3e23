"""Parameter and FLOP counts of a network, read off one forward pass at a given resolution."""

from __future__ import annotations

import torch
from torch import nn

from easnet_search.modules.aggregation import DISPARITIES
from easnet_search.ops.deform_conv import ModulatedDeformConv2d
from easnet_search.stereo import StereoNet, padded_size


def _conv_macs(module: nn.Module, out: torch.Tensor) -> int:
    weight = module.weight
    # weight [O, C/groups, kh, kw]: every output element costs C/groups * kh * kw multiply-adds
    return out.numel() * weight[0].numel()


def count_flops(net: StereoNet, resolution: tuple[int, int], forward_kwargs: dict | None = None) -> int:
    """FLOPs (2 x multiply-adds) of convolutions and correlation for one pair at ``resolution`` (padded to 48).

    Counted with hooks on the real modules on the ``meta`` device, so no arithmetic runs; batch norm,
    activations, softmax and resizing are not counted (the usual convention).
    """
    h, w = padded_size(resolution)
    total = 0

    def hook(module: nn.Module, _inp: tuple, out: torch.Tensor) -> None:
        nonlocal total
        total += _conv_macs(module, out)

    meta = _to_meta(net)
    handles = [
        m.register_forward_hook(hook) for m in meta.modules() if isinstance(m, (nn.Conv2d, ModulatedDeformConv2d))
    ]
    try:
        with torch.no_grad():
            x = torch.zeros(1, 3, h, w, device="meta")
            trace = meta.trace(x, x, **(forward_kwargs or {}))
    finally:
        for handle in handles:
            handle.remove()
    for s, f in enumerate(trace.features):
        _, c, fh, fw = f.shape
        total += c * DISPARITIES[s] * fh * fw
    return 2 * total


def _to_meta(net: nn.Module) -> nn.Module:
    import copy

    clone = copy.deepcopy(net)
    return clone.to("meta").eval()
