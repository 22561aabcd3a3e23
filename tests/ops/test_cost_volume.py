"""The matmul/skew correlation volume against the plain per-disparity loop that defines it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from easnet_search.ops.cost_volume import correlation_volume, correlation_volume_reference

# (W, max_disp): max_disp below, equal to and above W, the network's 64/32/16/8, degenerate 1s
CASES = [(1, 1), (1, 4), (5, 3), (8, 8), (7, 12), (16, 64), (10, 9), (3, 64), (32, 16), (24, 8), (40, 32), (6, 1)]


def _inputs(seed: int, w: int, dtype: torch.dtype = torch.float64) -> tuple[torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(seed)
    b, c, h = int(rng.integers(1, 4)), int(rng.integers(1, 9)), int(rng.integers(1, 6))
    g = torch.Generator().manual_seed(seed)
    left = torch.randn(b, c, h, w, generator=g, dtype=dtype)
    right = torch.randn(b, c, h, w, generator=g, dtype=dtype)
    return left, right


def _naive(left: torch.Tensor, right: torch.Tensor, max_disp: int) -> torch.Tensor:
    """C(d, h, w) = mean_c L(c, h, w) * R(c, h, w - d), zero where w - d < 0, element by element."""
    b, _, h, w = left.shape
    out = torch.zeros(b, max_disp, h, w, dtype=left.dtype)
    for d in range(max_disp):
        for x in range(d, w):
            out[:, d, :, x] = (left[:, :, :, x] * right[:, :, :, x - d]).mean(1)
    return out


@pytest.mark.parametrize(("w", "max_disp"), CASES)
def test_fast_equals_loop_reference(w: int, max_disp: int) -> None:
    left, right = _inputs(w * 1000 + max_disp, w)
    fast = correlation_volume(left, right, max_disp)
    ref = correlation_volume_reference(left, right, max_disp)
    b, _, h, _ = left.shape
    assert fast.shape == (b, max_disp, h, w)
    assert fast.dtype == left.dtype
    torch.testing.assert_close(fast, ref, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(("w", "max_disp"), [(1, 4), (5, 3), (7, 12), (10, 9)])
def test_loop_reference_matches_definition(w: int, max_disp: int) -> None:
    left, right = _inputs(w + 17 * max_disp, w)
    torch.testing.assert_close(correlation_volume_reference(left, right, max_disp), _naive(left, right, max_disp))
    torch.testing.assert_close(correlation_volume(left, right, max_disp), _naive(left, right, max_disp))


@pytest.mark.parametrize(("w", "max_disp"), [(7, 12), (16, 8), (3, 64)])
def test_invalid_region_is_exactly_zero(w: int, max_disp: int) -> None:
    # positive features: any leaked value would be non-zero
    left, right = _inputs(99 + w, w)
    left, right = left.abs() + 1, right.abs() + 1
    vol = correlation_volume(left, right, max_disp)
    for d in range(max_disp):
        assert torch.all(vol[:, d, :, : min(d, w)] == 0), d
        assert torch.all(vol[:, d, :, d:] > 0), d


def test_float32_matches_reference() -> None:
    left, right = _inputs(5, 48, dtype=torch.float32)
    torch.testing.assert_close(
        correlation_volume(left, right, 64), correlation_volume_reference(left, right, 64), rtol=1e-5, atol=1e-6
    )


def test_non_contiguous_inputs() -> None:
    left, right = _inputs(11, 20)
    lt = left.transpose(2, 3).contiguous().transpose(2, 3)
    rt = right[..., :].permute(0, 1, 3, 2).contiguous().permute(0, 1, 3, 2)
    assert not lt.is_contiguous()
    torch.testing.assert_close(correlation_volume(lt, rt, 16), correlation_volume_reference(left, right, 16))


def test_identical_features_peak_at_true_shift() -> None:
    g = torch.Generator().manual_seed(3)
    right = torch.randn(1, 16, 4, 40, generator=g, dtype=torch.float64)
    shift = 5
    left = torch.zeros_like(right)
    left[..., shift:] = right[..., :-shift]
    vol = correlation_volume(left, right, 12)
    best = vol[..., 12:].argmax(1)  # columns where every candidate is valid
    assert torch.all(best == shift)


@pytest.mark.parametrize(("w", "max_disp"), [(5, 3), (7, 12), (16, 8), (1, 2)])
def test_gradient_flows_and_matches_reference(w: int, max_disp: int) -> None:
    left, right = _inputs(300 + w, w)
    upstream = torch.randn(
        left.size(0), max_disp, left.size(2), w, dtype=left.dtype, generator=torch.Generator().manual_seed(1)
    )
    grads = []
    for fn in (correlation_volume, correlation_volume_reference):
        lt = left.clone().requires_grad_(True)
        rt = right.clone().requires_grad_(True)
        (fn(lt, rt, max_disp) * upstream).sum().backward()
        assert lt.grad is not None and rt.grad is not None
        grads.append((lt.grad, rt.grad))
    torch.testing.assert_close(grads[0][0], grads[1][0])
    torch.testing.assert_close(grads[0][1], grads[1][1])
    assert grads[0][0].abs().sum() > 0 and grads[0][1].abs().sum() > 0


def test_gradcheck() -> None:
    left, right = _inputs(42, 6)
    left = left[:1, :2, :2].clone().requires_grad_(True)
    right = right[:1, :2, :2].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a, b: correlation_volume(a, b, 8), (left, right))
