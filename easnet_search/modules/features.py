"""Feature pyramid: four units of inverted residual blocks giving 1/3, 1/6, 1/12 and 1/24 features."""

from __future__ import annotations

import torch
from torch import nn

from easnet_search.arch import BLOCKS_PER_UNIT, NUM_UNITS, Arch
from easnet_search.layers.elastic_mbconv import ElasticMBBlock
from easnet_search.layers.mbconv import MBBlock

UNIT_CHANNELS: tuple[int, ...] = (24, 32, 64, 128)
UNIT_STRIDES: tuple[int, ...] = (3, 2, 2, 2)
UNIT_SE: tuple[bool, ...] = (False, True, False, True)
IN_CHANNELS = 3


def block_io(unit: int, position: int) -> tuple[int, int, int, bool]:
    """(input channels, output channels, stride, SE) of block ``position`` of ``unit``."""
    cin = (IN_CHANNELS if unit == 0 else UNIT_CHANNELS[unit - 1]) if position == 0 else UNIT_CHANNELS[unit]
    stride = UNIT_STRIDES[unit] if position == 0 else 1
    return cin, UNIT_CHANNELS[unit], stride, UNIT_SE[unit]


class ElasticFeatures(nn.Module):
    """The supernet's feature pyramid; the sub-network is chosen per call."""

    def __init__(self) -> None:
        super().__init__()
        self.units = nn.ModuleList(
            nn.ModuleList(ElasticMBBlock(*block_io(u, p)) for p in range(BLOCKS_PER_UNIT)) for u in range(NUM_UNITS)
        )

    def forward(self, x: torch.Tensor, arch: Arch) -> list[torch.Tensor]:
        feats = []
        for u, p, i in arch.blocks():
            x = self.units[u][p](x, arch.ks[i], arch.e[i])
            if p == arch.d[u] - 1:  # a unit's output is its last running block's
                feats.append(x)
        return feats

    def extract(self, arch: Arch) -> Features:
        """Static copy of the blocks ``arch`` runs."""
        units: list[list[MBBlock]] = [[] for _ in range(arch.s)]
        for u, p, i in arch.blocks():
            units[u].append(self.units[u][p].extract(arch.ks[i], arch.e[i]))
        return Features(units)

    @torch.no_grad()
    def sort_channels_(self) -> None:
        """Sort every block's middle channels by importance (before width shrinking)."""
        for unit in self.units:
            for block in unit:
                block.sort_channels_()


class Features(nn.Module):
    """A static feature pyramid of S units, each a plain sequence of blocks."""

    def __init__(self, units: list[list[MBBlock]]) -> None:
        super().__init__()
        self.units = nn.ModuleList(nn.Sequential(*blocks) for blocks in units)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = []
        for unit in self.units:
            x = unit(x)
            feats.append(x)
        return feats
