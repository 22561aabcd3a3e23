"""Static MobileNetV3-style inverted residual block, as held by an extracted sub-network."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from easnet_search.arch import make_divisible
from easnet_search.layers.conv_bn import ConvBN


def middle_channels(cin: int, expand: int) -> int:
    """Middle width of a block with ``cin`` inputs and expand ratio ``expand``."""
    return make_divisible(round(cin * expand), 8)


def se_channels(mid: int) -> int:
    """Squeeze-excitation width for a block of middle width ``mid``."""
    return make_divisible(mid // 4, 8)


class SqueezeExcite(nn.Module):
    """Global pool -> 1x1 reduce (bias) -> ReLU -> 1x1 expand (bias) -> hard-sigmoid gate."""

    def __init__(self, channels: int, mid: int) -> None:
        super().__init__()
        self.reduce = nn.Conv2d(channels, mid, 1, bias=True)
        self.expand = nn.Conv2d(mid, channels, 1, bias=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = x.mean((2, 3), keepdim=True)
        y = F.relu(self.reduce(y))
        return x * F.hardsigmoid(self.expand(y))


class MBBlock(nn.Module):
    """1x1 expand -> KxK depthwise (stride) -> optional SE -> 1x1 project, residual when shapes allow."""

    def __init__(self, cin: int, mid: int, cout: int, kernel: int, stride: int, se_mid: int | None) -> None:
        super().__init__()
        self.expand = ConvBN.make(cin, mid, 1, act=nn.ReLU(inplace=True))
        self.dw = ConvBN.make(mid, mid, kernel, stride=stride, groups=mid, act=nn.ReLU(inplace=True), fp32=True)
        self.se = SqueezeExcite(mid, se_mid) if se_mid is not None else None
        self.project = ConvBN.make(mid, cout, 1)
        self.residual = stride == 1 and cin == cout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.dw(self.expand(x))
        if self.se is not None:
            y = self.se(y)
        y = self.project(y)
        return x + y if self.residual else y
