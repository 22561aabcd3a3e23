"""Synthetic stereo generator: determinism, formats, disparity range and ground-truth correctness."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from easnet_search.data import MIN_DISP, SyntheticStereo, load_photo_textures

SIZE = (48, 96)
MAX_DISP = 32.0


def bilinear_row_sample(img: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``img`` [C, H, W] sampled at columns ``x`` [H, W] of each row (edge-clamped)."""
    _, h, w = img.shape
    x0 = np.floor(x).astype(int)
    f = x - x0
    rows = np.arange(h)[:, None]
    a = img[:, rows, np.clip(x0, 0, w - 1)]
    b = img[:, rows, np.clip(x0 + 1, 0, w - 1)]
    return a * (1 - f) + b * f


def test_photo_textures_load_offline() -> None:
    photos = load_photo_textures()
    assert {"astronaut", "camera", "coffee", "brick"} <= set(photos)
    for img in photos.values():
        assert img.dtype == np.float32 and 0.0 <= img.min() and img.max() <= 1.0
        assert img.ndim == 2 or img.shape[0] == 3


def test_format_and_range() -> None:
    ds = SyntheticStereo(3, size=SIZE, max_disp=MAX_DISP, seed=1)
    assert len(ds) == 3
    item = ds[0]
    assert set(item) == {"left", "right", "disp"}
    for key in ("left", "right"):
        assert item[key].shape == (3, *SIZE) and item[key].dtype == torch.float32
        assert 0.0 <= float(item[key].min()) and float(item[key].max()) <= 1.0
    disp = item["disp"]
    assert disp.shape == SIZE and disp.dtype == torch.float32
    assert float(disp.min()) >= MIN_DISP and float(disp.max()) <= MAX_DISP


def test_deterministic_per_seed_and_index() -> None:
    a = SyntheticStereo(4, size=SIZE, max_disp=MAX_DISP, seed=3)
    b = SyntheticStereo(4, size=SIZE, max_disp=MAX_DISP, seed=3)
    for i in (0, 2):
        x, y = a[i], b[i]
        for key in x:
            assert torch.equal(x[key], y[key])
    assert torch.equal(a[1]["left"], a[-3]["left"])
    assert not torch.equal(a[0]["left"], a[1]["left"])
    assert not torch.equal(a[0]["disp"], a[1]["disp"])
    other = SyntheticStereo(4, size=SIZE, max_disp=MAX_DISP, seed=4)
    assert not torch.equal(a[0]["disp"], other[0]["disp"])


def test_ground_truth_matches_right_view() -> None:
    """Without photometric changes, right(x - d) == left(x) wherever the match is visible."""
    ds = SyntheticStereo(6, size=SIZE, max_disp=MAX_DISP, seed=0, photometric=False)
    xs = np.arange(SIZE[1])[None, :]
    for i in range(len(ds)):
        s = ds.render(i)
        assert 0.3 < s.noc.mean() < 1.0  # occlusions exist, and most pixels are matched

        def median_error(offset: float, s=s) -> float:
            warped = bilinear_row_sample(s.right, xs - s.disp - offset)
            return float(np.median(np.abs(warped - s.left).max(axis=0)[s.noc]))

        exact = median_error(0.0)
        assert exact < 0.02, f"sample {i}: median error {exact:.4f}"
        # Textures are smooth-ish, so also demand that a one-pixel error in the ground truth would show.
        assert exact < 0.5 * min(median_error(-1.0), median_error(1.0)), f"sample {i}"


def test_right_disparity_is_consistent() -> None:
    """The right view's z-buffer points back at the same surface: disp(x_r + d_r) == d_r where both see it."""
    ds = SyntheticStereo(3, size=SIZE, max_disp=MAX_DISP, seed=5, photometric=False)
    for i in range(len(ds)):
        s = ds.render(i)
        xl = np.arange(SIZE[1])[None, :] + s.right_disp
        x0 = np.floor(xl).astype(int)
        rows = np.arange(SIZE[0])[:, None]
        inside = (x0 >= 0) & (x0 + 1 < SIZE[1])
        x0c, x1c = np.clip(x0, 0, SIZE[1] - 1), np.clip(x0 + 1, 0, SIZE[1] - 1)
        same = inside & (s.left_layer[rows, x0c] == s.right_layer) & (s.left_layer[rows, x1c] == s.right_layer)
        back = bilinear_row_sample(s.disp[None], xl)[0]
        # Planes are affine, so interpolating their disparity is exact up to float32 rounding.
        np.testing.assert_allclose(back[same], s.right_disp[same], atol=1e-3)


def test_background_only_is_a_plane() -> None:
    s = SyntheticStereo(1, size=SIZE, max_disp=MAX_DISP, layers=(0, 0), photo_textures=False).render(0)
    assert (s.left_layer == 0).all()
    yy, xx = np.mgrid[0 : SIZE[0], 0 : SIZE[1]]
    a = np.stack([np.ones(xx.size), xx.ravel(), yy.ravel()], axis=1)
    coef, *_ = np.linalg.lstsq(a, s.disp.ravel().astype(np.float64), rcond=None)
    assert np.abs(a @ coef - s.disp.ravel()).max() < 1e-3


def test_disparity_distribution() -> None:
    """Biased towards small disparities, yet reaching close to max_disp."""
    ds = SyntheticStereo(12, size=(32, 64), max_disp=MAX_DISP, seed=2, photometric=False, photo_textures=False)
    disp = np.stack([ds.render(i).disp for i in range(len(ds))])
    assert disp.max() > 0.85 * MAX_DISP
    assert np.median(disp) < 0.5 * MAX_DISP
    assert disp.min() >= MIN_DISP


def test_layers_and_textures_vary() -> None:
    ds = SyntheticStereo(4, size=SIZE, max_disp=MAX_DISP, seed=7)
    counts = [len(np.unique(ds.render(i).left_layer)) for i in range(len(ds))]
    assert max(counts) >= 4  # background plus several visible foreground layers
    assert float(ds[0]["left"].std()) > 0.05  # textured, not flat


def test_photometric_changes_views_independently() -> None:
    plain = SyntheticStereo(1, size=SIZE, max_disp=MAX_DISP, photometric=False)[0]
    noisy = SyntheticStereo(1, size=SIZE, max_disp=MAX_DISP, photometric=True)[0]
    assert torch.equal(plain["disp"], noisy["disp"])
    assert not torch.equal(plain["left"], noisy["left"])
    assert not torch.equal(plain["right"], noisy["right"])


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="length"):
        SyntheticStereo(-1)
    with pytest.raises(ValueError, match="size"):
        SyntheticStereo(1, size=(0, 10))
    with pytest.raises(ValueError, match="max_disp"):
        SyntheticStereo(1, max_disp=0.5)
    with pytest.raises(ValueError, match="layers"):
        SyntheticStereo(1, layers=(5, 2))
    with pytest.raises(IndexError):
        SyntheticStereo(2, size=SIZE)[2]


def test_dataloader_collates() -> None:
    ds = SyntheticStereo(4, size=(16, 32), max_disp=8.0)
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
    assert batch["left"].shape == (2, 3, 16, 32) and batch["disp"].shape == (2, 16, 32)
