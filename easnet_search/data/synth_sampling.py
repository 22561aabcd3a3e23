"""Reading padded sample grids for the synthetic generator: edge padding, mirror folding, bilinear lookup, and
the affine map from scene coordinates onto a source image."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Affine", "bilinear", "pad_grid"]


def pad_grid(grid: np.ndarray) -> np.ndarray:
    """Append a replicated last row and column: what :func:`bilinear` expects, so neighbours need no clamping."""
    pad = [(0, 0)] * (grid.ndim - 2) + [(0, 1), (0, 1)]
    return np.pad(grid, pad, mode="edge")


def _fold(u: np.ndarray, n: int) -> np.ndarray:
    """Mirror coordinates into [0, n - 1] (whole-sample symmetric); a no-op, without a copy, when inside."""
    if u.min(initial=0.0) >= 0.0 and u.max(initial=0.0) <= n - 1:
        return u
    if n == 1:
        return np.zeros_like(u)
    # Triangle wave of period 2 (n - 1). Folding the float coordinate costs a few passes, folding both integer
    # neighbours a dozen; and floor-based wrapping is several times faster than np.mod on floats.
    period = np.float32(2 * (n - 1))
    t = u - np.floor(u * np.float32(1.0 / period)) * period
    return np.clip(np.float32(n - 1) - np.abs(t - np.float32(n - 1)), 0.0, np.float32(n - 1))


def bilinear(grid: np.ndarray, u: np.ndarray, v: np.ndarray, *, smooth: bool = False) -> np.ndarray:
    """Sample a padded grid (see :func:`pad_grid`) [h + 1, w + 1] or [C, h + 1, w + 1] -> [N] or [C, N].

    ``u`` / ``v`` are float columns / rows [N]; outside [0, w - 1] x [0, h - 1] they are mirrored back in.
    Integral coordinates along an axis (rows always are, columns in the left view of a baked texture) skip that
    axis' interpolation, halving the gathers, which dominate the cost.
    """
    hp, wp = grid.shape[-2:]
    flat = grid.reshape(*grid.shape[:-2], hp * wp)
    u = _fold(u, wp - 1)
    v = _fold(v, hp - 1)
    u0 = np.floor(u)
    v0 = np.floor(v)
    fu = u - u0
    fv = v - v0
    exact_u = not fu.any()
    exact_v = not fv.any()
    if smooth:
        # Smoothstep weights hide the grid of value noise.
        fu = fu * fu * (3.0 - 2.0 * fu)
        fv = fv * fv * (3.0 - 2.0 * fv)
    # int32 index arithmetic is twice as fast as intp and grids stay far below 2**31 cells.
    base = v0.astype(np.int32) * np.int32(wp) + u0.astype(np.int32)

    def along_u(row: np.ndarray) -> np.ndarray:
        a = np.take(flat, row, axis=-1)
        if exact_u:
            return a
        return a + (np.take(flat, row + np.int32(1), axis=-1) - a) * fu

    top = along_u(base)
    if exact_v:
        return top
    return top + (along_u(base + np.int32(wp)) - top) * fv


@dataclass(frozen=True)
class Affine:
    """Scene (x, y) -> source (u, v): rotate about the region centre, scale, then move to a source position."""

    cx: float
    cy: float
    a11: float
    a12: float
    a21: float
    a22: float
    uc: float
    vc: float

    @staticmethod
    def random(
        rng: np.random.Generator, centre: tuple[float, float], radius: float, zoom: float, src: tuple[int, int]
    ) -> Affine:
        """A random rotation at ``zoom`` mapping the disc (``centre``, ``radius``) into a padded ``src`` grid."""
        theta = rng.uniform(0.0, 2.0 * math.pi)
        cos, sin = math.cos(theta) * zoom, math.sin(theta) * zoom
        h, w = src[0] - 1, src[1] - 1  # the padded size, less its replicated row and column
        # A source position that keeps the rotated region inside the image when it fits (fewer mirror seams).
        reach = radius * zoom
        uc = rng.uniform(reach, w - 1 - reach) if 2 * reach < w - 1 else (w - 1) / 2
        vc = rng.uniform(reach, h - 1 - reach) if 2 * reach < h - 1 else (h - 1) / 2
        return Affine(centre[0], centre[1], cos, -sin, sin, cos, uc, vc)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Source columns and rows ``(u, v)`` of the scene points ``(x, y)``."""
        dx = x - np.float32(self.cx)
        dy = y - np.float32(self.cy)
        u = dx * np.float32(self.a11) + dy * np.float32(self.a12) + np.float32(self.uc)
        v = dx * np.float32(self.a21) + dy * np.float32(self.a22) + np.float32(self.vc)
        return u, v
