"""Modulated deformable convolution (DCNv2) written with plain PyTorch ops.

There is no compiled extension here on purpose: the op has to run on CPU and
CUDA, differentiate through autograd and export to ONNX (opset >= 16, where
``GridSample`` exists) without custom kernels or torchvision.

Layout and sampling semantics follow DCNv2 / mmcv, so weights trained with
those implementations can be loaded as is:

* ``offset`` has ``2 * G * K`` channels (``K = kh * kw``). Within deformable
  group ``g``, channels ``g*2*K + 2*k`` and ``g*2*K + 2*k + 1`` hold
  ``(dy, dx)`` for kernel tap ``k = i * kw + j`` (row-major).
* ``mask`` has ``G * K`` channels; channel ``g*K + k`` scales tap ``k`` of
  group ``g``. It is used as given (callers apply their own activation).
* Deformable group ``g`` covers input channels ``[g*C/G, (g+1)*C/G)``.
* Tap ``(i, j)`` of output pixel ``(h, w)`` samples the input at
  ``(h - padding + i*dilation + dy, w - padding + j*dilation + dx)`` with
  bilinear interpolation; every corner outside the image contributes zero.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["ModulatedDeformConv2d", "modulated_deform_conv2d"]


def _normalise(coord: Tensor, size: int) -> Tensor:
    """Map pixel coordinates to grid_sample's [-1, 1] range (align_corners=False).

    With ``align_corners=False`` pixel ``p`` maps to ``(2p + 1) / size - 1``,
    which is well defined for ``size == 1``. The ``align_corners=True`` form
    ``2p / (size - 1) - 1`` degenerates there: every coordinate would collapse
    onto pixel 0, so out-of-image samples would no longer read as zero.
    Interpolation in pixel space is identical for both conventions.
    """
    return coord * (2.0 / size) + (1.0 / size - 1.0)


def _check_shapes(
    x: Tensor,
    offset: Tensor,
    mask: Tensor,
    weight: Tensor,
    g: int,
    h_out: int,
    w_out: int,
) -> None:
    """Raise ``ValueError`` with a readable message on inconsistent shapes."""
    b, c, h, w = x.shape
    if weight.shape[1] != c:
        raise ValueError(f"weight must be [O, {c}, kh, kw], got {tuple(weight.shape)}")
    if g < 1 or c % g != 0:
        raise ValueError(f"deform_groups={g} must be >= 1 and divide C={c}")
    if h_out <= 0 or w_out <= 0:
        raise ValueError(f"empty output ({h_out}x{w_out}) for input {h}x{w}")
    k = weight.shape[2] * weight.shape[3]
    if tuple(offset.shape) != (b, 2 * g * k, h_out, w_out):
        raise ValueError(f"offset must be {(b, 2 * g * k, h_out, w_out)}, got {tuple(offset.shape)}")
    if tuple(mask.shape) != (b, g * k, h_out, w_out):
        raise ValueError(f"mask must be {(b, g * k, h_out, w_out)}, got {tuple(mask.shape)}")


def modulated_deform_conv2d(
    x: Tensor,
    offset: Tensor,
    mask: Tensor,
    weight: Tensor,
    bias: Tensor | None = None,
    padding: int = 1,
    dilation: int = 1,
    deform_groups: int = 1,
) -> Tensor:
    """Modulated deformable 2-D convolution (stride 1, groups 1).

    Args:
        x: Input ``[B, C, H, W]``.
        offset: Sampling offsets ``[B, 2*G*kh*kw, Hout, Wout]`` in pixels,
            ``(dy, dx)`` pairs in DCNv2/mmcv order.
        mask: Modulation ``[B, G*kh*kw, Hout, Wout]``, already activated.
        weight: Convolution weight ``[O, C, kh, kw]``.
        bias: Optional bias ``[O]``.
        padding: Zero padding on each side (same for both axes).
        dilation: Spacing between kernel taps (same for both axes).
        deform_groups: Number of deformable groups ``G``; must divide ``C``.

    Returns:
        Output ``[B, O, Hout, Wout]`` with ``Hout = H + 2*padding -
        dilation*(kh-1)`` and likewise for ``Wout``.
    """
    if x.dim() != 4 or weight.dim() != 4:
        raise ValueError(f"x and weight must be 4-D, got {tuple(x.shape)} and {tuple(weight.shape)}")
    b, c, h, w = x.shape
    out_ch, _, kh, kw = weight.shape
    g = deform_groups
    k = kh * kw
    h_out = h + 2 * padding - dilation * (kh - 1)
    w_out = w + 2 * padding - dilation * (kw - 1)
    # Under the TorchScript ONNX tracer, sizes are traced values and every
    # comparison would emit a TracerWarning; eager calls get the full check.
    if not torch.jit.is_tracing():
        _check_shapes(x, offset, mask, weight, g, h_out, w_out)

    # Sampling coordinates stay in >= fp32 even for half/bf16 activations:
    # normalised to [-1, 1], bf16 would be off by up to a pixel on a 256-wide
    # map. grid_sample needs input and grid of one dtype, so the input is
    # sampled in that precision too (autocast also keeps grid_sampler in fp32).
    work_dtype = torch.promote_types(x.dtype, torch.float32)
    off = offset.to(work_dtype).reshape(b, g, k, 2, h_out, w_out)

    device = x.device
    taps_i = torch.arange(kh, device=device, dtype=work_dtype).repeat_interleave(kw)
    taps_j = torch.arange(kw, device=device, dtype=work_dtype).repeat(kh)
    rows = torch.arange(h_out, device=device, dtype=work_dtype)
    cols = torch.arange(w_out, device=device, dtype=work_dtype)
    base_y = rows.view(1, h_out, 1) + (taps_i * dilation - padding).view(k, 1, 1)
    base_x = cols.view(1, 1, w_out) + (taps_j * dilation - padding).view(k, 1, 1)

    # [B, G, K, Hout, Wout] each; grid_sample wants (x, y) in the last dim.
    grid_y = _normalise(base_y + off[:, :, :, 0], h)
    grid_x = _normalise(base_x + off[:, :, :, 1], w)
    # Folding the K taps into the grid's height lets one grid_sample call
    # gather every tap, instead of K calls plus a concat.
    grid = torch.stack((grid_x, grid_y), dim=-1).reshape(b * g, k * h_out, w_out, 2)

    cg = c // g
    sampled = F.grid_sample(
        x.to(work_dtype).reshape(b * g, cg, h, w),
        grid,
        mode="bilinear",
        padding_mode="zeros",
        align_corners=False,
    )  # [B*G, C/G, K*Hout, Wout]
    # The modulation runs in the activations' dtype: under bf16 that halves the traffic of the largest tensor,
    # and its product feeds a bf16 matmul anyway.
    sampled = sampled.reshape(b, g, cg, k, h_out, w_out).to(x.dtype)
    sampled = sampled * mask.to(x.dtype).reshape(b, g, 1, k, h_out, w_out)
    # Row index (g*C/G + c)*K + k equals weight.reshape(O, C*K)'s column index.
    columns = sampled.reshape(b, c * k, h_out * w_out)

    out = torch.matmul(weight.reshape(out_ch, c * k), columns)
    if bias is not None:
        # Cast so an autocast bf16 matmul result is not promoted back to fp32,
        # mirroring what F.conv2d returns under autocast.
        out = out + bias.to(out.dtype).view(1, out_ch, 1)
    return out.reshape(b, out_ch, h_out, w_out)


class ModulatedDeformConv2d(nn.Module):
    """DCNv2 layer that predicts its own offsets and mask from the input.

    The offset/mask branch is zero-initialised, so a fresh layer behaves
    exactly like a plain dilated convolution (offset 0, mask 2*sigmoid(0) = 1)
    and only learns to deform once training moves it.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        dilation: int = 2,
        deform_groups: int = 2,
        bias: bool = False,
    ) -> None:
        """Create the layer; ``deform_groups`` must divide ``in_channels``."""
        super().__init__()
        if in_channels % deform_groups != 0:
            raise ValueError(f"deform_groups={deform_groups} must divide in_channels={in_channels}")
        self.in_channels = int(in_channels)
        self.out_channels = int(out_channels)
        self.kernel_size = int(kernel_size)
        self.dilation = int(dilation)
        self.deform_groups = int(deform_groups)
        # "Same" padding; equals `dilation` for the usual 3x3 kernel.
        self.padding = self.dilation * (self.kernel_size // 2)

        k = self.kernel_size
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, k, k))
        self.bias = nn.Parameter(torch.empty(out_channels)) if bias else None
        self.offset_conv = nn.Conv2d(
            in_channels,
            self.deform_groups * 3 * k * k,
            k,
            padding=self.padding,
            dilation=self.dilation,
            groups=self.deform_groups,
            bias=True,
        )
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Kaiming-uniform main weight (as nn.Conv2d); zero offset branch."""
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        if self.bias is not None:
            fan_in = self.weight.shape[1] * self.kernel_size * self.kernel_size
            bound = 1.0 / math.sqrt(fan_in)
            nn.init.uniform_(self.bias, -bound, bound)
        nn.init.zeros_(self.offset_conv.weight)
        nn.init.zeros_(self.offset_conv.bias)

    def forward(self, x: Tensor) -> Tensor:
        """Apply the deformable convolution to ``x`` of shape ``[B, C, H, W]``."""
        om = self.offset_conv(x)
        n_off = 2 * self.deform_groups * self.kernel_size * self.kernel_size
        offset = om[:, :n_off]
        # 2*sigmoid keeps the mask in (0, 2) and exactly 1 at initialisation.
        mask = 2.0 * torch.sigmoid(om[:, n_off:])
        return modulated_deform_conv2d(
            x,
            offset,
            mask,
            self.weight,
            self.bias,
            padding=self.padding,
            dilation=self.dilation,
            deform_groups=self.deform_groups,
        )

    def extra_repr(self) -> str:
        """Summarise the configuration for ``print(module)``."""
        return (
            f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, "
            f"dilation={self.dilation}, deform_groups={self.deform_groups}, "
            f"bias={self.bias is not None}"
        )
