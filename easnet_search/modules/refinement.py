"""StereoDRNet-style disparity refinement: warp error + image + disparity -> dilated residual blocks."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from easnet_search.layers.conv_bn import ConvBN, leaky
from easnet_search.ops.disparity import upsample_disparity, warp_right_to_left

DILATIONS: tuple[int, ...] = (1, 2, 4, 8, 1, 1)


class BasicBlock(nn.Module):
    """Two dilated 3x3 conv + BN, LeakyReLU(0.2), residual."""

    def __init__(self, channels: int, dilation: int) -> None:
        super().__init__()
        self.conv1 = ConvBN.make(channels, channels, 3, dilation=dilation, act=leaky())
        self.conv2 = ConvBN.make(channels, channels, 3, dilation=dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.leaky_relu(x + self.conv2(self.conv1(x)), 0.2, inplace=True)


class Refinement(nn.Module):
    """Refines a lower-resolution disparity at the resolution of the images it is given."""

    def __init__(self) -> None:
        super().__init__()
        self.image_conv = ConvBN.make(6, 16, 3, act=leaky())
        self.disp_conv = ConvBN.make(1, 16, 3, act=leaky())
        self.blocks = nn.Sequential(*(BasicBlock(32, d) for d in DILATIONS))
        self.out = nn.Conv2d(32, 1, 3, padding=1, bias=True)

    def forward(self, disp: torch.Tensor, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """``disp`` ``[B, h, w]``, images ``[B, 3, H, W]`` -> refined ``[B, H, W]`` (fp32)."""
        disp = upsample_disparity(disp.float().unsqueeze(1), tuple(left.shape[-2:]))
        left = left.float()
        error = warp_right_to_left(right, disp) - left
        feats = torch.cat((self.image_conv(torch.cat((error, left), 1)), self.disp_conv(disp)), 1)
        residual = self.out(self.blocks(feats)).float()
        return F.relu(disp + residual)[:, 0]  # not squeeze(1): that exports as an ONNX If (see stereo.py)
