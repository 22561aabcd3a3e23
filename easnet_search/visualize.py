"""Colour-mapped disparity and error images."""

from __future__ import annotations

import io
import os

import numpy as np

from easnet_search.io import atomic_write_bytes


def colorize_disparity(disp: np.ndarray, max_disp: float | None = None) -> np.ndarray:
    """``[H, W]`` disparity -> ``[H, W, 3]`` uint8 RGB with matplotlib's ``turbo`` map (near = warm)."""
    from matplotlib import colormaps

    if disp.ndim != 2:
        raise ValueError(f"disparity must be 2-D [H, W], got shape {disp.shape}")
    top = float(max_disp) if max_disp else float(np.nanpercentile(disp, 99.5)) or 1.0
    norm = np.clip(np.nan_to_num(disp, nan=0.0) / max(top, 1e-6), 0.0, 1.0)
    return (colormaps["turbo"](norm)[..., :3] * 255).astype(np.uint8)


def save_disparity_png(path: str | os.PathLike[str], disp: np.ndarray, max_disp: float | None = None) -> None:
    """Write the colour-mapped ``disp`` as a PNG, atomically."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(colorize_disparity(disp, max_disp)).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


#: the error (px) at the top of the error map's scale: 3 px is the benchmarks' bad-3 threshold, at its middle
ERROR_SCALE = 6.0
NO_GT = (0, 0, 0)


def colorize_error(pred: np.ndarray, gt: np.ndarray, scale: float = ERROR_SCALE) -> np.ndarray:
    """``|pred - gt|`` as ``[H, W, 3]`` uint8 RGB, green (0 px) to red (``scale`` px and above); black where ``gt``
    has no ground truth (0 or not finite)."""
    from matplotlib import colormaps

    if pred.shape != gt.shape or pred.ndim != 2:
        raise ValueError(f"prediction {pred.shape} and ground truth {gt.shape} must be the same [H, W] shape")
    valid = np.isfinite(gt) & (gt > 0)
    err = np.where(valid, np.abs(np.nan_to_num(pred) - np.where(valid, gt, 0.0)), 0.0)
    rgb = (colormaps["RdYlGn_r"](np.clip(err / scale, 0.0, 1.0))[..., :3] * 255).astype(np.uint8)
    rgb[~valid] = NO_GT
    return rgb


def _labelled(tile: np.ndarray, label: str) -> np.ndarray:
    """``tile`` with ``label`` written on a dark band at its top-left."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(tile)
    draw = ImageDraw.Draw(img)
    box = draw.textbbox((4, 2), label)
    draw.rectangle((0, 0, box[2] + 4, box[3] + 3), fill=(0, 0, 0))
    draw.text((4, 2), label, fill=(255, 255, 255))
    return np.asarray(img)


def save_comparison_png(
    path: str | os.PathLike[str], left: np.ndarray, gt: np.ndarray, preds: list[tuple[str, np.ndarray]]
) -> None:
    """One PNG for a person to look at: the left image beside the ground truth, then per prediction its
    colour-mapped disparity beside its error map (one shared disparity scale: the ground truth's)."""
    from PIL import Image

    if left.ndim != 3 or left.shape[0] != 3 or left.shape[1:] != gt.shape:
        raise ValueError(f"left image {left.shape} must be [3, H, W] with the ground truth's size {gt.shape}")
    valid = np.isfinite(gt) & (gt > 0)
    top = float(np.percentile(gt[valid], 99.5)) if valid.any() else None
    image = (np.clip(left.transpose(1, 2, 0), 0.0, 1.0) * 255).astype(np.uint8)
    truth = colorize_disparity(np.where(valid, gt, 0.0), top)
    truth[~valid] = NO_GT
    rows = [np.hstack([_labelled(image, "left"), _labelled(truth, "ground truth (black: none)")])]
    for label, pred in preds:
        disp = _labelled(colorize_disparity(pred, top), label)
        err = _labelled(colorize_error(pred, gt), f"{label} error (green 0, red >= {ERROR_SCALE:g} px)")
        rows.append(np.hstack([disp, err]))
    buf = io.BytesIO()
    Image.fromarray(np.vstack(rows)).save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
