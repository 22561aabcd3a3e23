"""Textures for the synthetic generator: functions of left-view coordinates (x [N], y [N]) -> planar RGB [3, N].

A layer's texture is painted on its surface, so both views sample the same colour at the same surface point.
Sources: the skimage sample photographs that ship offline, and procedural fields (value noise, stripes,
checkers, gradients) mapped onto a random colour segment.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from easnet_search.data.synth_sampling import Affine, bilinear, pad_grid

__all__ = ["load_photo_textures", "random_plain_texture", "random_repetitive_texture", "random_texture"]

logger = logging.getLogger(__name__)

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
        img = pad_grid(np.ascontiguousarray(img, dtype=np.float32))
        img.setflags(write=False)
        out.append((name, img))
    logger.debug("loaded %d photographic textures from skimage.data", len(out))
    return tuple(out)


def load_photo_textures() -> dict[str, np.ndarray]:
    """The skimage sample images usable offline as textures: name -> float32 [3, H, W] or [H, W] in [0, 1].

    Loaded once per process on first use (read-only arrays shared by every call). Each carries one replicated
    extra row and column at the bottom and right (see :func:`pad_grid`).
    """
    return dict(_photo_cache())


@dataclass(frozen=True)
class _ColourPhoto:
    photo: np.ndarray
    affine: Affine
    matrix: np.ndarray  # [3, 3] colour transform: out[c] = sum_j matrix[c, j] * rgb[j] + bias[c]
    bias: np.ndarray  # [3]

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        rgb = bilinear(self.photo, *self.affine(x, y))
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
    affine: Affine

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return bilinear(self.photo, *self.affine(x, y))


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
            self._baked = pad_grid(np.clip((acc - 0.5) * np.float32(self.contrast) + 0.5, 0.0, 1.0))
        return self._baked

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return bilinear(self.bake(), x - np.float32(self.x0), y - np.float32(self.y0))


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


def random_texture(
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
        affine = Affine.random(rng, centre, radius, zoom, photo.shape[-2:])
        perm = np.eye(3, dtype=np.float32)[rng.permutation(3)] if rng.random() < 0.3 else np.eye(3, dtype=np.float32)
        sat = rng.uniform(0.6, 1.2)
        desat = sat * np.eye(3) + (1.0 - sat) / 3.0 * np.ones((3, 3))
        matrix = (np.diag(rng.uniform(0.75, 1.25, 3)) @ desat @ perm).astype(np.float32)
        return _ColourPhoto(photo, affine, matrix, rng.uniform(-0.05, 0.05, 3).astype(np.float32))
    c0, c1 = _random_colours(rng)
    if grey_photos and p < 0.6:
        photo = grey_photos[int(rng.integers(len(grey_photos)))]
        zoom = math.exp(rng.uniform(math.log(0.5), math.log(1.5)))
        field: Field = _GreyPhotoField(photo, Affine.random(rng, centre, radius, zoom, photo.shape[-2:]))
    elif p < 0.8:
        field = _NoiseField(rng, box)
    else:
        # Pure stripes are hopelessly ambiguous for matching; a share of noise keeps them informative.
        field = _MixField(_random_pattern(rng, centre, radius), _NoiseField(rng, box), rng.uniform(0.3, 0.6))
    return _Ramp(field, c0, c1)


def random_plain_texture(
    rng: np.random.Generator, box: tuple[float, float, float, float]
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A nearly textureless surface for ``box``: a faint gradient or faint noise between two close colours
    (walls, sky, painted metal): where matching has to lean on context, as it must on much of Scene Flow."""
    centre = ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
    radius = math.hypot(box[2] - box[0], box[3] - box[1]) / 2
    c0 = rng.random(3, dtype=np.float32)
    c1 = np.clip(c0 + rng.uniform(-0.08, 0.08, 3).astype(np.float32), 0.0, 1.0)
    if rng.random() < 0.5:
        theta = rng.uniform(0.0, 2.0 * math.pi)
        g = rng.uniform(0.3, 1.0) / max(radius, 1.0)
        field: Field = _GradientField(centre[0], centre[1], g * math.cos(theta), g * math.sin(theta))
    else:
        field = _NoiseField(rng, box)
    return _Ramp(field, c0, c1)


def random_repetitive_texture(
    rng: np.random.Generator, box: tuple[float, float, float, float]
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A repetitive surface for ``box``: fine stripes or checks of a 4-16 px period with a faint noise (tiles,
    blinds, grilles, keyboards): many candidate matches look alike, so only context picks the right one."""
    period = math.exp(rng.uniform(math.log(4.0), math.log(16.0)))
    theta = rng.uniform(0.0, math.pi) if rng.random() < 0.5 else math.pi / 2 * int(rng.integers(2))
    k = 2.0 * math.pi / period
    stripes = _StripeField(
        k * math.cos(theta),
        k * math.sin(theta),
        rng.uniform(0.0, 2.0 * math.pi),
        sharpness=rng.uniform(1.5, 6.0),
        checker=rng.random() < 0.4,
    )
    field = _MixField(stripes, _NoiseField(rng, box), rng.uniform(0.05, 0.2))
    c0, c1 = _random_colours(rng)
    return _Ramp(field, c0, c1)
