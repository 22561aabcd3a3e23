"""BatchNorm recalibration: re-estimate a sub-network's BN statistics on a few training batches."""

from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn

from easnet_search.arch import Arch
from easnet_search.subnet import EASNetSubnet
from easnet_search.supernet import EASNet


@torch.no_grad()
def recalibrate_bn(
    net: EASNet | EASNetSubnet,
    arch: Arch | None,
    batches: Iterable[tuple[torch.Tensor, torch.Tensor]],
) -> int:
    """Reset every BN's running statistics and set them to the exact average over ``batches``; returns the count.

    On the supernet the statistics then describe ``arch`` (channels it does not use are reset too), so
    recalibrate again before evaluating another arch, or extract first and recalibrate the extracted one.
    ``batches`` yields normalised ``(left, right)`` pairs whose size is a multiple of 48.
    """
    bns = [m for m in net.modules() if isinstance(m, nn.BatchNorm2d)]
    saved = [(m.momentum, m.training) for m in bns]
    was_training = net.training
    net.eval()
    for m in bns:
        m.reset_running_stats()
        m.train()
    n = 0
    try:
        for left, right in batches:
            n += 1
            for m in bns:
                m.momentum = 1.0 / n  # running average over the batches seen so far
            _features_and_head(net, arch, left, right)
    finally:
        for m, (momentum, training) in zip(bns, saved):
            m.momentum = momentum
            m.train(training)
        net.train(was_training)
    if n == 0:
        raise ValueError("recalibrate_bn needs at least one calibration batch")
    return n


def _features_and_head(net: EASNet | EASNetSubnet, arch: Arch | None, left: torch.Tensor, right: torch.Tensor) -> None:
    if isinstance(net, EASNet):
        net.trace(left, right, arch)
    else:
        net.trace(left, right)
