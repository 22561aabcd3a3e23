"""Readers (and a PFM writer) for the image and disparity files of the common stereo datasets."""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PIL import Image

from easnet_search.io import atomic_write_bytes

__all__ = [
    "read_disparity",
    "read_image",
    "read_kitti_disparity",
    "read_pfm",
    "read_sintel_disparity",
    "write_pfm",
]

PathLike = str | os.PathLike[str]

# Magic, width, height, scale: whitespace-separated ASCII tokens, then one whitespace byte before the raster.
_PFM_HEADER = re.compile(rb"\A(P[Ff])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s")
# A header is a few dozen bytes; this bounds the read of a file that is not a PFM at all.
_PFM_HEADER_MAX = 256
# Pillow opens 16-bit grey PNGs as "I;16" (older releases: "I"); either way one integer channel.
_SIXTEEN_BIT_MODES = frozenset({"I;16", "I;16L", "I;16B", "I;16N", "I"})


def _require_file(path: PathLike) -> Path:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    return path


def read_pfm(path: PathLike) -> np.ndarray:
    """Read a PFM file as float32 ``[H, W]`` ("Pf") or ``[H, W, 3]`` ("PF"), top row first."""
    path = _require_file(path)
    data = path.read_bytes()
    m = _PFM_HEADER.match(data[:_PFM_HEADER_MAX])
    if m is None:
        raise ValueError(f"{path}: not a PFM file (expected a 'Pf' or 'PF' header with width, height and scale)")
    magic, width, height = m.group(1), int(m.group(2)), int(m.group(3))
    try:
        scale = float(m.group(4))
    except ValueError:
        raise ValueError(f"{path}: malformed PFM scale {m.group(4)!r}") from None
    if width <= 0 or height <= 0 or scale == 0.0:
        raise ValueError(f"{path}: malformed PFM header (width={width}, height={height}, scale={scale})")
    channels = 3 if magic == b"PF" else 1
    count = width * height * channels
    raster = data[m.end() :]
    if len(raster) < 4 * count:
        raise ValueError(f"{path}: truncated PFM ({len(raster)} data bytes, expected {4 * count} for {width}x{height})")
    # Negative scale means little-endian; the magnitude is a unit scale nobody uses, so it is ignored.
    dtype = np.dtype("<f4") if scale < 0 else np.dtype(">f4")
    arr = np.frombuffer(raster, dtype=dtype, count=count).astype(np.float32)
    arr = arr.reshape(height, width, channels) if channels == 3 else arr.reshape(height, width)
    # PFM stores the bottom row first.
    return np.ascontiguousarray(arr[::-1])


def write_pfm(path: PathLike, array: np.ndarray) -> None:
    """Write float ``[H, W]`` or ``[H, W, 3]`` as a little-endian PFM, atomically (temp file + rename)."""
    arr = np.asarray(array)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
        raise ValueError(f"{path}: PFM holds [H, W] or [H, W, 3] arrays, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{path}: cannot write an empty array (shape {arr.shape}) as PFM")
    magic = "PF" if arr.ndim == 3 else "Pf"
    height, width = arr.shape[:2]
    header = f"{magic}\n{width} {height}\n-1.0\n".encode("ascii")
    raster = np.ascontiguousarray(arr[::-1], dtype="<f4").tobytes()
    atomic_write_bytes(path, header + raster)


def _open_image(path: PathLike) -> tuple[Path, Image.Image]:
    path = _require_file(path)
    try:
        img = Image.open(path)
        img.load()
    except OSError as e:
        raise ValueError(f"{path}: cannot decode image ({e})") from e
    return path, img


def read_kitti_disparity(path: PathLike) -> np.ndarray:
    """KITTI disparity: 16-bit single-channel PNG holding ``disp * 256``; float32 ``[H, W]``, 0 = invalid."""
    path, img = _open_image(path)
    if img.mode not in _SIXTEEN_BIT_MODES:
        raise ValueError(f"{path}: expected a 16-bit single-channel PNG (KITTI disparity), got mode {img.mode!r}")
    raw = np.asarray(img)
    if raw.ndim != 2:
        raise ValueError(f"{path}: expected a single-channel disparity PNG, got shape {raw.shape}")
    # Zero stays zero, which is exactly the "invalid" marker the rest of the package uses.
    return raw.astype(np.float32) / 256.0


def read_sintel_disparity(path: PathLike) -> np.ndarray:
    """Sintel disparity: RGB PNG with ``disp = R * 4 + G / 2**6 + B / 2**14``; float32 ``[H, W]``."""
    path, img = _open_image(path)
    if img.mode != "RGB":
        raise ValueError(f"{path}: expected an 8-bit RGB PNG (Sintel disparity encoding), got mode {img.mode!r}")
    rgb = np.asarray(img).astype(np.float32)
    return rgb[..., 0] * 4.0 + rgb[..., 1] / 2.0**6 + rgb[..., 2] / 2.0**14


def read_image(path: PathLike) -> np.ndarray:
    """Any image Pillow reads -> float32 ``[3, H, W]`` RGB in [0, 1] (alpha dropped, grey repeated)."""
    path, img = _open_image(path)
    if img.mode in _SIXTEEN_BIT_MODES:
        grey = np.asarray(img).astype(np.float32) / 65535.0
        rgb = np.repeat(np.clip(grey, 0.0, 1.0)[None], 3, axis=0)
        return np.ascontiguousarray(rgb)
    if img.mode == "F":
        grey = np.asarray(img, dtype=np.float32)
        return np.ascontiguousarray(np.repeat(grey[None], 3, axis=0))
    if img.mode != "RGB":
        # Palette, grey(+alpha), RGBA, CMYK, ...: Pillow's conversion drops alpha and expands grey.
        img = img.convert("RGB")
    rgb = np.asarray(img, dtype=np.uint8)
    return np.ascontiguousarray(rgb.transpose(2, 0, 1), dtype=np.float32) / np.float32(255.0)


def _read_pfm_disparity(path: PathLike) -> np.ndarray:
    disp = read_pfm(path)
    if disp.ndim != 2:
        raise ValueError(f"{path}: expected a single-channel ('Pf') disparity PFM, got shape {disp.shape}")
    return disp


def _read_png_disparity(path: PathLike) -> np.ndarray:
    path, img = _open_image(path)
    if img.mode not in _SIXTEEN_BIT_MODES:
        raise ValueError(
            f"{path}: a disparity PNG is read as KITTI only when it is 16-bit single-channel, got mode {img.mode!r};"
            " for Sintel's RGB encoding call read_sintel_disparity explicitly"
        )
    return read_kitti_disparity(path)


_DISPARITY_READERS: dict[str, Callable[[PathLike], np.ndarray]] = {
    ".pfm": _read_pfm_disparity,
    ".png": _read_png_disparity,
}


def read_disparity(path: PathLike) -> np.ndarray:
    """Read a disparity map by extension: ``.pfm`` or a KITTI 16-bit ``.png``; float32 ``[H, W]``."""
    suffix = Path(path).suffix.lower()
    reader = _DISPARITY_READERS.get(suffix)
    if reader is None:
        raise ValueError(
            f"{path}: unknown disparity file type {suffix!r}, expected one of {sorted(_DISPARITY_READERS)}"
        )
    return reader(path)
