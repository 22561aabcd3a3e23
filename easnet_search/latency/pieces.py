"""The operations a latency table times, each as a module with example inputs of its deployed shape.

Each piece is cut from a sub-network extracted from the supernet (BN folded), so timing a piece runs the same
kernels on the same shapes as the deployed network; only the inputs are random.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch
from torch import nn

from easnet_search.arch import EXPAND_CHOICES, KERNEL_CHOICES, NUM_UNITS, SCALE_CHOICES
from easnet_search.latency.keys import REFINE_KEYS, aggregation_key, block_key, cost_key, regress_key
from easnet_search.layers.conv_bn import fuse_bn_
from easnet_search.modules.aggregation import DISPARITIES, Aggregation
from easnet_search.modules.features import IN_CHANNELS, UNIT_CHANNELS, UNIT_STRIDES
from easnet_search.modules.refinement import Refinement
from easnet_search.ops.cost_volume import correlation_volume
from easnet_search.ops.disparity import resize, soft_argmax
from easnet_search.stereo import padded_size
from easnet_search.supernet import EASNet


@dataclass(frozen=True)
class Piece:
    """One timed operation: ``module(*inputs)`` as the deployed network runs it."""

    key: str
    module: nn.Module
    inputs: tuple[torch.Tensor, ...]


class CostVolume(nn.Module):
    """The correlation cost volume at one scale, as a module (so it can be exported and timed alone)."""

    def __init__(self, max_disp: int) -> None:
        super().__init__()
        self.max_disp = max_disp

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        return correlation_volume(left, right, self.max_disp)


class Regression(nn.Module):
    """Soft-argmax disparity regression, as a module."""

    def forward(self, volume: torch.Tensor) -> torch.Tensor:
        return soft_argmax(volume)


class AggregationPiece(nn.Module):
    """The aggregation over S cost volumes passed as separate inputs (ONNX graphs take no lists)."""

    def __init__(self, aggregation: Aggregation) -> None:
        super().__init__()
        self.aggregation = aggregation

    def forward(self, *costs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(self.aggregation(list(costs)))


class RefinePiece(nn.Module):
    """One refinement module with the image resizing it needs (the half-resolution one resizes both views)."""

    def __init__(self, refinement: Refinement, half: bool) -> None:
        super().__init__()
        self.refinement = refinement
        self.half = half

    def forward(self, disp: torch.Tensor, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        if self.half:
            size = (left.size(-2) // 2, left.size(-1) // 2)
            left, right = resize(left, size), resize(right, size)
        return self.refinement(disp, left, right)


def scale_size(resolution: tuple[int, int], unit: int) -> tuple[int, int]:
    """Spatial size of unit ``unit``'s features (1/3, 1/6, 1/12, 1/24 of the padded input)."""
    h, w = padded_size(resolution)
    f = UNIT_STRIDES[0] * 2**unit
    return h // f, w // f


def _randn(gen: torch.Generator, *shape: int) -> torch.Tensor:
    return torch.randn(*shape, generator=gen)


@torch.no_grad()
def _fused(make, *args) -> nn.Module:  # noqa: ANN001 - a module factory and its arguments
    return fuse_bn_(make(*args).eval())


def _copy_refinement(source: nn.Module) -> Refinement:
    refinement = Refinement()
    refinement.load_state_dict(source.state_dict())
    return refinement


def iter_pieces(net: EASNet, resolution: tuple[int, int], seed: int = 0) -> Iterator[Piece]:
    """Every piece a complete table needs at ``resolution``, built from ``net``'s weights (fused, eval)."""
    gen = torch.Generator().manual_seed(seed)
    h, w = padded_size(resolution)
    sizes = [scale_size(resolution, u) for u in range(NUM_UNITS)]
    # no torch.no_grad() around the yields: it would leak into the caller's code between pieces
    for u in range(NUM_UNITS):
        for p in (0, 1):
            if p == 0:
                cin = IN_CHANNELS if u == 0 else UNIT_CHANNELS[u - 1]
                hin, win = (h, w) if u == 0 else sizes[u - 1]
            else:
                cin, (hin, win) = UNIT_CHANNELS[u], sizes[u]
            # features run on both views at once
            x = _randn(gen, 2, cin, hin, win)
            elastic = net.features.units[u][p]
            for k in KERNEL_CHOICES:
                for e in EXPAND_CHOICES:
                    block = _fused(elastic.extract, k, e)
                    yield Piece(block_key(u, p, k, e), block, (x,))
    for s in range(NUM_UNITS):
        c = UNIT_CHANNELS[s]
        yield Piece(cost_key(s), CostVolume(DISPARITIES[s]), (_randn(gen, 1, c, *sizes[s]),) * 2)
        yield Piece(regress_key(s), Regression(), (_randn(gen, 1, DISPARITIES[s], *sizes[s]),))
    for n in SCALE_CHOICES:
        costs = tuple(_randn(gen, 1, DISPARITIES[s], *sizes[s]) for s in range(n))
        agg = _fused(net.aggregation.extract, n)
        yield Piece(aggregation_key(n), AggregationPiece(agg), costs)
    left, right = _randn(gen, 1, 3, h, w), _randn(gen, 1, 3, h, w)
    coarse = torch.rand(1, *sizes[0], generator=gen) * DISPARITIES[0]
    half = torch.rand(1, h // 2, w // 2, generator=gen) * DISPARITIES[0] * 3
    for i, (key, disp) in enumerate(zip(REFINE_KEYS, (coarse, half))):
        yield Piece(key, RefinePiece(_fused(_copy_refinement, net.refinement[i]), half=i == 0), (disp, left, right))


def num_pieces() -> int:
    """How many pieces ``iter_pieces`` yields."""
    return NUM_UNITS * 2 * len(KERNEL_CHOICES) * len(EXPAND_CHOICES) + 2 * NUM_UNITS + len(SCALE_CHOICES) + 2
