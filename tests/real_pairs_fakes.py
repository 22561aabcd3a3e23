"""Tiny real-pairs folders written into tmp_path: textured pairs with a known disparity, in the shared data's layout
(the shared pairs themselves are never copied into the repository or the package)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from easnet_search.data.readers import write_pfm

SIZE = (48, 96)


def textured_pair(size: tuple[int, int], disp: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """uint8 ``[H, W, 3]`` left and right images of a random texture seen ``disp`` px apart (left(x) = right(x - d))."""
    h, w = size
    rng = np.random.default_rng(seed)
    # blocks of 2x2 px: texture SGBM's 5x5 windows can match, coarse enough to survive a bilinear resize
    coarse = rng.integers(0, 256, (h // 2 + 1, (w + disp) // 2 + 1, 1), dtype=np.uint8)
    wide = np.repeat(np.repeat(coarse, 2, 0), 2, 1)[:h, : w + disp]
    right = np.repeat(wide[:, disp : disp + w], 3, axis=2)
    left = np.repeat(wide[:, :w], 3, axis=2)
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


def write_pair(
    folder: Path,
    disp: np.ndarray | float = 8.0,
    dataset: str | None = "kitti2015",
    size: tuple[int, int] = SIZE,
    mask: np.ndarray | None = None,
    real: bool | None = True,
    seed: int = 0,
) -> Path:
    """One pair folder: ``left.png``, ``right.png``, ``disp.pfm`` (``disp``: an array, or a constant), and a
    ``mask-nonocc.png`` (bool array, True = 255) and ``source.json`` when given."""
    folder.mkdir(parents=True, exist_ok=True)
    gt = np.full(size, float(disp), np.float32) if np.isscalar(disp) else np.asarray(disp, np.float32)
    shift = int(np.nanmax(np.where(np.isfinite(gt), gt, 0))) if np.isfinite(gt).any() else 0
    left, right = textured_pair(size, max(shift, 1), seed)
    Image.fromarray(left).save(folder / "left.png")
    Image.fromarray(right).save(folder / "right.png")
    write_pfm(folder / "disp.pfm", gt)
    if mask is not None:
        Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(folder / "mask-nonocc.png")
    if dataset is not None:
        source: dict = {"dataset": dataset, "scene": folder.name}
        if real is not None:
            source["real"] = real
        (folder / "source.json").write_text(json.dumps(source))
    return folder


def make_real_pairs(root: Path) -> Path:
    """Four pairs, one per benchmark: ETH3D (dense), KITTI (sparse, inf = no GT), Middlebury (with a mask),
    FlyingThings3D (synthetic). Every ground-truth pixel is 8 px but the KITTI pair's, which is 6 px."""
    w = SIZE[1]
    sparse = np.full(SIZE, np.inf, np.float32)
    sparse[::2, ::3] = 6.0
    mask = np.ones(SIZE, bool)
    mask[:, : w // 4] = False
    write_pair(root / "eth3d-playground", 8.0, "eth3d", seed=1)
    write_pair(root / "kitti2015-000000_10", sparse, "kitti2015", seed=2)
    write_pair(root / "middlebury2014Q-Piano", 8.0, "middlebury2014Q", mask=mask, seed=3)
    write_pair(root / "sceneflow-flyingthings3d-A", 8.0, "sceneflow-flyingthings3d", real=False, seed=4)
    return root
