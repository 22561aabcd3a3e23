"""Conv + BatchNorm + activation, the static building unit, with BN folding for inference."""

from __future__ import annotations

import contextlib

import torch
from torch import nn


def full_precision(x: torch.Tensor) -> contextlib.AbstractContextManager:
    """A region where autocast is off (a no-op on devices autocast does not know, such as ``meta``)."""
    if x.device.type in ("cpu", "cuda"):
        return torch.autocast(x.device.type, enabled=False)
    return contextlib.nullcontext()


def leaky() -> nn.Module:
    """The LeakyReLU(0.2) used by aggregation fusion and refinement (in place: it follows a conv or a BN)."""
    return nn.LeakyReLU(0.2, inplace=True)


class ConvBN(nn.Module):
    """``act(bn(conv(x)))``; ``conv`` is an ``nn.Conv2d`` or a modulated deformable conv."""

    def __init__(self, conv: nn.Module, out_channels: int, act: nn.Module | None = None, fp32: bool = False) -> None:
        super().__init__()
        self.conv = conv
        #: run the conv in fp32 even under autocast (depthwise convs: bf16 backward is slow on CPU)
        self.fp32 = fp32
        self.bn: nn.Module = nn.BatchNorm2d(out_channels)
        self.act = act if act is not None else nn.Identity()

    @classmethod
    def make(
        cls,
        cin: int,
        cout: int,
        k: int,
        stride: int = 1,
        dilation: int = 1,
        groups: int = 1,
        act: nn.Module | None = None,
        fp32: bool = False,
    ) -> ConvBN:
        """A bias-free ``k x k`` conv with "same" padding, then BN and ``act``."""
        pad = dilation * (k // 2)
        conv = nn.Conv2d(cin, cout, k, stride=stride, padding=pad, dilation=dilation, groups=groups, bias=False)
        return cls(conv, cout, act, fp32)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.fp32:
            with full_precision(x):
                return self.act(self.bn(self.conv(x.float())))
        return self.act(self.bn(self.conv(x)))

    @torch.no_grad()
    def fuse_(self) -> None:
        """Fold the BN into the conv's weight and bias (eval statistics), in place."""
        if not isinstance(self.bn, nn.BatchNorm2d):
            return
        bn = self.bn
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        shift = bn.bias - bn.running_mean * scale
        conv = self.conv
        conv.weight.mul_(scale.reshape(-1, *([1] * (conv.weight.dim() - 1))))
        if conv.bias is None:
            conv.bias = nn.Parameter(shift.clone())
        else:
            conv.bias.mul_(scale).add_(shift)
        self.bn = nn.Identity()


def fuse_bn_(module: nn.Module) -> nn.Module:
    """Fold every ``ConvBN`` inside ``module`` in place and return it."""
    for m in module.modules():
        if isinstance(m, ConvBN):
            m.fuse_()
    return module


__all__ = ["ConvBN", "fuse_bn_", "leaky"]
