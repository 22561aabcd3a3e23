"""Colour-mapped disparity images."""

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
