"""Elastic inverted residual block: one set of weights serving every kernel size and expand ratio."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from easnet_search.arch import EXPAND_CHOICES, KERNEL_CHOICES
from easnet_search.layers.conv_bn import ConvBN, full_precision
from easnet_search.layers.mbconv import MBBlock, SqueezeExcite, middle_channels, se_channels

MAX_KERNEL = max(KERNEL_CHOICES)


def _bn(bn: nn.BatchNorm2d, x: torch.Tensor) -> torch.Tensor:
    """Batch norm over the first ``x.size(1)`` channels of ``bn`` (slices share its running buffers)."""
    n = x.size(1)
    use_batch_stats = bn.training or bn.running_mean is None
    return F.batch_norm(
        x,
        bn.running_mean[:n] if bn.running_mean is not None else None,
        bn.running_var[:n] if bn.running_var is not None else None,
        bn.weight[:n],
        bn.bias[:n],
        use_batch_stats,
        bn.momentum if bn.momentum is not None else 0.1,
        bn.eps,
    )


def _centre(w: torch.Tensor, k: int) -> torch.Tensor:
    start = (w.size(-1) - k) // 2
    return w[..., start : start + k, start : start + k]


class ElasticMBBlock(nn.Module):
    """Inverted residual block whose depthwise kernel (3/5/7) and middle width are chosen per call."""

    def __init__(self, cin: int, cout: int, stride: int, use_se: bool) -> None:
        super().__init__()
        self.cin, self.cout, self.stride = cin, cout, stride
        mid_max = self.mid_channels(max(EXPAND_CHOICES))
        self.expand = ConvBN.make(cin, mid_max, 1, act=nn.ReLU())
        self.dw = ConvBN.make(mid_max, mid_max, MAX_KERNEL, stride=stride, groups=mid_max, act=nn.ReLU())
        # Learned kernel transforms shared by all channels: 7x7 centre -> 5x5, 5x5 centre -> 3x3.
        self.transform_7to5 = nn.Parameter(torch.eye(25))
        self.transform_5to3 = nn.Parameter(torch.eye(9))
        self.se = SqueezeExcite(mid_max, se_channels(mid_max)) if use_se else None
        self.project = ConvBN.make(mid_max, cout, 1)
        self.residual = stride == 1 and cin == cout

    def mid_channels(self, expand: int) -> int:
        """Middle width used for expand ratio ``expand``."""
        return middle_channels(self.cin, expand)

    def depthwise_kernel(self, kernel: int, mid: int) -> torch.Tensor:
        """The ``[mid, 1, kernel, kernel]`` depthwise weight, transformed from the 7x7 one."""
        w = self.dw.conv.weight[:mid]
        if kernel == MAX_KERNEL:
            return w
        w5 = (_centre(w, 5).reshape(mid, 25) @ self.transform_7to5.t()).reshape(mid, 1, 5, 5)
        if kernel == 5:
            return w5
        return (_centre(w5, 3).reshape(mid, 9) @ self.transform_5to3.t()).reshape(mid, 1, 3, 3)

    def forward(self, x: torch.Tensor, kernel: int, expand: int) -> torch.Tensor:
        mid = self.mid_channels(expand)
        y = F.relu(_bn(self.expand.bn, F.conv2d(x, self.expand.conv.weight[:mid])), inplace=True)
        with full_precision(x):
            # depthwise convs stay fp32: their bf16 backward is several times slower on CPU
            w = self.depthwise_kernel(kernel, mid).float()
            y = F.relu(
                _bn(self.dw.bn, F.conv2d(y.float(), w, stride=self.stride, padding=kernel // 2, groups=mid)),
                inplace=True,
            )
        if self.se is not None:
            se_mid = se_channels(mid)
            s = y.mean((2, 3), keepdim=True)
            s = F.relu(F.conv2d(s, self.se.reduce.weight[:se_mid, :mid], self.se.reduce.bias[:se_mid]))
            s = F.conv2d(s, self.se.expand.weight[:mid, :se_mid], self.se.expand.bias[:mid])
            y = y * F.hardsigmoid(s)
        y = _bn(self.project.bn, F.conv2d(y, self.project.conv.weight[:, :mid]))
        return x + y if self.residual else y

    @torch.no_grad()
    def extract(self, kernel: int, expand: int) -> MBBlock:
        """A static block with only the weights of this (kernel, expand) choice, transforms baked in."""
        mid = self.mid_channels(expand)
        se_mid = se_channels(mid) if self.se is not None else None
        block = MBBlock(self.cin, mid, self.cout, kernel, self.stride, se_mid)
        block.expand.conv.weight.copy_(self.expand.conv.weight[:mid])
        block.dw.conv.weight.copy_(self.depthwise_kernel(kernel, mid))
        block.project.conv.weight.copy_(self.project.conv.weight[:, :mid])
        for src, dst in (
            (self.expand.bn, block.expand.bn),
            (self.dw.bn, block.dw.bn),
            (self.project.bn, block.project.bn),
        ):
            n = dst.num_features
            for name in ("weight", "bias", "running_mean", "running_var"):
                getattr(dst, name).copy_(getattr(src, name)[:n])
            dst.num_batches_tracked.copy_(src.num_batches_tracked)
        if self.se is not None and block.se is not None:
            block.se.reduce.weight.copy_(self.se.reduce.weight[:se_mid, :mid])
            block.se.reduce.bias.copy_(self.se.reduce.bias[:se_mid])
            block.se.expand.weight.copy_(self.se.expand.weight[:mid, :se_mid])
            block.se.expand.bias.copy_(self.se.expand.bias[:mid])
        return block

    @torch.no_grad()
    def sort_channels_(self) -> None:
        """Reorder middle (and SE) channels by importance so that narrower widths keep the strongest ones."""
        importance = self.project.conv.weight.abs().sum(dim=(0, 2, 3))
        order = torch.argsort(importance, descending=True)
        self.project.conv.weight.copy_(self.project.conv.weight[:, order])
        self.expand.conv.weight.copy_(self.expand.conv.weight[order])
        self.dw.conv.weight.copy_(self.dw.conv.weight[order])
        for bn in (self.expand.bn, self.dw.bn):
            for name in ("weight", "bias", "running_mean", "running_var"):
                t = getattr(bn, name)
                t.copy_(t[order])
        if self.se is not None:
            se: SqueezeExcite = self.se
            se.expand.weight.copy_(se.expand.weight[order])
            se.expand.bias.copy_(se.expand.bias[order])
            se.reduce.weight.copy_(se.reduce.weight[:, order])
            se_order = torch.argsort(se.expand.weight.abs().sum(dim=(0, 2, 3)), descending=True)
            se.expand.weight.copy_(se.expand.weight[:, se_order])
            se.reduce.weight.copy_(se.reduce.weight[se_order])
            se.reduce.bias.copy_(se.reduce.bias[se_order])
