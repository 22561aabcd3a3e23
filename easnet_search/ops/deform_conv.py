"""Modulated deformable convolution (DCNv2) written with plain PyTorch ops.

There is no compiled extension here on purpose: the op has to run on CPU and
CUDA, differentiate through autograd and export to ONNX without custom kernels
or torchvision.

Two ways to sample, one result (tests hold both to a loop reference), and one
exported form:

* inference (``_columns_gather``): the four bilinear corners of every tap are rows
  of a zero-bordered channels-last table of the input, summed by one
  ``F.embedding_bag`` whose per-row weights are the bilinear weights with the
  mask folded in. No ``[B, 9C, H, W]`` fp32 intermediate, no separate
  modulation pass, and the columns come out in the layout the matmul wants.
* training and tracing (``_columns_grid_sample``): one ``grid_sample`` over all
  taps, then the mask; its backward is the faster one on CPU. Used when a
  gradient is needed, under ``torch.jit.trace`` and on the ``meta`` device
  (FLOP counting).
* ONNX export, two forms (``export_form``): ``"deformconv"`` (the default), ONNX's
  own ``DeformConv`` (opset 19, the same offset and mask layout), so a runtime runs
  its native kernel (onnxruntime does; OpenVINO through
  ``easnet_search.openvino_ir``); ``"columns"``, the ``_columns_grid_sample`` ops
  themselves (one ``GridSample`` over every tap, the mask, one ``MatMul``), so the
  arithmetic is a matrix product a runtime may run in bf16 or INT8. Which is
  faster is a property of the backend, measured (BENCHMARKS.md).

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

import contextlib
import contextvars
import math
from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["EXPORT_FORMS", "ModulatedDeformConv2d", "export_form", "modulated_deform_conv2d"]

#: how an ONNX export writes the op: ONNX ``DeformConv``, or its columns (GridSample + Mul + MatMul)
EXPORT_FORMS = ("deformconv", "columns")
_export_form: contextvars.ContextVar[str] = contextvars.ContextVar("deform_export_form", default="deformconv")


@contextlib.contextmanager
def export_form(form: str) -> Iterator[None]:
    """ONNX exports inside this block write deformable convolutions in ``form`` (one of ``EXPORT_FORMS``)."""
    if form not in EXPORT_FORMS:
        raise ValueError(f"unknown deformable-convolution export form {form!r}; accepted: {list(EXPORT_FORMS)}")
    token = _export_form.set(form)
    try:
        yield
    finally:
        _export_form.reset(token)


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
    h, w = x.shape[-2:]
    kh, kw = weight.shape[-2:]
    g = deform_groups
    h_out = h + 2 * padding - dilation * (kh - 1)
    w_out = w + 2 * padding - dilation * (kw - 1)
    # Under the TorchScript ONNX tracer, sizes are traced values and every
    # comparison would emit a TracerWarning; eager calls get the full check.
    if not torch.jit.is_tracing():
        _check_shapes(x, offset, mask, weight, g, h_out, w_out)

    if torch.onnx.is_in_onnx_export() and _export_form.get() == "deformconv":
        # a None input does not survive the tracer inside a custom Function: a zero bias is exported instead
        bias = weight.new_zeros(weight.shape[0]) if bias is None else bias
        with torch.no_grad():  # an exported graph has no gradients; with them the untraced forward trips the tracer
            return _OnnxDeformConv.apply(x, offset, mask, weight, bias, padding, dilation, g)
    tracing = torch.jit.is_tracing() or x.device.type == "meta"
    # training stays on grid_sample: the gather's backward (a scatter into the table) is slower on CPU
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in (x, offset, mask, weight))
    columns = _columns_grid_sample if tracing or grad else _columns_gather
    return columns(x, offset, mask, weight, bias, padding, dilation, g, kh, kw, h_out, w_out)


class _OnnxDeformConv(torch.autograd.Function):
    """Exported as ONNX ``DeformConv`` (opset >= 19); computes like the grid_sample path while being traced."""

    @staticmethod
    def forward(ctx, x, offset, mask, weight, bias, padding, dilation, g):  # noqa: ANN001, ANN205
        kh, kw = (int(v) for v in weight.shape[-2:])
        h_out, w_out = (int(v) + 2 * padding - dilation * (k - 1) for v, k in zip(x.shape[-2:], (kh, kw)))
        # the symbolic stands for these ops; left traced, they would become a subgraph of the custom op that the
        # exporter's graph passes can break (seen with one deformable group: "Argument passed to at()")
        state = torch._C._get_tracing_state()
        torch._C._set_tracing_state(None)
        try:
            return _columns_grid_sample(x, offset, mask, weight, bias, padding, dilation, g, kh, kw, h_out, w_out)
        finally:
            torch._C._set_tracing_state(state)

    @staticmethod
    def symbolic(graph, x, offset, mask, weight, bias, padding, dilation, g):  # noqa: ANN001, ANN205
        if graph.opset < 19:
            raise ValueError(f"DeformConv needs ONNX opset 19 or newer, the export asked for {graph.opset}")
        kh, kw = weight.type().sizes()[-2:]
        # ONNX's input order is X, W, offset, B, mask; offsets are (dy, dx) pairs per tap per group, as here
        return graph.op(
            "DeformConv", x, weight, offset, bias, mask,
            dilations_i=[dilation, dilation], group_i=1, kernel_shape_i=[kh, kw],
            offset_group_i=g, pads_i=[padding] * 4, strides_i=[1, 1],
        )  # fmt: skip


def _base_coords(
    kh: int, kw: int, h_out: int, w_out: int, padding: int, dilation: int, device: torch.device, dtype: torch.dtype
) -> tuple[Tensor, Tensor]:
    """Undeformed sampling rows ``[K, Hout, 1]`` and columns ``[K, 1, Wout]`` of every tap (row-major taps)."""
    k = kh * kw
    taps_i = torch.arange(kh, device=device, dtype=dtype).repeat_interleave(kw)
    taps_j = torch.arange(kw, device=device, dtype=dtype).repeat(kh)
    rows = torch.arange(h_out, device=device, dtype=dtype)
    cols = torch.arange(w_out, device=device, dtype=dtype)
    base_y = rows.view(1, h_out, 1) + (taps_i * dilation - padding).view(k, 1, 1)
    base_x = cols.view(1, 1, w_out) + (taps_j * dilation - padding).view(k, 1, 1)
    return base_y, base_x


def _add_bias(out: Tensor, bias: Tensor | None, shape: tuple[int, ...]) -> Tensor:
    # cast so an autocast bf16 matmul result is not promoted back to fp32, as F.conv2d returns under autocast
    return out if bias is None else out + bias.to(out.dtype).view(shape)


def _columns_gather(
    x: Tensor, offset: Tensor, mask: Tensor, weight: Tensor, bias: Tensor | None,
    padding: int, dilation: int, g: int, kh: int, kw: int, h_out: int, w_out: int,
) -> Tensor:  # fmt: skip
    """The eager path: bilinear corners gathered and weighted by ``embedding_bag``, then one matmul.

    Everything is laid out channels-last, (pixel, group, tap, corner) innermost last, so that with channels-last
    inputs (as the network runs) the offsets, the table and the output are views, not copies.
    """
    b, c, h, w = x.shape
    out_ch = weight.shape[0]
    k, cg = kh * kw, c // g
    # Coordinates and bilinear weights in >= fp32: in bf16 a coordinate of 300 is off by up to a pixel.
    work = torch.promote_types(offset.dtype, torch.float32)
    base_y, base_x = _base_coords(kh, kw, h_out, w_out, padding, dilation, x.device, work)
    off = offset.permute(0, 2, 3, 1).reshape(b, h_out, w_out, g, k, 2).to(work)  # [B, Hout, Wout, G, K, (dy, dx)]
    py = base_y.permute(1, 2, 0).unsqueeze(2) + off[..., 0]  # [Hout, 1, 1, K] + [B, Hout, Wout, G, K]
    px = base_x.permute(1, 2, 0).unsqueeze(2) + off[..., 1]
    y0, x0 = torch.floor(py), torch.floor(px)
    ly, lx = py - y0, px - x0
    # A corner outside the image gets weight 0; the top-left corner is clamped so that all four rows exist in the
    # table, whose one-pixel zero border keeps the (-1, 0) corners of edge pixels exact without a weight fix.
    modulation = mask.permute(0, 2, 3, 1).reshape(b, h_out, w_out, g, k).to(work)
    wy0 = (1 - ly) * ((y0 >= 0) & (y0 < h)) * modulation  # the mask folded into the bilinear weights
    wy1 = ly * ((y0 >= -1) & (y0 < h - 1)) * modulation
    wx0 = (1 - lx) * ((x0 >= 0) & (x0 < w))
    wx1 = lx * ((x0 >= -1) & (x0 < w - 1))
    # four products of [B, Hout, Wout, G, K] stacked last (an inner broadcast to [..., 2, 2] is several times slower)
    # the columns feed the matmul: gather them in the dtype it runs in (bf16 under autocast), never 9x in fp32
    device_type = x.device.type
    dtype = torch.get_autocast_dtype(device_type) if torch.is_autocast_enabled(device_type) else x.dtype
    weights = torch.stack((wy0 * wx0, wy0 * wx1, wy1 * wx0, wy1 * wx1), dim=-1).to(dtype)
    hp, wp = h + 2, w + 2
    # row of (b, y, x, group) in the channels-last table [B*(H+2)*(W+2)*G, C/G]; int32 while it fits
    itype = torch.int32 if b * hp * wp * g < 2**31 else torch.int64
    rows = y0.clamp_(-1, h - 1).to(itype) + 1 + torch.arange(b, device=x.device, dtype=itype).view(b, 1, 1, 1, 1) * hp
    first = (rows * wp + x0.clamp_(-1, w - 1).to(itype) + 1) * g + torch.arange(g, device=x.device, dtype=itype).view(
        g, 1
    )
    below = first + wp * g
    index = torch.stack((first, first + g, below, below + g), dim=-1)  # (y0, x0), (y0, x1), (y1, x0), (y1, x1)
    table = F.pad(x.permute(0, 2, 3, 1).to(dtype), (0, 0, 1, 1, 1, 1)).reshape(-1, cg)
    with torch.autocast(device_type, enabled=False):  # autocast would run it in fp32
        columns = F.embedding_bag(index.reshape(-1, 4), table, mode="sum", per_sample_weights=weights.reshape(-1, 4))
    # weight [O, C, kh, kw] -> [O, (g, tap, c)], the columns' order
    flat = weight.reshape(out_ch, g, cg, k).permute(0, 1, 3, 2).reshape(out_ch, g * k * cg)
    out = torch.matmul(columns.reshape(b * h_out * w_out, g * k * cg), flat.t())
    out = _add_bias(out, bias, (1, out_ch))
    return out.reshape(b, h_out, w_out, out_ch).permute(0, 3, 1, 2)  # channels_last memory, NCHW view


def _columns_grid_sample(
    x: Tensor, offset: Tensor, mask: Tensor, weight: Tensor, bias: Tensor | None,
    padding: int, dilation: int, g: int, kh: int, kw: int, h_out: int, w_out: int,
) -> Tensor:  # fmt: skip
    """The export path: one ``grid_sample`` for every tap, the mask, then one matmul (all ONNX ops)."""
    b, c, h, w = x.shape
    out_ch = weight.shape[0]
    k, cg = kh * kw, c // g
    # Sampling coordinates stay in >= fp32 even for half/bf16 activations: normalised to [-1, 1], bf16 would be
    # off by up to a pixel on a 256-wide map. grid_sample needs input and grid of one dtype, so the input is
    # sampled in that precision too (autocast also keeps grid_sampler in fp32).
    work_dtype = torch.promote_types(x.dtype, torch.float32)
    off = offset.to(work_dtype).reshape(b, g, k, 2, h_out, w_out)
    base_y, base_x = _base_coords(kh, kw, h_out, w_out, padding, dilation, x.device, work_dtype)
    # [B, G, K, Hout, Wout] each; grid_sample wants (x, y) in the last dim.
    grid_y = _normalise(base_y + off[:, :, :, 0], h)
    grid_x = _normalise(base_x + off[:, :, :, 1], w)
    # Folding the K taps into the grid's height lets one grid_sample call gather every tap.
    grid = torch.stack((grid_x, grid_y), dim=-1).reshape(b * g, k * h_out, w_out, 2)
    sampled = F.grid_sample(
        x.to(work_dtype).reshape(b * g, cg, h, w), grid, mode="bilinear", padding_mode="zeros", align_corners=False
    )  # [B*G, C/G, K*Hout, Wout]
    # The modulation runs in the activations' dtype: under bf16 that halves the traffic of the largest tensor,
    # and its product feeds a bf16 matmul anyway.
    sampled = sampled.reshape(b, g, cg, k, h_out, w_out).to(x.dtype)
    sampled = sampled * mask.to(x.dtype).reshape(b, g, 1, k, h_out, w_out)
    # Row index (g*C/G + c)*K + k equals weight.reshape(O, C*K)'s column index.
    columns = sampled.reshape(b, c * k, h_out * w_out)
    out = _add_bias(torch.matmul(weight.reshape(out_ch, c * k), columns), bias, (1, out_ch, 1))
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
