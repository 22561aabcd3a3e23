"""OpenCV's StereoSGBM with the real-pairs README's settings: the classical matcher a CPU user would otherwise run.

Settings (``../shared/data/real-pairs/README.md``, and ``sgbm-baseline.txt`` beside it measured with them):
3-way mode, block 5, P1 = 8*25, P2 = 32*25, uniqueness 10, speckle window 100 and range 2, numDisparities =
192 * width / 960 rounded up to 16, and the pixels SGBM leaves invalid filled from the nearer background
neighbour. It matches the grey images (OpenCV's RGB-to-grey): P1 = 8 * 25 is OpenCV's rule for one channel, and
on grey its EPE on every pair is the baseline file's to 0.01 px (on RGB it differs by up to 5 px). OpenCV is the optional extra ``sgbm`` (``opencv-python-headless``), never a core dependency.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import torch

from easnet_search.extras import require

__all__ = [
    "SGBM_EXTRA",
    "fill_holes",
    "num_disparities",
    "sgbm_disparity",
    "sgbm_predict",
]

log = logging.getLogger(__name__)

SGBM_EXTRA = "sgbm"
BLOCK_SIZE = 5
P1 = 8 * BLOCK_SIZE**2
P2 = 32 * BLOCK_SIZE**2
UNIQUENESS = 10
SPECKLE_WINDOW = 100
SPECKLE_RANGE = 2
#: the network's range (192 px at 960 px wide) scaled to the image's width, so both search the same range
BASE_DISPARITIES, BASE_WIDTH = 192, 960


def _cv2() -> Any:
    return require("cv2", SGBM_EXTRA, "opencv-python-headless", "the SGBM baseline (--baseline sgbm)")


def num_disparities(width: int) -> int:
    """SGBM's disparity range for an image ``width`` px wide: ``192 * width / 960`` rounded up to a multiple of 16."""
    if width <= 0:
        raise ValueError(f"image width must be positive, got {width}")
    return 16 * max(1, math.ceil(BASE_DISPARITIES * width / BASE_WIDTH / 16))


def fill_holes(disp: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``disp`` with each invalid pixel set to the smaller of the nearest valid disparities to its left and right
    in its row (the background side of an occlusion); a row with no valid pixel becomes 0."""
    disp = np.asarray(disp, np.float32)
    valid = np.asarray(valid, bool)
    if disp.shape != valid.shape or disp.ndim != 2:
        raise ValueError(f"disparity {disp.shape} and validity {valid.shape} must be the same [H, W] shape")
    w = disp.shape[1]
    cols = np.arange(w)[None, :]
    # index of the nearest valid pixel at or left of each column (-1: none), and at or right of it (w: none)
    left_idx = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right_idx = np.minimum.accumulate(np.where(valid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    left_val = np.where(left_idx >= 0, np.take_along_axis(disp, np.clip(left_idx, 0, w - 1), 1), np.inf)
    right_val = np.where(right_idx < w, np.take_along_axis(disp, np.clip(right_idx, 0, w - 1), 1), np.inf)
    filled = np.minimum(left_val, right_val)
    filled = np.where(np.isfinite(filled), filled, 0.0)
    return np.where(valid, disp, filled).astype(np.float32)


def _as_uint8_hwc(image: torch.Tensor | np.ndarray) -> np.ndarray:
    """``[3, H, W]`` RGB in [0, 1] (torch or numpy) -> ``[H, W, 3]`` uint8, as the PNG held it."""
    arr = image.detach().cpu().numpy() if isinstance(image, torch.Tensor) else np.asarray(image)
    if arr.ndim != 3 or arr.shape[0] != 3:
        raise ValueError(f"expected an RGB image [3, H, W], got shape {arr.shape}")
    return np.ascontiguousarray(np.clip(np.rint(arr.transpose(1, 2, 0) * 255.0), 0, 255).astype(np.uint8))


def sgbm_disparity(left: np.ndarray, right: np.ndarray, disparities: int | None = None) -> np.ndarray:
    """StereoSGBM's disparity of uint8 ``[H, W, 3]`` (or ``[H, W]``) images, holes filled; float32 ``[H, W]`` px.

    ``disparities`` defaults to :func:`num_disparities` of the width. ``MissingExtra`` without OpenCV."""
    cv2 = _cv2()
    if left.shape != right.shape or left.dtype != np.uint8 or right.dtype != np.uint8:
        raise ValueError(
            f"SGBM needs two uint8 images of one shape, got {left.shape} {left.dtype} and {right.shape} {right.dtype}"
        )
    n = disparities if disparities is not None else num_disparities(left.shape[1])
    if n <= 0 or n % 16:
        raise ValueError(f"SGBM's number of disparities must be a positive multiple of 16, got {n}")
    matcher = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=n,
        blockSize=BLOCK_SIZE,
        P1=P1,
        P2=P2,
        uniquenessRatio=UNIQUENESS,
        speckleWindowSize=SPECKLE_WINDOW,
        speckleRange=SPECKLE_RANGE,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    # fixed point with 4 fractional bits; invalid pixels (unmatched, speckles, the left border) come out negative
    raw = matcher.compute(left, right).astype(np.float32) / 16.0
    return fill_holes(raw, raw >= 0)


def sgbm_predict(left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, str]:
    """The ``sgbm`` baseline: ``[3, H, W]`` RGB in [0, 1] -> (disparity ``[H, W]``, label naming its range)."""
    cv2 = _cv2()
    l8 = cv2.cvtColor(_as_uint8_hwc(left), cv2.COLOR_RGB2GRAY)
    r8 = cv2.cvtColor(_as_uint8_hwc(right), cv2.COLOR_RGB2GRAY)
    n = num_disparities(l8.shape[1])
    disp = sgbm_disparity(l8, r8, n)
    log.debug("SGBM with %d disparities at %dx%d", n, l8.shape[0], l8.shape[1])
    return torch.from_numpy(disp), f"SGBM ({n} disparities)"
