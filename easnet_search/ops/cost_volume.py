"""Correlation cost volume: C(d, h, w) = mean_c L(c, h, w) * R(c, h, w - d), zero where w - d < 0."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def correlation_volume(left: torch.Tensor, right: torch.Tensor, max_disp: int) -> torch.Tensor:
    """``[B, C, H, W]`` features -> ``[B, max_disp, H, W]`` correlation volume, without a disparity loop.

    Every row's full ``W x W`` similarity matrix comes from one batched matmul; the diagonal band of
    the ``max_disp`` candidates is then read out by a skew reshape (pad each row by ``max_disp``,
    flatten, re-view with one extra column), so the export is only matmul, pad, reshape and slice.
    """
    b, c, h, w = left.shape
    lt = left.permute(0, 2, 3, 1).reshape(b * h, w, c)
    rt = right.permute(0, 2, 1, 3).reshape(b * h, c, w)
    sim = torch.bmm(lt, rt) / c  # [BH, W (left x), W (right x)]
    d = max_disp
    # padded[x, j] = sim[x, j - d]; the wanted entry for disparity k is padded[x, x + d - k].
    padded = F.pad(sim, (d, 0))  # [BH, W, W + d]
    flat = F.pad(padded.reshape(b * h, w * (w + d)), (0, w))  # length W * (W + d + 1)
    skew = flat.reshape(b * h, w, w + d + 1)  # skew[x, m] = padded[x, x + m]
    band = skew[:, :, 1 : d + 1].flip(-1)  # band[x, k] = padded[x, x + d - k]
    return band.reshape(b, h, w, d).permute(0, 3, 1, 2)


def correlation_volume_reference(left: torch.Tensor, right: torch.Tensor, max_disp: int) -> torch.Tensor:
    """The plain per-disparity loop, kept as the definition the fast version is tested against."""
    b, _, h, w = left.shape
    out = left.new_zeros(b, max_disp, h, w)
    for k in range(max_disp):
        if k == 0:
            out[:, 0] = (left * right).mean(1)
        elif k < w:
            out[:, k, :, k:] = (left[:, :, :, k:] * right[:, :, :, :-k]).mean(1)
    return out
