"""Cost aggregation: six stacked adaptive-aggregation modules (intra- and cross-scale)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from easnet_search.layers.conv_bn import ConvBN, leaky
from easnet_search.ops.deform_conv import ModulatedDeformConv2d
from easnet_search.ops.disparity import resize

MAX_DISP = 192
#: disparity candidates of the cost volume at scales 1/3, 1/6, 1/12, 1/24
DISPARITIES: tuple[int, ...] = (64, 32, 16, 8)
NUM_AA_MODULES = 6
NUM_PLAIN_MODULES = 3  # the first three use a plain 3x3 conv, the last three a deformable one


class Bottleneck(nn.Module):
    """Intra-scale aggregation: 1x1 -> 3x3 (plain or deformable) -> 1x1, residual, ReLU."""

    def __init__(self, channels: int, deformable: bool) -> None:
        super().__init__()
        self.conv1 = ConvBN.make(channels, channels, 1, act=nn.ReLU(inplace=True))
        if deformable:
            conv = ModulatedDeformConv2d(channels, channels, 3, dilation=2, deform_groups=2)
            self.conv2 = ConvBN(conv, channels, nn.ReLU(inplace=True))
        else:
            self.conv2 = ConvBN.make(channels, channels, 3, act=nn.ReLU(inplace=True))
        self.conv3 = ConvBN.make(channels, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x + self.conv3(self.conv2(self.conv1(x)))).relu_()


def _fuse_path(i: int, j: int) -> nn.Module:
    """The cross-scale path from input scale ``j`` to output scale ``i`` (``i != j``)."""
    ci, cj = DISPARITIES[i], DISPARITIES[j]
    if j > i:  # coarser input: 1x1 conv, upsampled by the caller
        return ConvBN.make(cj, ci, 1)
    steps = [ConvBN.make(cj, cj, 3, stride=2, act=leaky()) for _ in range(i - j - 1)]
    steps.append(ConvBN.make(cj, ci, 3, stride=2))
    return nn.Sequential(*steps)


class AAModule(nn.Module):
    """One adaptive-aggregation module over ``num_scales`` cost volumes; runs as many as it is given."""

    def __init__(self, num_scales: int, deformable: bool) -> None:
        super().__init__()
        self.branches = nn.ModuleList(Bottleneck(DISPARITIES[s], deformable) for s in range(num_scales))
        self.fuse = nn.ModuleList(
            nn.ModuleList(nn.Identity() if i == j else _fuse_path(i, j) for j in range(num_scales))
            for i in range(num_scales)
        )

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        n = len(xs)
        xs = [self.branches[s](x) for s, x in enumerate(xs)]
        out = []
        for i in range(n):
            size = xs[i].shape[-2:]
            acc = self.fuse[i][0](xs[0])
            if acc.shape[-2:] != size:
                acc = resize(acc, size)
            for j in range(1, n):
                y = self.fuse[i][j](xs[j])
                if y.shape[-2:] != size:
                    y = resize(y, size)
                acc = acc + y
            # acc is a fresh sum here (n >= 2 always), so the activation may overwrite it
            out.append(F.leaky_relu(acc, 0.2, inplace=n > 1))
        return out


class Aggregation(nn.Module):
    """Six AA modules, then a 1x1 conv (with bias) per scale."""

    def __init__(self, num_scales: int = 4) -> None:
        super().__init__()
        self.num_scales = num_scales
        self.stages = nn.ModuleList(AAModule(num_scales, k >= NUM_PLAIN_MODULES) for k in range(NUM_AA_MODULES))
        self.heads = nn.ModuleList(nn.Conv2d(DISPARITIES[s], DISPARITIES[s], 1, bias=True) for s in range(num_scales))

    def forward(self, costs: list[torch.Tensor]) -> list[torch.Tensor]:
        if not 1 <= len(costs) <= self.num_scales:
            raise ValueError(f"aggregation holds {self.num_scales} scales, got {len(costs)} cost volumes")
        xs = costs
        for m in self.stages:
            xs = m(xs)
        return [self.heads[s](x) for s, x in enumerate(xs)]

    @torch.no_grad()
    def extract(self, num_scales: int) -> Aggregation:
        """A copy holding only the first ``num_scales`` branches and fusion paths."""
        sub = Aggregation(num_scales)
        own = self.state_dict()
        sub.load_state_dict({k: own[k] for k in sub.state_dict()})
        return sub
