"""Self-supervised stereo losses, for real images without ground truth (Monodepth-style, applied to stereo).

Images are RGB in [0, 1] ``[B, 3, H, W]``, disparities ``[B, H, W]`` in pixels at the images' size. The right
view's disparity comes from the same network run on the mirrored pair (:func:`mirror_pair`): flipping both
images horizontally and swapping them turns the right view into a left one.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "lr_consistency_loss",
    "mirror_pair",
    "photometric_loss",
    "smoothness_loss",
    "ssim",
    "warp",
]

#: the SSIM share of the photometric error (Monodepth's 0.85; the rest is L1)
SSIM_WEIGHT = 0.85


def mirror_pair(left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The pair whose left view is the mirrored right image: the network's answer on it, mirrored back, is the
    right view's disparity."""
    return right.flip(-1), left.flip(-1)


def warp(image: torch.Tensor, disp: torch.Tensor, direction: int = -1) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample ``image`` [B, C, H, W] at ``x + direction * disp`` along each row (bilinear, exact pixel centres):
    ``direction`` -1 shows the right image from the left view, +1 the left image from the right view. Returns the
    warped image and the mask [B, H, W] of pixels whose sample lies inside the image."""
    b, _, h, w = image.shape
    xs = torch.arange(w, device=image.device, dtype=torch.float32).view(1, 1, w) + direction * disp.float()
    ys = torch.arange(h, device=image.device, dtype=torch.float32).view(1, h, 1).expand(b, h, w)
    grid = torch.stack((2 * xs / max(w - 1, 1) - 1, 2 * ys / max(h - 1, 1) - 1), dim=-1)
    out = F.grid_sample(image.float(), grid, mode="bilinear", padding_mode="border", align_corners=True)
    inside = (xs >= 0) & (xs <= w - 1)
    return out, inside


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM [B, C, H, W] over 3x3 windows (reflection-padded), as in Monodepth."""
    c1, c2 = 0.01**2, 0.03**2
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x**2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y**2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    den = (mu_x**2 + mu_y**2 + c1) * (sigma_x + sigma_y + c2)
    return (num / den).clamp(-1, 1)


def _masked_mean(err: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    m = mask.to(err.dtype)
    return (err * m).sum() / m.sum().clamp(min=1.0)


def photometric_loss(left: torch.Tensor, right: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
    """SSIM + L1 error between ``left`` and ``right`` warped to the left view by ``disp``, over pixels whose match
    lies inside the right image (0 for a perfect warp)."""
    warped, inside = warp(right, disp, -1)
    # SSIM's 3x3 window must not reach a pixel whose match is outside the right image: erode the mask by one pixel
    inside = -F.max_pool2d(-inside.float().unsqueeze(1), 3, 1, 1).squeeze(1) > 0.5
    l1 = (warped - left.float()).abs().mean(1)
    dssim = ((1 - ssim(warped, left.float())) / 2).mean(1)
    return _masked_mean(SSIM_WEIGHT * dssim + (1 - SSIM_WEIGHT) * l1, inside)


def lr_consistency_loss(disp_left: torch.Tensor, disp_right: torch.Tensor) -> torch.Tensor:
    """Mean |d_L(x) - d_R(x - d_L(x))| and |d_R(x) - d_L(x + d_R(x))| (px) over pixels seen by the other view:
    zero when the two views' disparities describe the same surfaces."""
    to_left, in_l = warp(disp_right.unsqueeze(1), disp_left, -1)
    to_right, in_r = warp(disp_left.unsqueeze(1), disp_right, +1)
    a = _masked_mean((disp_left.float() - to_left[:, 0]).abs(), in_l)
    b = _masked_mean((disp_right.float() - to_right[:, 0]).abs(), in_r)
    return (a + b) / 2


def smoothness_loss(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware first-order smoothness of the mean-normalised disparity: |dd/dx| e^-|dI/dx| + |dd/dy| e^-|dI/dy|
    (0 for a constant disparity; image edges excuse disparity edges)."""
    d = disp.float() / disp.float().mean(dim=(-2, -1), keepdim=True).clamp(min=1e-3)
    img = image.float()
    dx = (d[..., :, 1:] - d[..., :, :-1]).abs()
    dy = (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (img[..., :, 1:] - img[..., :, :-1]).abs().mean(1)
    iy = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(1)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()
