"""The synthetic object world: exact disparity, consistent occlusions, the disparity range, camera nuisances."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from easnet_search.data import MIN_DISP, SyntheticStereo
from easnet_search.data.synth_objects import SYNTHETIC_WORLDS, ObjectStereo, SyntheticMix, default_max_disp
from easnet_search.data.synth_photometric import camera_nuisances, shift_rows
from easnet_search.data.synth_surfaces import MAX_SLOPE, Quadric

SIZE = (64, 128)
MAX_DISP = 40.0


def _row_sample(img: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``img`` [C, H, W] sampled at columns ``x`` [H, W] of each row (linear, edge-clamped)."""
    _, h, w = img.shape
    x0 = np.floor(x).astype(int)
    f = x - x0
    rows = np.arange(h)[:, None]
    return img[:, rows, np.clip(x0, 0, w - 1)] * (1 - f) + img[:, rows, np.clip(x0 + 1, 0, w - 1)] * f


def _clean(n: int, seed: int = 0) -> ObjectStereo:
    return ObjectStereo(n, size=SIZE, max_disp=MAX_DISP, seed=seed, photometric=False)


def test_quadric_inverse_and_range_are_exact() -> None:
    rng = np.random.default_rng(0)
    box = (-5.0, 3.0, 70.0, 50.0)
    for _ in range(20):
        terms = tuple(rng.uniform(-1, 1, 2)) + tuple(rng.uniform(-0.02, 0.02, 3))
        q = Quadric.fit(float(rng.uniform(5, 35)), terms, box, MAX_DISP)
        xs, ys = np.meshgrid(np.linspace(box[0], box[2], 200), np.linspace(box[1], box[3], 150))
        d = q.at(xs.astype(np.float32), ys.astype(np.float32))
        lo, hi = q.range_over(box)
        assert MIN_DISP <= lo <= d.min() + 1e-3 and d.max() - 1e-3 <= hi <= MAX_DISP
        assert q.slope_range(box)[1] <= MAX_SLOPE + 1e-6
        back = q.left_x((xs - d).astype(np.float32), ys.astype(np.float32))
        np.testing.assert_allclose(back, xs, atol=2e-3)


def test_ground_truth_warps_right_onto_left() -> None:
    """Without nuisances, right(x - d) == left(x) on non-occluded pixels, and a 1 px error in d would show."""
    ds = _clean(6)
    xs = np.arange(SIZE[1])[None, :]
    for i in range(len(ds)):
        s = ds.render(i)
        assert 0.3 < s.noc.mean() < 1.0
        assert np.isfinite(s.right).all() and np.isfinite(s.right_disp).all()

        def median_error(offset: float, s=s) -> float:
            warped = _row_sample(s.right, xs - s.disp - offset)
            return float(np.median(np.abs(warped - s.left).max(axis=0)[s.noc]))

        exact = median_error(0.0)
        assert exact < 0.02, f"scene {i}: median error {exact:.4f}"
        assert exact < 0.5 * min(median_error(-1.0), median_error(1.0)), f"scene {i}"


def test_occlusion_mask_agrees_with_the_right_view() -> None:
    """A matched pixel's surface is what the right view shows there; an unmatched one inside the view and inside its
    surface (not on a sub-pixel sliver the right view's pixel centres miss) is hidden behind something at least as
    near: a surface never shows through a nearer one."""
    ds = _clean(4, seed=3)
    h, w = SIZE
    rows = np.arange(h)[:, None]
    for i in range(len(ds)):
        s = ds.render(i)
        xr = np.arange(w)[None, :] - s.disp
        seen = _row_sample(s.right_disp[None], xr)[0]
        # linear interpolation of a curved surface's right-view disparity: exact on planes, close on quadrics
        gap = np.abs(seen - s.disp)[s.noc]
        assert np.percentile(gap, 99) < 0.05 and gap.max() < 0.3
        inside = (xr >= 0) & (xr <= w - 1)
        i0 = np.clip(np.floor(xr).astype(int), 0, w - 1)
        i1 = np.clip(i0 + 1, 0, w - 1)
        ids = np.pad(s.left_layer, 1, mode="edge")
        interior = np.all(
            [ids[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] == s.left_layer for dy in (-1, 0, 1) for dx in (-1, 0, 1)],
            axis=0,
        )
        hidden = inside & interior & ~s.noc & (s.right_layer[rows, i0] == s.right_layer[rows, i1])
        assert hidden.any()
        nearest = np.maximum(s.right_disp[rows, i0], s.right_disp[rows, i1])
        assert (nearest[hidden] >= s.disp[hidden] - 0.05).all()


def test_disparity_range_is_honoured() -> None:
    ds = ObjectStereo(8, size=SIZE, max_disp=MAX_DISP, seed=1)
    tops = []
    for i in range(len(ds)):
        d = ds[i]["disp"]
        assert float(d.min()) >= MIN_DISP and float(d.max()) <= MAX_DISP
        tops.append(float(d.max()))
    assert max(tops) > 0.75 * MAX_DISP
    assert default_max_disp(960) == 192.0 and ObjectStereo(1, size=(270, 480)).max_disp == 96.0


def test_camera_nuisances_differ_between_views_and_shift_at_most_a_pixel() -> None:
    rng = np.random.default_rng(0)
    img = rng.random((3, 16, 24), dtype=np.float32)
    np.testing.assert_allclose(shift_rows(img, 1.0)[:, :-1], img[:, 1:], atol=1e-6)
    np.testing.assert_allclose(shift_rows(img, 0.0), img)
    shifts = []
    for seed in range(40):
        left, right, dy = camera_nuisances(img.copy(), img.copy(), np.random.default_rng(seed))
        assert left.shape == right.shape == img.shape and 0 <= left.min() and right.max() <= 1
        assert not np.allclose(left, right)
        shifts.append(dy)
    assert max(abs(s) for s in shifts) <= 1.0 and any(shifts) and not all(shifts)


def test_scenes_are_deterministic_and_vary() -> None:
    a, b = ObjectStereo(3, size=SIZE, seed=2), ObjectStereo(3, size=SIZE, seed=2)
    assert torch.equal(a[1]["left"], b[1]["left"]) and torch.equal(a[1]["disp"], b[1]["disp"])
    assert not torch.equal(a[0]["disp"], a[1]["disp"])


def test_the_mix_draws_both_worlds_at_its_share() -> None:
    layered = SyntheticStereo(200, size=SIZE, max_disp=MAX_DISP)
    objects = ObjectStereo(200, size=SIZE, max_disp=MAX_DISP)
    mix = SyntheticMix([layered, objects], [0.7, 0.3], seed=0)
    picks = [mix.world_of(i) for i in range(200)]
    assert 0.2 < np.mean(picks) < 0.4
    first_object = picks.index(1)
    assert torch.equal(mix[first_object]["disp"], objects[first_object]["disp"])
    assert set(SYNTHETIC_WORLDS) == {"layers", "objects"}
    with pytest.raises(ValueError):
        SyntheticMix([layered], [0.0])


def test_the_object_world_is_a_dataset_spec() -> None:
    from easnet_search.data import make_dataset

    ds = make_dataset("synthetic-objects:2")
    assert isinstance(ds, ObjectStereo) and len(ds) == 2
    with pytest.raises(ValueError, match="synthetic-objects:<length>"):
        make_dataset("synthetic-objects:many")
