"""Sparse pseudo-labels for real pairs without ground truth: OpenCV StereoSGBM disparities kept only where SGBM's own
left-right check passes (confidence-filtered classical disparities, as Tonioni et al., ICCV 2017, adapted DispNet).

OpenCV is optional (the ``sgbm`` extra): it is imported only when a pseudo-label is computed. Labels are computed
once per pair and cached as ``.npy`` files (float32, 0 = no label) in a folder of the run.
"""

from __future__ import annotations

import hashlib
import io
import logging
import math
from pathlib import Path

import numpy as np

from easnet_search.io import atomic_write_bytes

__all__ = ["cached_pseudo_label", "lr_check", "sgbm_disparity", "sgbm_pseudo_label"]

log = logging.getLogger(__name__)
#: a disparity passes the check when the other view's disparity at its match is within this many pixels
LR_TOLERANCE = 1.0


def _cv2():  # noqa: ANN202 - the cv2 module
    try:
        import cv2
    except ImportError:
        raise RuntimeError(
            "SGBM pseudo-labels need OpenCV: install the 'sgbm' extra (pip install 'easnet-search[sgbm]', "
            "which brings opencv-python-headless)"
        ) from None
    return cv2


def num_disparities(width: int, ndisp: int | None = None) -> int:
    """SGBM's disparity count: the scene's ``ndisp`` when known, else 192 x width / 960; rounded up to 16."""
    want = ndisp if ndisp else 192 * width / 960
    return max(16, 16 * math.ceil(want / 16))


def sgbm_disparity(left: np.ndarray, right: np.ndarray, num_disp: int) -> np.ndarray:
    """StereoSGBM (3-way, block 5, P1 8*25, P2 32*25, uniqueness 10, speckle 100/2: the real-pairs README's
    settings, without hole filling) on uint8 RGB ``[H, W, 3]`` images -> float32 ``[H, W]``, 0 where invalid."""
    cv2 = _cv2()
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=int(num_disp),
        blockSize=5,
        P1=8 * 25,
        P2=32 * 25,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        disp12MaxDiff=-1,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )
    raw = sgbm.compute(np.ascontiguousarray(left), np.ascontiguousarray(right)).astype(np.float32) / 16.0
    return np.where(raw > 0, raw, np.float32(0.0)).astype(np.float32)


def lr_check(disp_left: np.ndarray, disp_right: np.ndarray, tolerance: float = LR_TOLERANCE) -> np.ndarray:
    """Mask of left pixels whose disparity ``d`` (> 0) meets the right view's disparity at ``x - d`` (nearest
    column, > 0) within ``tolerance`` px."""
    h, w = disp_left.shape
    xs = np.arange(w, dtype=np.float32)[None, :]
    xr = np.rint(xs - disp_left).astype(np.intp)
    inside = (disp_left > 0) & (xr >= 0) & (xr < w)
    other = disp_right[np.arange(h)[:, None], np.clip(xr, 0, w - 1)]
    return inside & (other > 0) & (np.abs(other - disp_left) <= tolerance)


def sgbm_pseudo_label(left: np.ndarray, right: np.ndarray, num_disp: int) -> np.ndarray:
    """SGBM's left disparity where the left-right check passes, 0 elsewhere (uint8 RGB ``[H, W, 3]`` inputs); the
    right view's disparity is SGBM's answer on the mirrored pair, mirrored back."""
    d_left = sgbm_disparity(left, right, num_disp)
    d_right = sgbm_disparity(right[:, ::-1], left[:, ::-1], num_disp)[:, ::-1]
    return np.where(lr_check(d_left, d_right), d_left, np.float32(0.0)).astype(np.float32)


def cached_pseudo_label(left: np.ndarray, right: np.ndarray, num_disp: int, cache_dir: Path, name: str) -> np.ndarray:
    """:func:`sgbm_pseudo_label` of a pair, read from ``cache_dir`` when computed before for the same pixels."""
    digest = hashlib.sha256(left.tobytes() + right.tobytes() + str(num_disp).encode()).hexdigest()[:12]
    path = Path(cache_dir) / f"{name}-{digest}.npy"
    if path.is_file():
        return np.load(path)
    label = sgbm_pseudo_label(left, right, num_disp)
    buf = io.BytesIO()
    np.save(buf, label)
    atomic_write_bytes(path, buf.getvalue())
    log.info(
        "pseudo-label %s: %.1f %% of pixels kept (%d disparities)", name, 100 * float((label > 0).mean()), num_disp
    )
    return label
