"""Helpers shared by the network tests."""

import torch
from torch import nn

from easnet_search.ops.deform_conv import ModulatedDeformConv2d


def randomise_(net: nn.Module, seed: int = 0) -> nn.Module:
    """Non-trivial BN statistics, kernel transforms and deformable offsets, so that mistakes in extraction, folding and export show."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                n = m.num_features
                m.weight.copy_(1 + 0.1 * torch.randn(n, generator=g))
                m.bias.copy_(0.1 * torch.randn(n, generator=g))
                m.running_mean.copy_(0.1 * torch.randn(n, generator=g))
                m.running_var.copy_(0.5 + torch.rand(n, generator=g))
            elif isinstance(m, ModulatedDeformConv2d):
                m.offset_conv.weight.copy_(0.02 * torch.randn(m.offset_conv.weight.shape, generator=g))
                m.offset_conv.bias.copy_(0.3 * torch.randn(m.offset_conv.bias.shape, generator=g))
        for name, p in net.named_parameters():
            if "transform_" in name:
                p.copy_(torch.eye(p.size(0)) + 0.05 * torch.randn(p.shape, generator=g))
    return net
