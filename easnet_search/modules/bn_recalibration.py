"""BatchNorm recalibration: re-estimate a network's BN statistics exactly on a few batches."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import torch
from torch import nn

#: every BatchNorm kind (their lazy variants subclass these), named publicly rather than via torch's private base
_BATCH_NORMS = (nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d, nn.SyncBatchNorm)


@torch.no_grad()
def recalibrate_bn(
    net: nn.Module,
    batches: Iterable[tuple[torch.Tensor, ...]],
    forward: Callable[..., object] | None = None,
    channels_last: bool = False,
) -> int:
    """Reset every BN's running statistics of ``net`` and set them to the exact average over ``batches``.

    Each batch is the positional inputs of one pass, run as ``forward(*batch)`` (default ``net(*batch)``);
    the rest of ``net`` runs in eval mode. Returns the number of batches. On the EASNet supernet pass
    ``lambda left, right: net.trace(left, right, arch)``: the statistics then describe ``arch`` (channels it
    does not use are reset too), so recalibrate again before evaluating another arch, or extract first.
    ``channels_last`` runs the passes with ``net``'s 4-D weights and the batches' 4-D tensors channels-last (the
    statistics agree to float32 rounding; on CPU oneDNN convolves that layout without reorders) and gives ``net``
    its weights back in the default layout.
    """
    run = net if forward is None else forward
    if channels_last:
        net.to(memory_format=torch.channels_last)
        batches = (tuple(_channels_last(t) for t in batch) for batch in batches)
    bns = [m for m in net.modules() if isinstance(m, _BATCH_NORMS)]
    saved = [(m.momentum, m.training) for m in bns]
    was_training = net.training
    net.eval()
    for m in bns:
        m.reset_running_stats()
        m.train()
    n = 0
    try:
        for batch in batches:
            n += 1
            for m in bns:
                m.momentum = 1.0 / n  # running average over the batches seen so far
            run(*batch)
    finally:
        for m, (momentum, training) in zip(bns, saved):
            m.momentum = momentum
            m.train(training)
        net.train(was_training)
        if channels_last:
            net.to(memory_format=torch.contiguous_format)
    if n == 0:
        raise ValueError("recalibrate_bn needs at least one calibration batch")
    return n


def _channels_last(t: object) -> object:
    """A 4-D tensor channels-last; anything else as it is."""
    return t.contiguous(memory_format=torch.channels_last) if isinstance(t, torch.Tensor) and t.dim() == 4 else t
