"""Self-supervised losses on hand-made pairs, and SGBM pseudo-labels with their left-right check."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from easnet_search.data.synth_objects import ObjectStereo
from easnet_search.train.pseudo_labels import lr_check, num_disparities, sgbm_disparity, sgbm_pseudo_label
from easnet_search.train.selfsup import (
    lr_consistency_loss,
    mirror_pair,
    photometric_loss,
    smoothness_loss,
    warp,
)

H, W, SHIFT = 24, 64, 3


def _pair() -> tuple[torch.Tensor, torch.Tensor]:
    """A textured fronto-parallel surface at disparity SHIFT: left(x) = right(x - SHIFT)."""
    g = torch.Generator().manual_seed(0)
    wide = torch.rand(1, 3, H, W + SHIFT, generator=g)
    return wide[..., :W].contiguous(), wide[..., SHIFT:].contiguous()


def _const(value: float) -> torch.Tensor:
    return torch.full((1, H, W), float(value))


def test_warp_samples_at_exact_pixel_centres() -> None:
    img = torch.arange(W, dtype=torch.float32).view(1, 1, 1, W).expand(1, 1, H, W)
    out, inside = warp(img, _const(2.5), -1)
    np.testing.assert_allclose(out[0, 0, 0, 3:].numpy(), np.arange(3, W) - 2.5, atol=1e-4)
    assert not inside[0, 0, :3].any() and inside[0, 0, 3:].all()


def test_photometric_loss_is_zero_for_a_perfect_warp_and_positive_when_shifted() -> None:
    left, right = _pair()
    assert float(photometric_loss(left, right, _const(SHIFT))) < 1e-4
    for wrong in (SHIFT - 1, SHIFT + 1, 0):
        assert float(photometric_loss(left, right, _const(wrong))) > 0.05
    # the mirrored pair is a proper pair too: the right view's disparity of a fronto-parallel surface is the same
    m_left, m_right = mirror_pair(left, right)
    assert float(photometric_loss(m_left, m_right, _const(SHIFT))) < 1e-4
    assert float(photometric_loss(right, left, _const(SHIFT))) > 0.05  # swapped without mirroring: wrong


def test_lr_consistency_is_zero_when_consistent_and_positive_when_not() -> None:
    ramp = torch.linspace(5, 9, W).view(1, 1, W).expand(1, H, W).contiguous()
    assert float(lr_consistency_loss(_const(4), _const(4))) < 1e-6
    assert float(lr_consistency_loss(_const(4), _const(6))) == pytest.approx(2.0, abs=1e-4)
    assert float(lr_consistency_loss(ramp, _const(4))) > 1.0


def test_lr_consistency_of_an_exact_synthetic_scene_is_small() -> None:
    s = ObjectStereo(1, size=(48, 96), max_disp=24.0, seed=4, photometric=False).render(0)
    left, right = torch.from_numpy(s.disp)[None], torch.from_numpy(s.right_disp)[None]
    assert float(lr_consistency_loss(left, right)) < 0.5 * float(lr_consistency_loss(left, right + 2.0))


def test_smoothness_is_zero_for_a_constant_and_excused_at_image_edges() -> None:
    flat = torch.full((1, 3, H, W), 0.5)
    edge = flat.clone()
    edge[..., W // 2 :] = 1.0
    step = _const(4)
    step[..., W // 2 :] = 8
    assert float(smoothness_loss(_const(4), flat)) == 0.0
    assert float(smoothness_loss(step, flat)) > float(smoothness_loss(step, edge)) > 0.0


def test_lr_check_keeps_only_consistent_pixels() -> None:
    left = np.full((4, 10), 2.0, np.float32)
    right = np.full((4, 10), 2.0, np.float32)
    right[1, 3] = 5.0  # left pixel (1, 5) lands on right (1, 3)
    left[2, 7] = 0.0  # no disparity: never kept
    kept = lr_check(left, right)
    assert not kept[:, :2].any()  # their match falls outside the right image
    assert not kept[1, 5] and not kept[2, 7]
    assert kept[0, 2:].all() and kept[3, 2:].all()


def test_sgbm_pseudo_labels_are_sparse_and_right_where_kept() -> None:
    """The left-right check drops a good share of SGBM's answers, and more of its wrong ones than of its right ones."""
    pytest.importorskip("cv2")
    bad = {"raw": [], "kept": []}
    for seed in (7, 8, 9):
        s = ObjectStereo(1, size=(96, 192), max_disp=40.0, seed=seed, photometric=False).render(0)
        left = np.rint(s.left.transpose(1, 2, 0) * 255).astype(np.uint8)
        right = np.rint(s.right.transpose(1, 2, 0) * 255).astype(np.uint8)
        n = num_disparities(192, 40)
        raw, label = sgbm_disparity(left, right, n), sgbm_pseudo_label(left, right, n)
        assert ((label > 0) <= (raw > 0)).all() and 0.2 < (label > 0).mean() < 0.9 * (raw > 0).mean()
        for name, d in (("raw", raw), ("kept", label)):
            bad[name] += list(np.abs(d - s.disp)[d > 0] > 3)
        assert np.median(np.abs(label - s.disp)[label > 0]) < 1.0
    assert np.mean(bad["kept"]) < 0.8 * np.mean(bad["raw"])


def test_pseudo_labels_without_opencv_name_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)
    img = np.zeros((8, 32, 3), np.uint8)
    with pytest.raises(RuntimeError, match="sgbm"):
        sgbm_pseudo_label(img, img, 16)
