"""Per-view photometric degradation for the synthetic generator: camera gain and tone, blur, sensor noise, and
the differences between two real cameras (exposure, colour balance, focus, a slight vertical misalignment).

Each view draws its own parameters, so the two images of a pair differ as those of two real cameras do.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["camera_nuisances", "degrade_view", "shift_rows"]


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


def shift_rows(img: np.ndarray, dy: float) -> np.ndarray:
    """``img`` [C, H, W] resampled at rows ``y + dy`` (linear, edge rows replicated): a vertical misalignment."""
    h = img.shape[1]
    y = np.clip(np.arange(h, dtype=np.float32) + np.float32(dy), 0.0, h - 1.0)
    y0 = np.floor(y).astype(np.intp)
    y1 = np.minimum(y0 + 1, h - 1)
    t = (y - y0)[None, :, None]
    return (img[:, y0] * (1.0 - t) + img[:, y1] * t).astype(np.float32)


def camera_nuisances(
    left: np.ndarray, right: np.ndarray, rng: np.random.Generator, max_shift: float = 1.0
) -> tuple[np.ndarray, np.ndarray, float]:
    """Two real cameras' differences on a rendered pair: the right view's exposure and colour balance off the
    left's, either view sometimes out of focus, both degraded (:func:`degrade_view`), and the right view shifted
    vertically by up to ``max_shift`` px half the time. Returns both views and the shift."""
    exposure = np.float32(math.exp(rng.normal(0.0, 0.15)))
    balance = np.exp(rng.normal(0.0, 0.05, 3)).astype(np.float32)[:, None, None]
    right = np.clip(right * (exposure * balance), 0.0, 1.0)
    views = []
    for img in (left, right):
        if rng.random() < 0.25:
            img = _blur3(_blur3(img, rng.uniform(0.15, 0.3)), rng.uniform(0.0, 0.3))
        views.append(degrade_view(img, rng))
    dy = float(rng.uniform(-max_shift, max_shift)) if rng.random() < 0.5 else 0.0
    if dy:
        views[1] = shift_rows(views[1], dy)
    return views[0], views[1], dy
