"""Disparity regression, resizing and warping; all of it runs in fp32 whatever the autocast dtype."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def soft_argmax(volume: torch.Tensor) -> torch.Tensor:
    """``[B, D, H, W]`` similarity volume -> ``[B, H, W]`` expected disparity index (fp32)."""
    prob = torch.softmax(volume.float(), dim=1)
    idx = torch.arange(volume.size(1), device=volume.device, dtype=prob.dtype).view(1, -1, 1, 1)
    return (prob * idx).sum(1)


def resize(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize with ``align_corners=False`` (the convention of the authors' code)."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def upsample_disparity(disp: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Resize a ``[B, 1, h, w]`` disparity to ``size`` and scale its values by the width ratio."""
    if tuple(disp.shape[-2:]) == tuple(size):
        return disp
    return resize(disp, size) * (size[1] / disp.size(-1))


def warp_right_to_left(right: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """Sample ``right`` at ``x - disp`` (border padding), giving the right image seen from the left view.

    Coordinates are normalised as ``2x / (W - 1) - 1`` and sampled with ``align_corners=False``: that
    pairing is a fraction of a pixel off, but it is what the authors' weights were trained with.
    """
    b, _, h, w = right.shape
    ys = torch.arange(h, device=right.device, dtype=torch.float32).view(1, h, 1).expand(b, h, w)
    xs = torch.arange(w, device=right.device, dtype=torch.float32).view(1, 1, w).expand(b, h, w)
    xs = xs - disp.float().reshape(b, h, w)
    grid = torch.stack((2 * xs / max(w - 1, 1) - 1, 2 * ys / max(h - 1, 1) - 1), dim=-1)
    return F.grid_sample(right.float(), grid, mode="bilinear", padding_mode="border", align_corners=False)
