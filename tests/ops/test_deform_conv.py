"""Tests for the pure-PyTorch modulated deformable convolution (DCNv2)."""

from __future__ import annotations

import math
import warnings

import pytest
import torch
import torch.nn.functional as F
from torch import Tensor

from easnet_search.ops.deform_conv import ModulatedDeformConv2d, modulated_deform_conv2d

B, C, OC, H, W, K = 2, 4, 3, 5, 6, 3


@pytest.fixture(autouse=True, params=["gather", "grid_sample"])
def sampling_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test runs on both ways of sampling: the eager gather and the exportable grid_sample."""
    from easnet_search.ops import deform_conv

    if request.param == "grid_sample":
        monkeypatch.setattr(deform_conv, "_columns_gather", deform_conv._columns_grid_sample)
    return request.param


# --------------------------------------------------------------------------
# Reference: direct transcription of the DCNv2 definition, loops everywhere.
# --------------------------------------------------------------------------
def _bilinear_ref(img: Tensor, y: Tensor, x: Tensor) -> Tensor:
    """Bilinear sample of ``img`` [C, H, W] at scalar (y, x); outside corners are 0."""
    height, width = img.shape[-2:]
    y0 = math.floor(y.item())
    x0 = math.floor(x.item())
    ly = y - y0
    lx = x - x0
    out = img.new_zeros(img.shape[0])
    for yy, wy in ((y0, 1 - ly), (y0 + 1, ly)):
        for xx, wx in ((x0, 1 - lx), (x0 + 1, lx)):
            if 0 <= yy < height and 0 <= xx < width:
                out = out + wy * wx * img[:, yy, xx]
    return out


def reference_mdcn(
    x: Tensor,
    offset: Tensor,
    mask: Tensor,
    weight: Tensor,
    bias: Tensor | None,
    padding: int,
    dilation: int,
    deform_groups: int,
) -> Tensor:
    """Slow DCNv2: build im2col by hand, then contract with the weight."""
    b_sz, c_sz, h_sz, w_sz = x.shape
    o_sz, _, kh, kw = weight.shape
    k_sz = kh * kw
    h_out = h_sz + 2 * padding - dilation * (kh - 1)
    w_out = w_sz + 2 * padding - dilation * (kw - 1)
    cg = c_sz // deform_groups
    per_batch = []
    for b in range(b_sz):
        per_group = []
        for g in range(deform_groups):
            img = x[b, g * cg : (g + 1) * cg]
            taps = []
            for i in range(kh):
                for j in range(kw):
                    k = i * kw + j
                    pix = []
                    for h in range(h_out):
                        for w in range(w_out):
                            dy = offset[b, g * 2 * k_sz + 2 * k, h, w]
                            dx = offset[b, g * 2 * k_sz + 2 * k + 1, h, w]
                            m = mask[b, g * k_sz + k, h, w]
                            py = h - padding + i * dilation + dy
                            px = w - padding + j * dilation + dx
                            pix.append(_bilinear_ref(img, py, px) * m)
                    # [Cg, Hout, Wout]
                    taps.append(torch.stack(pix, dim=1).reshape(cg, h_out, w_out))
            per_group.append(torch.stack(taps, dim=1))  # [Cg, K, Hout, Wout]
        per_batch.append(torch.cat(per_group, dim=0))  # [C, K, Hout, Wout]
    cols = torch.stack(per_batch, dim=0)  # [B, C, K, Hout, Wout]
    out = torch.einsum("ock,bckhw->bohw", weight.reshape(o_sz, c_sz, k_sz), cols)
    if bias is not None:
        out = out + bias.view(1, -1, 1, 1)
    return out


def _inputs(
    dilation: int, groups: int, with_bias: bool, seed: int = 0
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor | None]:
    """Random inputs with offsets up to ~3 px, never on an integer coordinate."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn(B, C, H, W, generator=gen)
    whole = torch.randint(-3, 3, (B, 2 * groups * K * K, H, W), generator=gen)
    # Fraction in [0.1, 0.9]: bilinear sampling has kinks at integer
    # coordinates, where the two implementations may pick different one-sided
    # gradients; staying 0.1 px away keeps float rounding from flipping a floor.
    frac = 0.1 + 0.8 * torch.rand(B, 2 * groups * K * K, H, W, generator=gen)
    offset = whole.float() + frac
    mask = 2.0 * torch.rand(B, groups * K * K, H, W, generator=gen)
    weight = torch.randn(OC, C, K, K, generator=gen)
    bias = torch.randn(OC, generator=gen) if with_bias else None
    return x, offset, mask, weight, bias


def _fully_outside_fraction(offset: Tensor, dilation: int, groups: int) -> float:
    """Share of samples with all four bilinear corners outside the image."""
    off = offset.reshape(B, groups, K * K, 2, H, W)
    taps = torch.arange(K, dtype=torch.float32) * dilation - dilation
    ys = torch.arange(H).view(1, H, 1) + taps.repeat_interleave(K).view(-1, 1, 1) + off[:, :, :, 0]
    xs = torch.arange(W).view(1, 1, W) + taps.repeat(K).view(-1, 1, 1) + off[:, :, :, 1]
    outside = (ys <= -1) | (ys >= H) | (xs <= -1) | (xs >= W)
    return outside.float().mean().item()


@pytest.mark.parametrize("with_bias", [False, True])
@pytest.mark.parametrize("groups", [1, 2])
@pytest.mark.parametrize("dilation", [1, 2])
def test_forward_matches_reference(dilation: int, groups: int, with_bias: bool) -> None:
    x, offset, mask, weight, bias = _inputs(dilation, groups, with_bias)
    out = modulated_deform_conv2d(
        x,
        offset,
        mask,
        weight,
        bias,
        padding=dilation,
        dilation=dilation,
        deform_groups=groups,
    )
    args64 = [t.double() if t is not None else None for t in (x, offset, mask, weight, bias)]
    ref = reference_mdcn(*args64, padding=dilation, dilation=dilation, deform_groups=groups)
    assert out.shape == (B, OC, H, W)
    # Guard against a vacuous pass: some taps must land wholly outside the image.
    assert _fully_outside_fraction(offset, dilation, groups) > 0.01
    torch.testing.assert_close(out, ref.float(), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("groups", [1, 2])
@pytest.mark.parametrize("dilation", [1, 2])
def test_backward_matches_reference(dilation: int, groups: int) -> None:
    base = _inputs(dilation, groups, with_bias=True, seed=1)
    ours = [t.clone().requires_grad_() for t in base]
    refs = [t.detach().double().requires_grad_() for t in base]
    kwargs = {"padding": dilation, "dilation": dilation, "deform_groups": groups}

    gen = torch.Generator().manual_seed(2)
    grad_out = torch.randn(B, OC, H, W, generator=gen)
    modulated_deform_conv2d(*ours, **kwargs).backward(grad_out)
    reference_mdcn(*refs, **kwargs).backward(grad_out.double())

    for name, a, r in zip(("x", "offset", "mask", "weight", "bias"), ours, refs, strict=True):
        assert a.grad is not None, name
        torch.testing.assert_close(a.grad, r.grad.float(), atol=1e-4, rtol=1e-4, msg=name)


@pytest.mark.parametrize("groups", [1, 2])
def test_the_gather_path_differentiates_like_the_reference(groups: int) -> None:
    """Inference takes the gather path; its gradients are right too, should training ever use it."""
    from easnet_search.ops.deform_conv import _columns_gather

    base = _inputs(2, groups, with_bias=True, seed=3)
    ours = [t.clone().requires_grad_() for t in base]
    refs = [t.detach().double().requires_grad_() for t in base]
    grad_out = torch.randn(B, OC, H, W, generator=torch.Generator().manual_seed(4))
    _columns_gather(*ours, 2, 2, groups, K, K, H, W).backward(grad_out)
    reference_mdcn(*refs, padding=2, dilation=2, deform_groups=groups).backward(grad_out.double())
    for name, a, r in zip(("x", "offset", "mask", "weight", "bias"), ours, refs, strict=True):
        torch.testing.assert_close(a.grad, r.grad.float(), atol=1e-4, rtol=1e-4, msg=name)


def test_gradcheck_float64() -> None:
    gen = torch.Generator().manual_seed(3)
    x = torch.randn(1, 2, 3, 4, generator=gen, dtype=torch.float64)
    whole = torch.randint(-2, 2, (1, 2 * 2 * 9, 3, 4), generator=gen).double()
    offset = whole + 0.1 + 0.8 * torch.rand(whole.shape, generator=gen, dtype=torch.float64)
    mask = 2.0 * torch.rand(1, 2 * 9, 3, 4, generator=gen, dtype=torch.float64)
    weight = torch.randn(2, 2, 3, 3, generator=gen, dtype=torch.float64)
    bias = torch.randn(2, generator=gen, dtype=torch.float64)
    inputs = tuple(t.requires_grad_() for t in (x, offset, mask, weight, bias))

    def fn(*args: Tensor) -> Tensor:
        return modulated_deform_conv2d(*args, padding=2, dilation=2, deform_groups=2)

    assert torch.autograd.gradcheck(fn, inputs, eps=1e-6, atol=1e-6)


@pytest.mark.parametrize("with_bias", [False, True])
@pytest.mark.parametrize("groups", [1, 2])
@pytest.mark.parametrize("dilation", [1, 2])
def test_zero_offset_unit_mask_is_conv2d(dilation: int, groups: int, with_bias: bool) -> None:
    x, offset, mask, weight, bias = _inputs(dilation, groups, with_bias)
    out = modulated_deform_conv2d(
        x,
        torch.zeros_like(offset),
        torch.ones_like(mask),
        weight,
        bias,
        padding=dilation,
        dilation=dilation,
        deform_groups=groups,
    )
    expected = F.conv2d(x, weight, bias, padding=dilation, dilation=dilation)
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(("height", "width"), [(1, 1), (1, 7), (6, 1), (4, 9)])
def test_degenerate_sizes_match_reference(height: int, width: int) -> None:
    gen = torch.Generator().manual_seed(4)
    x = torch.randn(1, 2, height, width, generator=gen)
    offset = 4.0 * torch.rand(1, 2 * 9, height, width, generator=gen) - 2.0
    mask = 2.0 * torch.rand(1, 9, height, width, generator=gen)
    weight = torch.randn(3, 2, 3, 3, generator=gen)
    out = modulated_deform_conv2d(x, offset, mask, weight, padding=1, dilation=1)
    ref = reference_mdcn(x.double(), offset.double(), mask.double(), weight.double(), None, 1, 1, 1)
    torch.testing.assert_close(out, ref.float(), atol=1e-5, rtol=1e-5)


def test_general_output_size() -> None:
    # padding smaller than "same" shrinks the output like F.conv2d would.
    x = torch.randn(1, 2, 7, 8)
    weight = torch.randn(3, 2, 3, 3)
    offset = torch.zeros(1, 18, 3, 4)
    mask = torch.ones(1, 9, 3, 4)
    out = modulated_deform_conv2d(x, offset, mask, weight, padding=0, dilation=2)
    torch.testing.assert_close(out, F.conv2d(x, weight, dilation=2), atol=1e-5, rtol=1e-5)


def test_shape_validation() -> None:
    x = torch.randn(1, 4, 5, 5)
    weight = torch.randn(3, 4, 3, 3)
    with pytest.raises(ValueError, match="offset"):
        modulated_deform_conv2d(
            x,
            torch.zeros(1, 18, 5, 5),
            torch.ones(1, 18, 5, 5),
            weight,
            deform_groups=2,
        )
    with pytest.raises(ValueError, match="deform_groups"):
        modulated_deform_conv2d(
            x,
            torch.zeros(1, 54, 5, 5),
            torch.ones(1, 27, 5, 5),
            weight,
            deform_groups=3,
        )


@pytest.mark.parametrize("with_bias", [False, True])
@pytest.mark.parametrize(("dilation", "groups"), [(1, 1), (2, 2)])
def test_module_initialises_to_plain_conv(dilation: int, groups: int, with_bias: bool) -> None:
    torch.manual_seed(5)
    layer = ModulatedDeformConv2d(C, OC, kernel_size=3, dilation=dilation, deform_groups=groups, bias=with_bias)
    assert (layer.kernel_size, layer.dilation, layer.deform_groups) == (
        3,
        dilation,
        groups,
    )
    assert layer.offset_conv.out_channels == groups * 27
    x = torch.randn(B, C, H, W)
    expected = F.conv2d(x, layer.weight, layer.bias, padding=dilation, dilation=dilation)
    torch.testing.assert_close(layer(x), expected, atol=1e-5, rtol=1e-5)


def _randomised_module(seed: int = 6) -> ModulatedDeformConv2d:
    torch.manual_seed(seed)
    layer = ModulatedDeformConv2d(8, 6, kernel_size=3, dilation=2, deform_groups=2, bias=True)
    with torch.no_grad():
        layer.offset_conv.weight.normal_(0.0, 0.3)
        layer.offset_conv.bias.copy_(0.3 * torch.randn_like(layer.offset_conv.bias))
        layer.bias.copy_(0.3 * torch.randn_like(layer.bias))
    return layer.eval()


def _rel_l2(a: Tensor, b: Tensor) -> float:
    return ((a.float() - b.float()).norm() / b.float().norm()).item()


def test_module_offsets_reach_the_output() -> None:
    # A non-zero offset branch must change the result; otherwise the ONNX and
    # autocast checks below could pass on what is secretly a plain conv.
    layer = _randomised_module()
    x = torch.randn(2, 8, 12, 16)
    plain = F.conv2d(x, layer.weight, layer.bias, padding=2, dilation=2)
    assert _rel_l2(layer(x), plain) > 0.05


def test_onnx_export_below_opset_19_is_refused(tmp_path) -> None:
    with warnings.catch_warnings(), pytest.raises(ValueError, match="opset 19"):
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            _randomised_module(), (torch.randn(1, 8, 12, 16),), str(tmp_path / "m.onnx"), opset_version=17, dynamo=False
        )


@pytest.mark.parametrize("dynamic", [False, True])
def test_onnx_export_matches_pytorch(tmp_path, dynamic: bool) -> None:
    import onnxruntime as ort

    layer = _randomised_module()
    x = torch.randn(2, 8, 12, 16)
    path = tmp_path / "mdcn.onnx"
    axes = {"x": {0: "b", 2: "h", 3: "w"}, "y": {0: "b", 2: "h", 3: "w"}}
    with warnings.catch_warnings():
        # dynamo=False selects the TorchScript exporter, which warns that it is legacy.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            layer,
            (x,),
            str(path),
            opset_version=19,
            dynamo=False,
            input_names=["x"],
            output_names=["y"],
            dynamic_axes=axes if dynamic else None,
        )
    import onnx

    assert "DeformConv" in {n.op_type for n in onnx.load(str(path)).graph.node}  # the runtime's own kernel
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    # A dynamic graph must also be right at a shape it was not traced with.
    inputs = [x, torch.randn(1, 8, 9, 21)] if dynamic else [x]
    for inp in inputs:
        (got,) = sess.run(None, {"x": inp.numpy()})
        with torch.no_grad():
            expected = layer(inp)
        assert got.shape == tuple(expected.shape)
        assert _rel_l2(torch.from_numpy(got), expected) < 1e-4


@pytest.mark.parametrize("groups", [1, 2])
def test_the_columns_export_form_matches_the_loop_reference(groups: int) -> None:
    """The ``columns`` ONNX form (GridSample, mask, MatMul) in onnxruntime equals the DCNv2 loop reference."""
    import onnx
    import onnxruntime as ort

    from easnet_search.export import onnx_bytes
    from easnet_search.ops.deform_conv import export_form

    x, offset, mask, weight, bias = _inputs(2, groups, True)

    class Op(torch.nn.Module):
        def forward(self, x: Tensor, offset: Tensor, mask: Tensor) -> Tensor:
            return modulated_deform_conv2d(x, offset, mask, weight, bias, padding=2, dilation=2, deform_groups=groups)

    with export_form("columns"):
        graph = onnx_bytes(Op(), (x, offset, mask), ["x", "offset", "mask"])
    assert "DeformConv" not in {n.op_type for n in onnx.load_from_string(graph).graph.node}
    sess = ort.InferenceSession(graph, providers=["CPUExecutionProvider"])
    (got,) = sess.run(None, {"x": x.numpy(), "offset": offset.numpy(), "mask": mask.numpy()})
    ref = reference_mdcn(x.double(), offset.double(), mask.double(), weight.double(), bias.double(), 2, 2, groups)
    assert float((torch.from_numpy(got).double() - ref).abs().max()) < 1e-5 * float(ref.abs().max())


def test_an_unknown_export_form_is_refused() -> None:
    from easnet_search.ops.deform_conv import export_form

    with pytest.raises(ValueError, match="columns"), export_form("im2col"):
        pass


def test_autocast_bf16_close_to_fp32() -> None:
    layer = _randomised_module()
    x = torch.randn(2, 8, 12, 16, requires_grad=True)
    ref = layer(x).detach()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = layer(x)
    assert out.dtype == torch.bfloat16
    assert _rel_l2(out, ref) < 2e-2
    out.float().square().mean().backward()
    assert x.grad is not None and torch.isfinite(x.grad).all()
    assert layer.offset_conv.weight.grad is not None


def test_bf16_inputs_without_autocast() -> None:
    layer = _randomised_module()
    x = torch.randn(2, 8, 12, 16)
    with torch.no_grad():
        ref = layer(x)
        out = layer.to(torch.bfloat16)(x.to(torch.bfloat16))
    assert out.dtype == torch.bfloat16
    assert _rel_l2(out, ref) < 2e-2


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu() -> None:  # (under either path)
    x, offset, mask, weight, bias = _inputs(2, 2, with_bias=True)
    kwargs = {"padding": 2, "dilation": 2, "deform_groups": 2}
    cpu = modulated_deform_conv2d(x, offset, mask, weight, bias, **kwargs)
    gpu = modulated_deform_conv2d(*(t.cuda() for t in (x, offset, mask, weight, bias)), **kwargs)
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-5, rtol=1e-5)


def test_eager_calls_gather_and_export_grid_sample(monkeypatch: pytest.MonkeyPatch, sampling_path: str) -> None:
    """Inference takes the gather path; tracing (ONNX export) and training take grid_sample."""
    from easnet_search.ops import deform_conv

    seen: list[str] = []
    gather, grid = deform_conv._columns_gather, deform_conv._columns_grid_sample
    monkeypatch.setattr(deform_conv, "_columns_gather", lambda *a: seen.append("gather") or gather(*a))
    monkeypatch.setattr(deform_conv, "_columns_grid_sample", lambda *a: seen.append("grid_sample") or grid(*a))
    layer = _randomised_module()
    x = torch.randn(1, 8, 12, 16)
    with torch.no_grad():
        layer(x)
        torch.jit.trace(layer, x, check_trace=False)
    layer(x)  # with gradients: grid_sample
    assert seen == ["gather", "grid_sample", "grid_sample"]
