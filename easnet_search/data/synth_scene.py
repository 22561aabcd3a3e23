"""Scene composition for the synthetic generator: a random stack of textured planar layers, rendered into both
views with exact z-buffers (the right view through each plane's exact inverse mapping), colours and masks.

See :mod:`easnet_search.data.synthetic` for the scene model; photometric degradation is applied afterwards.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from easnet_search.data.synth_geometry import MIN_DISP, Plane, Shape, random_shape, random_thin_shape
from easnet_search.data.synth_textures import random_plain_texture, random_texture

__all__ = ["Layer", "SyntheticSample", "random_scene", "render_scene"]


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


@dataclass(frozen=True)
class Layer:
    """One planar layer of a scene: its outline, disparity plane and surface texture."""

    shape: Shape | None  # None: the background, which covers everything
    plane: Plane
    texture: Callable[[np.ndarray, np.ndarray], np.ndarray]


def _biased_unit(rng: np.random.Generator) -> float:
    """A value in [0, 1): half the time uniform, half the time squared-uniform (more mass near 0)."""
    u = rng.random()
    return u if rng.random() < 0.5 else u * u


def random_scene(
    rng: np.random.Generator,
    size: tuple[int, int],
    max_disp: float,
    layer_range: tuple[int, int],
    photos: Sequence[np.ndarray],
    thin: float = 0.0,
    plain: float = 0.0,
) -> list[Layer]:
    """A background plane then ``layer_range`` (min, max) foreground layers, back to front, for an (H, W) frame.

    ``thin``: the share of foreground layers that are thin structures (poles, wires, fences), placed nearer than
    the others; ``plain``: the share of layers with a nearly textureless surface. At 0 neither draws from ``rng``,
    so scenes without them are the ones the generator has always made.
    """
    height, width = size
    colour = [p for p in photos if p.ndim == 3]
    grey = [p for p in photos if p.ndim == 2]

    # The background must be valid wherever a right pixel can look: left columns up to W - 1 + max_disp.
    bg_box = (0.0, 0.0, width - 1 + max_disp, height - 1.0)
    bg_d = MIN_DISP + (0.5 * max_disp - MIN_DISP) * rng.random() ** 2
    # Mostly a receding ground-like plane: disparity grows towards the bottom of the image.
    bg_plane = Plane.fit(bg_d, rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.4), bg_box, max_disp)

    def texture(box: tuple[float, float, float, float]) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        if plain > 0 and rng.random() < plain:
            return random_plain_texture(rng, box)
        return random_texture(rng, box, colour, grey)

    layers = [Layer(None, bg_plane, texture(bg_box))]

    fg = []
    for _ in range(int(rng.integers(layer_range[0], layer_range[1] + 1))):
        is_thin = thin > 0 and rng.random() < thin
        shape = random_thin_shape(rng, height, width) if is_thin else random_shape(rng, height, width)
        box = shape.bbox
        centre = ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
        # In front of the background at its centre (else it would mostly be hidden), anywhere up to max_disp.
        lo = min(max(float(bg_plane.at(np.float32(centre[0]), np.float32(centre[1]))), MIN_DISP), max_disp)
        # Thin structures stand in front more often than not (fences, poles and wires before the scene behind).
        d0 = lo + (max_disp - lo) * (math.sqrt(rng.random()) if is_thin else _biased_unit(rng))
        gx, gy = (rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)) if rng.random() < 0.5 else (0.0, 0.0)
        plane = Plane.fit(d0, gx, gy, box, max_disp)
        # Textures are only ever sampled where a layer can be seen from either camera.
        seen = (max(box[0], bg_box[0]), max(box[1], bg_box[1]), min(box[2], bg_box[2]), min(box[3], bg_box[3]))
        if seen[0] > seen[2] or seen[1] > seen[3]:
            continue
        fg.append(Layer(shape, plane, texture(seen)))
    # Back to front, so that equal disparities resolve to the later (drawn-on-top) layer consistently.
    fg.sort(key=lambda layer: layer.plane.range_over(layer.shape.bbox)[0])
    return layers + fg


def render_scene(layers: list[Layer], size: tuple[int, int], max_disp: float) -> SyntheticSample:
    """Render ``layers`` into an (H, W) pair with exact disparities, layer maps and non-occlusion mask.

    The colours are the textures' own (no photometric degradation); ``disp`` is clipped to ``[MIN_DISP, max_disp]``.
    """
    height, width = size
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
    left = _paint(layers, idl, flat_x, flat_y, None)
    right = _paint(layers, idr, flat_x, flat_y, zr)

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
        disp=np.clip(zl, MIN_DISP, max_disp),
        right_disp=zr,
        left_layer=idl,
        right_layer=idr,
        noc=noc,
    )


def _paint(
    layers: list[Layer], ids: np.ndarray, flat_x: np.ndarray, flat_y: np.ndarray, zr: np.ndarray | None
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
