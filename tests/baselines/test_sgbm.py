"""The SGBM baseline: its disparity range, its hole filling by hand, and OpenCV on a tiny synthetic pair."""

from __future__ import annotations

import re
import sys

import numpy as np
import pytest
import torch
from real_pairs_fakes import textured_pair
from shared_data import SHARED, needs

from easnet_search.baselines import BASELINES, baseline
from easnet_search.baselines.sgbm import fill_holes, num_disparities, sgbm_disparity, sgbm_predict
from easnet_search.extras import MissingExtra


@pytest.mark.parametrize(
    ("width", "expected"),
    # the shared pairs' widths and the ranges sgbm-baseline.txt names for them; 960 is the network's own 192
    [(941, 192), (960, 192), (1242, 256), (671, 144), (718, 144), (735, 160), (738, 160), (80, 16), (1, 16)],
)
def test_num_disparities_is_192_per_960_rounded_up_to_16(width: int, expected: int) -> None:
    assert num_disparities(width) == expected


def test_fill_holes_takes_the_nearer_background_neighbour() -> None:
    disp = np.array(
        [
            [0.0, 5.0, 0.0, 9.0, 0.0, 0.0, 3.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 7.0, 0.0, 0.0, 2.0, 0.0, 0.0],
        ],
        np.float32,
    )
    valid = disp > 0
    expected = np.array(
        [
            # left border: only a right neighbour; between 5 and 9: 5; between 9 and 3: 3; right border: 3
            [5.0, 5.0, 5.0, 9.0, 3.0, 3.0, 3.0, 3.0],
            [0.0] * 8,  # no valid pixel in the row
            [7.0, 7.0, 7.0, 2.0, 2.0, 2.0, 2.0, 2.0],
        ],
        np.float32,
    )
    np.testing.assert_array_equal(fill_holes(disp, valid), expected)
    with pytest.raises(ValueError, match="shape"):
        fill_holes(disp, valid[:, :3])


def test_registry_and_unknown_name() -> None:
    assert baseline("SGBM") is BASELINES["sgbm"]
    with pytest.raises(ValueError, match="unknown baseline 'census'.*sgbm"):
        baseline("census")


@pytest.mark.parametrize("shift", [4, 9])
def test_sgbm_finds_a_constant_shift(shift: int) -> None:
    pytest.importorskip("cv2")
    left, right = textured_pair((48, 128), shift, seed=shift)
    disp = sgbm_disparity(left, right)
    assert disp.shape == (48, 128) and disp.dtype == np.float32
    inner = disp[4:-4, 24:-4]  # off the borders SGBM cannot match (the first 16 columns) and the window's rim
    assert np.median(inner) == pytest.approx(shift, abs=0.25)
    assert np.mean(np.abs(inner - shift) > 1) < 0.05
    assert (disp >= 0).all()  # holes filled, no negative "invalid" left


def test_sgbm_predict_takes_the_packages_images() -> None:
    pytest.importorskip("cv2")
    left, right = textured_pair((48, 96), 6, seed=0)
    as_tensor = [torch.from_numpy(x.transpose(2, 0, 1).astype(np.float32) / 255.0) for x in (left, right)]
    disp, label = sgbm_predict(*as_tensor)
    assert disp.shape == (48, 96) and label == "SGBM (32 disparities)"
    assert float(disp[4:-4, 24:-4].median()) == pytest.approx(6, abs=0.25)
    with pytest.raises(ValueError, match="uint8"):
        sgbm_disparity(left.astype(np.float32), right)
    with pytest.raises(ValueError, match="multiple of 16"):
        sgbm_disparity(left, right, 20)


def test_without_opencv_the_error_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # what an absent package looks like to import
    left = np.zeros((16, 32, 3), np.uint8)
    with pytest.raises(MissingExtra, match=r"easnet-search\[sgbm\]"):
        sgbm_disparity(left, left)


def test_the_readmes_settings_reach_opencv(monkeypatch: pytest.MonkeyPatch) -> None:
    cv2 = pytest.importorskip("cv2")
    seen: dict = {}
    real = cv2.StereoSGBM_create

    def record(**kwargs: object) -> object:
        seen.update(kwargs)
        return real(**kwargs)

    monkeypatch.setattr(cv2, "StereoSGBM_create", record)
    left, right = textured_pair((48, 200), 4)
    sgbm_disparity(left, right)
    assert seen == {
        "minDisparity": 0,
        "numDisparities": 48,  # 192 * 200 / 960 = 40, rounded up to 48
        "blockSize": 5,
        "P1": 8 * 25,
        "P2": 32 * 25,
        "uniquenessRatio": 10,
        "speckleWindowSize": 100,
        "speckleRange": 2,
        "mode": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    }


def test_the_baseline_matches_grey_images() -> None:
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(5)
    left, right = textured_pair((48, 96), 5)
    # colour the texture differently per channel: matching RGB would differ from matching its grey
    tint = rng.uniform(0.3, 1.0, 3).astype(np.float32)
    left, right = ((x * tint).astype(np.uint8) for x in (left, right))
    grey = [cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in (left, right)]
    as_tensor = [torch.from_numpy(x.transpose(2, 0, 1).astype(np.float32) / 255.0) for x in (left, right)]
    np.testing.assert_array_equal(sgbm_predict(*as_tensor)[0].numpy(), sgbm_disparity(*grey))


REAL_PAIRS = SHARED / "data" / "real-pairs"


@needs(REAL_PAIRS / "sgbm-baseline.txt", "the real pairs and their SGBM baseline")
@pytest.mark.parametrize("pair", ["eth3d-playground_1l", "middlebury2014Q-Piano"])
def test_the_shared_baseline_file_is_reproduced(pair: str) -> None:
    pytest.importorskip("cv2")
    from easnet_search.data.real_pairs import load_real_pair

    line = next(x for x in (REAL_PAIRS / "sgbm-baseline.txt").read_text().splitlines() if x.startswith(pair + ":"))
    expected = float(re.search(r"EPE ([0-9.]+) px", line).group(1))
    real = load_real_pair(REAL_PAIRS / pair)
    disp, _ = sgbm_predict(real.left, real.right)
    valid = real.disp > 0
    assert float((disp - real.disp).abs()[valid].mean()) == pytest.approx(expected, abs=0.01)
