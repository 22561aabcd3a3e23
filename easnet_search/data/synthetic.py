"""Synthetic stereo pairs with exact ground truth, generated on the fly, so training needs no download.

A scene is a stack of planar layers: a background plane covering everything, then 4-12 textured shapes
(ellipses, star polygons, rotated rectangles), each with an affine disparity ``d(x, y) = c + gx * x + gy * y``
in left-view pixel coordinates (constant for fronto-parallel layers, slanted otherwise). Each layer's texture is a
function of its left-view coordinates, i.e. painted on the surface, so both views sample the same surface colour:

* left view: pixel ``(x, y)`` shows the covering layer with the largest disparity (the nearest one);
* right view: a layer covers right pixel ``(xr, y)`` where its surface point ``xl`` with ``xl - d(xl, y) = xr``
  lies inside its shape; ``d`` is affine so ``xl = (xr + c + gy * y) / (1 - gx)`` exactly, and the nearest such
  layer wins. The background plane covers every right pixel, so there are no holes.

The ground truth is the left view's z-buffer: the exact disparity of the front-most layer at every pixel centre.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

__all__ = ["MIN_DISP", "SyntheticSample", "SyntheticStereo", "load_photo_textures"]

logger = logging.getLogger(__name__)

#: smallest disparity the generator produces: every pixel is valid and 0 means "invalid" elsewhere
MIN_DISP = 0.5

# skimage.data images that ship inside the scikit-image wheel (the others need pooch and a download).
_PHOTO_NAMES = (
    "astronaut",
    "coffee",
    "chelsea",
    "rocket",
    "immunohistochemistry",
    "camera",
    "brick",
    "grass",
    "gravel",
    "coins",
    "moon",
    "clock",
    "cell",
    "page",
    "text",
)

Field = Callable[[np.ndarray, np.ndarray], np.ndarray]


@functools.lru_cache(maxsize=1)
def _photo_cache() -> tuple[tuple[str, np.ndarray], ...]:
    try:
        import skimage.data as skdata
    except ImportError:
        logger.warning("scikit-image is not installed: synthetic stereo uses procedural textures only")
        return ()
    out = []
    for name in _PHOTO_NAMES:
        try:
            img = np.asarray(getattr(skdata, name)())
        except Exception as e:  # any failure (pooch missing, no network) just drops that image
            logger.debug("skimage.data.%s unavailable offline: %s", name, e)
            continue
        img = img.astype(np.float32) / (255.0 if img.dtype == np.uint8 else max(float(img.max()), 1.0))
        if img.ndim == 3:
            # Planar [3, H, W]: per-channel rows gather and broadcast far faster than interleaved RGB.
            img = img[..., :3].transpose(2, 0, 1)
        else:
            # Stretch grey images to the full range so low-contrast ones (moon) still carry texture.
            lo, hi = np.percentile(img, (1.0, 99.0))
            img = np.clip((img - lo) / max(hi - lo, 1e-3), 0.0, 1.0)
        img = _pad(np.ascontiguousarray(img, dtype=np.float32))
        img.setflags(write=False)
        out.append((name, img))
    logger.debug("loaded %d photographic textures from skimage.data", len(out))
    return tuple(out)


def load_photo_textures() -> dict[str, np.ndarray]:
    """The skimage sample images usable offline as textures: name -> float32 [3, H, W] or [H, W] in [0, 1].

    Loaded once per process on first use (read-only arrays shared by every call). Each carries one replicated
    extra row and column at the bottom and right (see ``_pad``).
    """
    return dict(_photo_cache())


# --------------------------------------------------------------------------------------------------------------
# sampling helpers
# --------------------------------------------------------------------------------------------------------------
def _pad(grid: np.ndarray) -> np.ndarray:
    """Append a replicated last row and column: what :func:`_bilinear` expects, so neighbours need no clamping."""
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


def _bilinear(grid: np.ndarray, u: np.ndarray, v: np.ndarray, *, smooth: bool = False) -> np.ndarray:
    """Sample a padded grid (see :func:`_pad`) [h + 1, w + 1] or [C, h + 1, w + 1] -> [N] or [C, N].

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
class _Affine:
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
    ) -> _Affine:
        theta = rng.uniform(0.0, 2.0 * math.pi)
        cos, sin = math.cos(theta) * zoom, math.sin(theta) * zoom
        h, w = src[0] - 1, src[1] - 1  # the padded size, less its replicated row and column
        # A source position that keeps the rotated region inside the image when it fits (fewer mirror seams).
        reach = radius * zoom
        uc = rng.uniform(reach, w - 1 - reach) if 2 * reach < w - 1 else (w - 1) / 2
        vc = rng.uniform(reach, h - 1 - reach) if 2 * reach < h - 1 else (h - 1) / 2
        return _Affine(centre[0], centre[1], cos, -sin, sin, cos, uc, vc)

    def __call__(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dx = x - np.float32(self.cx)
        dy = y - np.float32(self.cy)
        u = dx * np.float32(self.a11) + dy * np.float32(self.a12) + np.float32(self.uc)
        v = dx * np.float32(self.a21) + dy * np.float32(self.a22) + np.float32(self.vc)
        return u, v


# --------------------------------------------------------------------------------------------------------------
# textures: functions of left-view coordinates (x [N], y [N]) -> planar RGB [3, N]
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _ColourPhoto:
    photo: np.ndarray
    affine: _Affine
    matrix: np.ndarray  # [3, 3] colour transform: out[c] = sum_j matrix[c, j] * rgb[j] + bias[c]
    bias: np.ndarray  # [3]

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        rgb = _bilinear(self.photo, *self.affine(x, y))
        m, b = self.matrix, self.bias
        # Nine scaled adds: BLAS on a [3, N] x [3, 3] product is an order of magnitude slower.
        return np.stack([rgb[0] * m[c, 0] + rgb[1] * m[c, 1] + rgb[2] * m[c, 2] + b[c] for c in range(3)])


@dataclass(frozen=True)
class _Ramp:
    """A scalar field in [0, 1] mapped onto the colour segment c0 -> c1."""

    field: Field
    c0: np.ndarray
    c1: np.ndarray

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        t = self.field(x, y)
        return t[None, :] * (self.c1 - self.c0)[:, None] + self.c0[:, None]


@dataclass(frozen=True)
class _GreyPhotoField:
    photo: np.ndarray
    affine: _Affine

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return _bilinear(self.photo, *self.affine(x, y))


class _NoiseField:
    """Multi-octave value noise over a box, baked lazily onto the integer pixel grid of that box.

    Baking is separable (interpolate along x, then along y), far cheaper than per-point evaluation; the texture
    is then the bilinear interpolant of the baked grid, which both views sample consistently.
    """

    def __init__(self, rng: np.random.Generator, box: tuple[float, float, float, float]) -> None:
        # A margin of a pixel or two around the box keeps bilinear reads away from the mirror path.
        self.x0 = math.floor(box[0]) - 1
        self.y0 = math.floor(box[1]) - 1
        self.w = math.ceil(box[2]) - self.x0 + 3
        self.h = math.ceil(box[3]) - self.y0 + 3
        cell = math.exp(rng.uniform(math.log(3.0), math.log(48.0)))
        persistence = rng.uniform(0.4, 0.75)
        self.octaves = []
        for o in range(int(rng.integers(2, 5))):
            c = max(cell / 2**o, 1.5)
            ou, ov = rng.random(2)
            grid = rng.random((math.ceil(self.h / c + ov) + 2, math.ceil(self.w / c + ou) + 2), dtype=np.float32)
            self.octaves.append((grid, c, ou, ov, persistence**o))
        total = sum(o[-1] for o in self.octaves)
        self.octaves = [(g, c, ou, ov, wt / total) for g, c, ou, ov, wt in self.octaves]
        self.contrast = rng.uniform(1.8, 3.0)
        self._baked: np.ndarray | None = None

    @staticmethod
    def _axis(n: int, cell: float, offset: float) -> tuple[np.ndarray, np.ndarray]:
        p = np.arange(n, dtype=np.float32) * np.float32(1.0 / cell) + np.float32(offset)
        i = np.floor(p)
        t = p - i
        # Smoothstep weights hide the grid of value noise.
        return i.astype(np.intp), t * t * (3.0 - 2.0 * t)

    def bake(self) -> np.ndarray:
        if self._baked is None:
            acc = np.zeros((self.h, self.w), np.float32)
            for grid, cell, ou, ov, weight in self.octaves:
                i, s = self._axis(self.w, cell, ou)
                j, t = self._axis(self.h, cell, ov)
                gx = grid[:, i] * (1.0 - s) + grid[:, i + 1] * s
                t = t[:, None]
                acc += np.float32(weight) * (gx[j] * (1.0 - t) + gx[j + 1] * t)
            # Averaged octaves cluster around 0.5; stretching restores a usable contrast.
            self._baked = _pad(np.clip((acc - 0.5) * np.float32(self.contrast) + 0.5, 0.0, 1.0))
        return self._baked

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return _bilinear(self.bake(), x - np.float32(self.x0), y - np.float32(self.y0))


@dataclass(frozen=True)
class _StripeField:
    kx: float
    ky: float
    phase: float
    sharpness: float
    checker: bool

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        a = x * np.float32(self.kx) + y * np.float32(self.ky) + np.float32(self.phase)
        s = np.sin(a)
        if self.checker:
            s = s * np.sin(x * np.float32(-self.ky) + y * np.float32(self.kx))
        # tanh sharpens the sinusoid into soft-edged bars without aliasing at pixel scale.
        return 0.5 + 0.5 * np.tanh(np.float32(self.sharpness) * s) / np.float32(math.tanh(self.sharpness))


@dataclass(frozen=True)
class _GradientField:
    cx: float
    cy: float
    gx: float
    gy: float

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        t = (x - np.float32(self.cx)) * np.float32(self.gx) + (y - np.float32(self.cy)) * np.float32(self.gy)
        return np.clip(t + 0.5, 0.0, 1.0)


@dataclass(frozen=True)
class _MixField:
    a: Field
    b: Field
    w: float

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.a(x, y) * np.float32(1.0 - self.w) + self.b(x, y) * np.float32(self.w)


def _random_colours(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    c0 = rng.random(3, dtype=np.float32)
    c1 = rng.random(3, dtype=np.float32)
    if float(np.abs(c1 - c0).mean()) < 0.25:
        # Too similar colours would make a textureless layer; the complement is always far enough.
        c1 = 1.0 - c0
    return c0, c1


def _random_pattern(rng: np.random.Generator, centre: tuple[float, float], radius: float) -> Field:
    kind = int(rng.integers(3))
    if kind == 2:
        theta = rng.uniform(0.0, 2.0 * math.pi)
        g = rng.uniform(0.3, 1.0) / max(radius, 1.0)
        return _GradientField(centre[0], centre[1], g * math.cos(theta), g * math.sin(theta))
    period = math.exp(rng.uniform(math.log(6.0), math.log(40.0)))
    theta = rng.uniform(0.0, math.pi)
    k = 2.0 * math.pi / period
    return _StripeField(
        k * math.cos(theta),
        k * math.sin(theta),
        rng.uniform(0.0, 2.0 * math.pi),
        sharpness=rng.uniform(1.0, 5.0),
        checker=kind == 1,
    )


def _random_texture(
    rng: np.random.Generator,
    box: tuple[float, float, float, float],
    colour_photos: list[np.ndarray],
    grey_photos: list[np.ndarray],
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A random texture for the region ``box`` = (x0, y0, x1, y1) of left-view coordinates it is sampled in."""
    centre = ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
    radius = math.hypot(box[2] - box[0], box[3] - box[1]) / 2
    p = rng.random()
    if colour_photos and p < 0.4:
        photo = colour_photos[int(rng.integers(len(colour_photos)))]
        zoom = math.exp(rng.uniform(math.log(0.5), math.log(1.5)))
        affine = _Affine.random(rng, centre, radius, zoom, photo.shape[-2:])
        perm = np.eye(3, dtype=np.float32)[rng.permutation(3)] if rng.random() < 0.3 else np.eye(3, dtype=np.float32)
        sat = rng.uniform(0.6, 1.2)
        desat = sat * np.eye(3) + (1.0 - sat) / 3.0 * np.ones((3, 3))
        matrix = (np.diag(rng.uniform(0.75, 1.25, 3)) @ desat @ perm).astype(np.float32)
        return _ColourPhoto(photo, affine, matrix, rng.uniform(-0.05, 0.05, 3).astype(np.float32))
    c0, c1 = _random_colours(rng)
    if grey_photos and p < 0.6:
        photo = grey_photos[int(rng.integers(len(grey_photos)))]
        zoom = math.exp(rng.uniform(math.log(0.5), math.log(1.5)))
        field: Field = _GreyPhotoField(photo, _Affine.random(rng, centre, radius, zoom, photo.shape[-2:]))
    elif p < 0.8:
        field = _NoiseField(rng, box)
    else:
        # Pure stripes are hopelessly ambiguous for matching; a share of noise keeps them informative.
        field = _MixField(_random_pattern(rng, centre, radius), _NoiseField(rng, box), rng.uniform(0.3, 0.6))
    return _Ramp(field, c0, c1)


# --------------------------------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Plane:
    """Disparity ``d(x, y) = c + gx * x + gy * y`` over left-view pixel coordinates (``gx < 1``)."""

    c: float
    gx: float
    gy: float

    @staticmethod
    def fit(d0: float, gx: float, gy: float, box: tuple[float, float, float, float], max_disp: float) -> _Plane:
        """The plane through ``d0`` at the box centre, its slant shrunk so ``d`` stays in range over the box."""
        x0, y0, x1, y1 = box
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        reach = abs(gx) * (x1 - x0) / 2 + abs(gy) * (y1 - y0) / 2
        room = min(d0 - MIN_DISP, max_disp - d0)
        if reach > room:
            s = max(room, 0.0) / reach
            gx, gy = gx * s, gy * s
        return _Plane(d0 - gx * cx - gy * cy, gx, gy)

    def at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.float32(self.c) + np.float32(self.gx) * x + np.float32(self.gy) * y

    def left_x(self, xr: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The left-view column whose point lands on right-view column ``xr``: solves ``xl - d(xl, y) = xr``."""
        return (xr + np.float32(self.c) + np.float32(self.gy) * y) * np.float32(1.0 / (1.0 - self.gx))

    def range_over(self, box: tuple[float, float, float, float]) -> tuple[float, float]:
        x0, y0, x1, y1 = box
        corners = [self.c + self.gx * x + self.gy * y for x in (x0, x1) for y in (y0, y1)]
        return min(corners), max(corners)


@dataclass(frozen=True)
class _Ellipse:
    cx: float
    cy: float
    a: float
    b: float
    theta: float

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        c, s = math.cos(self.theta), math.sin(self.theta)
        hw = math.hypot(self.a * c, self.b * s)
        hh = math.hypot(self.a * s, self.b * c)
        return self.cx - hw, self.cy - hh, self.cx + hw, self.cy + hh

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = np.float32(math.cos(self.theta)), np.float32(math.sin(self.theta))
        dx = x - np.float32(self.cx)
        dy = y - np.float32(self.cy)
        u = (dx * c + dy * s) * np.float32(1.0 / self.a)
        v = (dy * c - dx * s) * np.float32(1.0 / self.b)
        return u * u + v * v <= 1.0


@dataclass(frozen=True)
class _Rectangle:
    cx: float
    cy: float
    a: float
    b: float
    theta: float

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        c, s = abs(math.cos(self.theta)), abs(math.sin(self.theta))
        hw = self.a * c + self.b * s
        hh = self.a * s + self.b * c
        return self.cx - hw, self.cy - hh, self.cx + hw, self.cy + hh

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = np.float32(math.cos(self.theta)), np.float32(math.sin(self.theta))
        dx = x - np.float32(self.cx)
        dy = y - np.float32(self.cy)
        return (np.abs(dx * c + dy * s) <= self.a) & (np.abs(dy * c - dx * s) <= self.b)


@dataclass(frozen=True)
class _Polygon:
    """A star-shaped (hence simple) polygon; inside test by crossing number, one pass per edge."""

    xs: tuple[float, ...]
    ys: tuple[float, ...]

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        return min(self.xs), min(self.ys), max(self.xs), max(self.ys)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # y is a column [h, 1] here (rows are rectified), so the per-edge intercepts cost O(h), not O(h * w).
        inside = np.zeros(np.broadcast_shapes(x.shape, y.shape), dtype=bool)
        n = len(self.xs)
        for i in range(n):
            xa, ya, xb, yb = self.xs[i], self.ys[i], self.xs[i - 1], self.ys[i - 1]
            if ya == yb:
                continue
            crosses = (y > ya) != (y > yb)
            x_at = xa + (y - ya) * np.float32((xb - xa) / (yb - ya))
            inside ^= crosses & (x < x_at)
        return inside


_Shape = _Ellipse | _Rectangle | _Polygon


def _random_shape(rng: np.random.Generator, height: int, width: int) -> _Shape:
    r = min(height, width) * math.exp(rng.uniform(math.log(0.05), math.log(0.4)))
    aspect = math.exp(rng.uniform(-1.0, 1.0))
    a, b = r * math.sqrt(aspect), r / math.sqrt(aspect)
    # Centres may sit a little outside the frame: objects cut by the image border are common in real data.
    cx = rng.uniform(-0.1, 1.1) * (width - 1)
    cy = rng.uniform(-0.1, 1.1) * (height - 1)
    theta = rng.uniform(0.0, math.pi)
    kind = int(rng.integers(3))
    if kind == 0:
        return _Ellipse(cx, cy, a, b, theta)
    if kind == 1:
        return _Rectangle(cx, cy, a, b, theta)
    n = int(rng.integers(3, 9))
    # Jittered but increasing angles around the centre make the polygon star-shaped, so never self-intersecting.
    angles = 2.0 * math.pi * (np.arange(n) + rng.uniform(-0.35, 0.35, n)) / n
    radii = rng.uniform(0.45, 1.0, n)
    px, py = a * radii * np.cos(angles), b * radii * np.sin(angles)
    c, s = math.cos(theta), math.sin(theta)
    xs = tuple(float(v) for v in cx + px * c - py * s)
    ys = tuple(float(v) for v in cy + px * s + py * c)
    return _Polygon(xs, ys)


def _biased_unit(rng: np.random.Generator) -> float:
    """A value in [0, 1): half the time uniform, half the time squared-uniform (more mass near 0)."""
    u = rng.random()
    return u if rng.random() < 0.5 else u * u


@dataclass(frozen=True)
class _Layer:
    shape: _Shape | None  # None: the background, which covers everything
    plane: _Plane
    texture: Callable[[np.ndarray, np.ndarray], np.ndarray]


# --------------------------------------------------------------------------------------------------------------
# photometric degradation (per view)
# --------------------------------------------------------------------------------------------------------------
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


def _photometric(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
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


# --------------------------------------------------------------------------------------------------------------
# the dataset
# --------------------------------------------------------------------------------------------------------------
@dataclass
class SyntheticSample:
    """One rendered scene, with the extras the training dict leaves out (all numpy, float32 unless noted)."""

    left: np.ndarray  #: [3, H, W] RGB in [0, 1]
    right: np.ndarray  #: [3, H, W]
    disp: np.ndarray  #: [H, W] left-view disparity, exact, >= MIN_DISP everywhere
    right_disp: np.ndarray  #: [H, W] right-view disparity (the visible surface's d at each right pixel)
    left_layer: np.ndarray  #: [H, W] uint8 index of the visible layer (0 = background)
    right_layer: np.ndarray  #: [H, W] uint8
    noc: np.ndarray  #: [H, W] bool: the left pixel's match is inside the right view and not occluded there


class SyntheticStereo(Dataset):
    """Random layered scenes with exact disparity, deterministic per ``(seed, index)``, rendered on demand.

    ``__getitem__`` returns ``{"left", "right": float32 [3, H, W] in [0, 1], "disp": float32 [H, W]}`` like the
    real datasets; every pixel is valid (disparity in ``[MIN_DISP, max_disp]``), including left pixels occluded
    in the right view. ``photometric=False`` renders both views with identical colours (no noise, jitter or blur),
    ``photo_textures=False`` uses procedural textures only. ``render(index)`` gives the extras too.
    """

    def __init__(
        self,
        length: int,
        size: tuple[int, int] = (288, 576),
        max_disp: float = 192.0,
        seed: int = 0,
        *,
        photometric: bool = True,
        photo_textures: bool = True,
        layers: tuple[int, int] = (4, 12),
    ) -> None:
        if int(length) != length or length < 0:
            raise ValueError(f"SyntheticStereo length must be a non-negative integer, got {length!r}")
        if len(size) != 2 or min(size) < 2 or any(int(s) != s for s in size):
            raise ValueError(f"SyntheticStereo size must be (H, W) integers >= 2, got {size!r}")
        if not max_disp > 2 * MIN_DISP:
            raise ValueError(f"SyntheticStereo max_disp must exceed {2 * MIN_DISP}, got {max_disp!r}")
        if not (0 <= layers[0] <= layers[1] <= 250):
            raise ValueError(f"SyntheticStereo layers must be (min, max) with 0 <= min <= max <= 250, got {layers!r}")
        self.length = int(length)
        self.size = (int(size[0]), int(size[1]))
        self.max_disp = float(max_disp)
        self.seed = int(seed)
        self.photometric = photometric
        self.photo_textures = photo_textures
        self.layers = (int(layers[0]), int(layers[1]))

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        s = self.render(index)
        return {"left": torch.from_numpy(s.left), "right": torch.from_numpy(s.right), "disp": torch.from_numpy(s.disp)}

    def _scene(self, rng: np.random.Generator) -> list[_Layer]:
        height, width = self.size
        max_disp = self.max_disp
        if self.photo_textures:
            photos = [img for _, img in _photo_cache()]
        else:
            photos = []
        colour = [p for p in photos if p.ndim == 3]
        grey = [p for p in photos if p.ndim == 2]

        # The background must be valid wherever a right pixel can look: left columns up to W - 1 + max_disp.
        bg_box = (0.0, 0.0, width - 1 + max_disp, height - 1.0)
        bg_d = MIN_DISP + (0.5 * max_disp - MIN_DISP) * rng.random() ** 2
        # Mostly a receding ground-like plane: disparity grows towards the bottom of the image.
        bg_plane = _Plane.fit(bg_d, rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.4), bg_box, max_disp)
        layers = [_Layer(None, bg_plane, _random_texture(rng, bg_box, colour, grey))]

        fg = []
        for _ in range(int(rng.integers(self.layers[0], self.layers[1] + 1))):
            shape = _random_shape(rng, height, width)
            box = shape.bbox
            centre = ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
            # In front of the background at its centre (else it would mostly be hidden), anywhere up to max_disp.
            lo = min(max(float(bg_plane.at(np.float32(centre[0]), np.float32(centre[1]))), MIN_DISP), max_disp)
            d0 = lo + (max_disp - lo) * _biased_unit(rng)
            gx, gy = (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)) if rng.random() < 0.5 else (0.0, 0.0)
            plane = _Plane.fit(d0, gx, gy, box, max_disp)
            # Textures are only ever sampled where a layer can be seen from either camera.
            seen = (max(box[0], bg_box[0]), max(box[1], bg_box[1]), min(box[2], bg_box[2]), min(box[3], bg_box[3]))
            if seen[0] > seen[2] or seen[1] > seen[3]:
                continue
            fg.append(_Layer(shape, plane, _random_texture(rng, seen, colour, grey)))
        # Back to front, so that equal disparities resolve to the later (drawn-on-top) layer consistently.
        fg.sort(key=lambda layer: layer.plane.range_over(layer.shape.bbox)[0])
        return layers + fg

    def render(self, index: int) -> SyntheticSample:
        """Render sample ``index`` with its layer maps and non-occlusion mask."""
        if not -self.length <= index < self.length:
            raise IndexError(f"SyntheticStereo index {index} out of range for length {self.length}")
        index = index % self.length
        rng = np.random.default_rng([self.seed, index])
        layers = self._scene(rng)
        height, width = self.size
        xs = np.arange(width, dtype=np.float32)[None, :]
        ys = np.arange(height, dtype=np.float32)[:, None]

        # Geometry first (z-buffers in both views), texture only for the pixels each layer finally owns.
        bg = layers[0].plane
        zl = np.broadcast_to(bg.at(xs, ys), (height, width)).astype(np.float32)
        zr = np.broadcast_to(bg.left_x(xs, ys) - xs, (height, width)).astype(np.float32)
        idl = np.zeros((height, width), np.uint8)
        idr = np.zeros((height, width), np.uint8)
        for k, layer in enumerate(layers[1:], start=1):
            box = layer.shape.bbox
            dmin, dmax = layer.plane.range_over(box)
            r0, r1 = max(math.ceil(box[1]), 0), min(math.floor(box[3]), height - 1) + 1
            if r0 >= r1:
                continue
            y = ys[r0:r1]
            c0, c1 = max(math.ceil(box[0]), 0), min(math.floor(box[2]), width - 1) + 1
            if c0 < c1:
                x = xs[:, c0:c1]
                d = layer.plane.at(x, y)
                win = layer.shape.contains(x, y) & (d > zl[r0:r1, c0:c1])
                np.copyto(zl[r0:r1, c0:c1], d, where=win)
                np.copyto(idl[r0:r1, c0:c1], k, where=win)
            c0, c1 = max(math.ceil(box[0] - dmax), 0), min(math.floor(box[2] - dmin), width - 1) + 1
            if c0 < c1:
                xr = xs[:, c0:c1]
                xl = layer.plane.left_x(xr, y)
                d = xl - xr
                win = layer.shape.contains(xl, y) & (d > zr[r0:r1, c0:c1])
                np.copyto(zr[r0:r1, c0:c1], d, where=win)
                np.copyto(idr[r0:r1, c0:c1], k, where=win)

        # Pixel centres of the flattened image, gathered per layer below (cheaper than divmod on indices).
        flat_x = np.broadcast_to(xs, (height, width)).ravel()
        flat_y = np.broadcast_to(ys, (height, width)).ravel()
        left = self._paint(layers, idl, flat_x, flat_y, None)
        right = self._paint(layers, idr, flat_x, flat_y, zr)
        if self.photometric:
            left = _photometric(left, rng)
            right = _photometric(right, rng)

        # A left pixel is matched when both right pixels bracketing x - d show the same layer.
        xr = xs - zl
        inside = (xr >= 0) & (xr <= width - 1)
        i0 = np.clip(np.floor(xr).astype(np.intp), 0, width - 1)
        i1 = np.minimum(i0 + 1, width - 1)
        rows = np.arange(height)[:, None]
        noc = inside & (idr[rows, i0] == idl) & (idr[rows, i1] == idl)

        return SyntheticSample(
            left=left,
            right=right,
            disp=np.clip(zl, MIN_DISP, self.max_disp),
            right_disp=zr,
            left_layer=idl,
            right_layer=idr,
            noc=noc,
        )

    @staticmethod
    def _paint(
        layers: list[_Layer], ids: np.ndarray, flat_x: np.ndarray, flat_y: np.ndarray, zr: np.ndarray | None
    ) -> np.ndarray:
        """Colour each pixel from its layer's texture -> [3, H, W]; ``zr`` given: the right view (surface at x + d)."""
        height, width = ids.shape
        flat_ids = ids.ravel()
        out = np.empty((3, height * width), np.float32)
        for k in np.flatnonzero(np.bincount(flat_ids, minlength=len(layers))):
            idx = np.flatnonzero(flat_ids == k)
            x = flat_x.take(idx)
            if zr is not None:
                x += zr.ravel().take(idx)
            rgb = layers[k].texture(x, flat_y.take(idx))
            # One scatter per channel: a [3, N] fancy-index assignment is three times slower.
            for c in range(3):
                out[c][idx] = rgb[c]
        np.clip(out, 0.0, 1.0, out=out)
        return out.reshape(3, height, width)
