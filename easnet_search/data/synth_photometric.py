"""Per-view photometric degradation for the synthetic generator: camera gain and tone, blur, sensor noise.

Each view draws its own parameters, so the two images of a pair differ as those of two real cameras do.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["degrade_view"]


def _blur3(img: np.ndarray, w: float) -> np.ndarray:
    """Separable 3-tap blur ``[w, 1 - 2w, w]`` with edge replication, on planar [3, H, W]."""
    w32, c32 = np.float32(w), np.float32(1.0 - 2.0 * w)
    out = img * c32
    out[:, :, 1:] += img[:, :, :-1] * w32
    out[:, :, :-1] += img[:, :, 1:] * w32
    out[:, :, 0] += img[:, :, 0] * w32
    out[:, :, -1] += img[:, :, -1] * w32
    res = out * c32
    res[:, 1:] += out[:, :-1] * w32
    res[:, :-1] += out[:, 1:] * w32
    res[:, 0] += out[:, 0] * w32
    res[:, -1] += out[:, -1] * w32
    return res


@functools.lru_cache(maxsize=1)
def _gaussian_table() -> np.ndarray:
    """Standard normal quantiles at the 256 byte midpoints (|z| <= 2.9)."""
    from scipy.special import ndtri

    return ndtri((np.arange(256) + 0.5) / 256).astype(np.float32)


def _gaussian_noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Standard normal noise, quantised to 256 levels: random bytes through a quantile table.

    Three times faster than ``standard_normal`` and indistinguishable at the few-percent amplitudes used here.
    """
    count = math.prod(shape)
    return _gaussian_table()[np.frombuffer(rng.bytes(count), np.uint8)].reshape(shape)


def degrade_view(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per-view gain/brightness/contrast/gamma, sometimes a slight blur, then sensor noise; [3, H, W] in [0, 1]."""
    gain = (1.0 + rng.normal(0.0, 0.03, 3)).astype(np.float32)[:, None, None]
    contrast = rng.uniform(0.85, 1.15)
    brightness = rng.uniform(-0.06, 0.06)
    img = img * (gain * np.float32(contrast)) + np.float32(0.5 - 0.5 * contrast + brightness)
    np.clip(img, 0.0, 1.0, out=img)
    if rng.random() < 0.5:
        np.power(img, np.float32(rng.uniform(0.8, 1.25)), out=img)
    if rng.random() < 0.2:
        img = _blur3(img, rng.uniform(0.08, 0.25))
    img += _gaussian_noise(rng, img.shape) * np.float32(rng.uniform(0.0, 0.02))
    return np.clip(img, 0.0, 1.0, out=img)
