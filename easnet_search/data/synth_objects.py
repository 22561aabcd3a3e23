"""The synthetic object world: FlyingThings-like scenes with exact disparity, closer to real cameras.

A scene is a curved or slanted background (a quadric patch over the whole view), sometimes a floor, then
randomly shaped objects at random rotations, sizes and depths: planes with random normals, quadric patches
(domes, cylinders, saddles) and folded objects (two planar faces meeting on a ridge or valley), among them thin
structures, textureless and repetitive surfaces. Every surface has an exact inverse in the right view
(:class:`~easnet_search.data.synth_surfaces.Quadric`), so :func:`~easnet_search.data.synth_scene.render_scene`'s
z-buffers give exact disparities and occlusions in both views. The views then get two real cameras' differences
(:func:`~easnet_search.data.synth_photometric.camera_nuisances`). Disparities reach 192 px at 960 columns by
default, scaled to the rendered width.

:data:`SYNTHETIC_WORLDS` names the synthetic worlds (``layers``: the original planar world, ``objects``: this
one); :class:`SyntheticMix` mixes them scene by scene.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from easnet_search.data.synth_geometry import MIN_DISP, Rectangle, random_shape, random_thin_shape
from easnet_search.data.synth_photometric import camera_nuisances
from easnet_search.data.synth_scene import Layer, SyntheticSample, render_scene
from easnet_search.data.synth_surfaces import Clipped, Quadric, fold
from easnet_search.data.synth_textures import (
    load_photo_textures,
    random_plain_texture,
    random_repetitive_texture,
    random_texture,
)
from easnet_search.data.synthetic import SyntheticStereo

__all__ = ["SYNTHETIC_WORLDS", "ObjectStereo", "SyntheticMix", "default_max_disp", "random_object_scene"]

#: the object world's disparity range at 960 columns (Scene Flow's 540x960 frames): scaled to the rendered width
FULL_WIDTH, FULL_MAX_DISP = 960, 192.0
Box = tuple[float, float, float, float]


def default_max_disp(width: int) -> float:
    """192 px at 960 columns, in proportion to ``width``."""
    return FULL_MAX_DISP * width / FULL_WIDTH


def _depth(rng: np.random.Generator, lo: float, max_disp: float) -> float:
    """A disparity in ``[lo, max_disp]``: half uniform, half biased towards ``lo`` (most of a scene is far)."""
    u = rng.random()
    return lo + (max_disp - lo) * (u if rng.random() < 0.5 else u * u)


def _curvature(rng: np.random.Generator, box: Box, depth: float) -> tuple[float, float, float]:
    """Quadric terms (a, b, e) bulging or sinking the patch by up to about ``depth`` px across ``box``."""
    half = max((box[2] - box[0]) / 2, (box[3] - box[1]) / 2, 1.0)
    k = depth / (half * half)
    kind = int(rng.integers(3))
    if kind == 0:  # a dome or a bowl
        s = k * rng.choice((-1.0, 1.0))
        return s * rng.uniform(0.5, 1.0), 0.0, s * rng.uniform(0.5, 1.0)
    if kind == 1:  # a cylinder at a random angle
        t = rng.uniform(0.0, math.pi)
        s = k * rng.choice((-1.0, 1.0))
        c, si = math.cos(t), math.sin(t)
        return s * c * c, 2 * s * c * si, s * si * si
    return k * rng.uniform(-1, 1), k * rng.uniform(-1, 1), k * rng.uniform(-1, 1)  # a saddle or anything


def _surface(
    rng: np.random.Generator, shape: object, d0: float, box: Box, max_disp: float
) -> list[tuple[object, Quadric]]:
    """One object's faces: a plane with a random normal, a quadric patch, or a fold of two planes."""
    p = rng.random()
    tilt = rng.uniform(0.0, 0.6) * rng.random()  # |grad d|: most objects face the camera, some are steep
    phi = rng.uniform(0.0, 2 * math.pi)
    slant = (tilt * math.cos(phi), tilt * math.sin(phi))
    if p < 0.45:
        return [(shape, Quadric.fit(d0, (*slant, 0.0, 0.0, 0.0), box, max_disp))]
    if p < 0.8:
        bulge = rng.uniform(0.05, 0.3) * max(min(box[2] - box[0], box[3] - box[1]), 4.0)
        terms = (*slant, *_curvature(rng, box, bulge))
        return [(shape, Quadric.fit(d0, terms, box, max_disp))]
    theta = rng.uniform(0.0, math.pi)
    first, second = fold(d0, slant, rng.uniform(-0.5, 0.5), theta, box, max_disp)
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    nx, ny = -math.sin(theta), math.cos(theta)
    return [(Clipped(shape, cx, cy, nx, ny, -1.0), first), (Clipped(shape, cx, cy, nx, ny, 1.0), second)]


def random_object_scene(
    rng: np.random.Generator,
    size: tuple[int, int],
    max_disp: float,
    object_range: tuple[int, int],
    photos: Sequence[np.ndarray],
    thin: float = 0.2,
    plain: float = 0.15,
    repetitive: float = 0.1,
) -> list[Layer]:
    """A background, maybe a floor, then ``object_range`` (min, max) objects, back to front, for an (H, W) frame.

    ``thin``, ``plain`` and ``repetitive``: the shares of thin structures, textureless and repetitive surfaces.
    """
    height, width = size
    colour = [p for p in photos if p.ndim == 3]
    grey = [p for p in photos if p.ndim == 2]

    def texture(box: Box) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        u = rng.random()
        if u < plain:
            return random_plain_texture(rng, box)
        if u < plain + repetitive:
            return random_repetitive_texture(rng, box)
        return random_texture(rng, box, colour, grey)

    # The background must be valid wherever a right pixel can look: left columns up to W - 1 + max_disp.
    bg_box = (0.0, 0.0, width - 1 + max_disp, height - 1.0)
    bg_d = MIN_DISP + (0.35 * max_disp - MIN_DISP) * rng.random() ** 2
    bulge = rng.uniform(0.0, 0.1) * max_disp * (rng.random() < 0.5)
    terms = (rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.3), *_curvature(rng, bg_box, bulge))
    background = Quadric.fit(bg_d, terms, bg_box, max_disp)
    layers = [Layer(None, background, texture(bg_box))]

    fg: list[Layer] = []
    if rng.random() < 0.4:  # a floor: the lower part of the view, nearer towards the bottom
        top = rng.uniform(0.4, 0.8) * (height - 1)
        box = (-max_disp, top, width - 1 + max_disp, height - 1.0)
        d_top = min(max(float(background.at(np.float32(width / 2), np.float32(top))), MIN_DISP), max_disp)
        d_bottom = d_top + (max_disp - d_top) * rng.uniform(0.1, 0.6)
        gy = (d_bottom - d_top) / max(height - 1 - top, 1.0)
        floor = Rectangle(
            (box[0] + box[2]) / 2, (top + height - 1) / 2, (box[2] - box[0]) / 2, (height - 1 - top) / 2, 0.0
        )
        d_mid = (d_top + d_bottom) / 2
        fg.append(
            Layer(floor, Quadric.fit(d_mid, (rng.uniform(-0.05, 0.05), gy, 0, 0, 0), box, max_disp), texture(box))
        )

    for _ in range(int(rng.integers(object_range[0], object_range[1] + 1))):
        is_thin = rng.random() < thin
        shape = random_thin_shape(rng, height, width) if is_thin else random_shape(rng, height, width)
        box = shape.bbox
        centre = ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
        lo = min(max(float(background.at(np.float32(centre[0]), np.float32(centre[1]))), MIN_DISP), max_disp)
        d0 = lo + (max_disp - lo) * math.sqrt(rng.random()) if is_thin else _depth(rng, lo, max_disp)
        seen = (max(box[0], bg_box[0]), max(box[1], bg_box[1]), min(box[2], bg_box[2]), min(box[3], bg_box[3]))
        if seen[0] > seen[2] or seen[1] > seen[3]:
            continue
        faces = (
            [(shape, Quadric.fit(d0, (0.0,) * 5, box, max_disp))]
            if is_thin
            else _surface(rng, shape, d0, box, max_disp)
        )
        paint = texture(seen)
        for k, (face, surface) in enumerate(faces):
            # a fold's faces: one texture across both (a bent sheet) or one each (the sides of a box)
            fg.append(Layer(face, surface, paint if k == 0 or rng.random() < 0.5 else texture(seen)))
    # Back to front, so that equal disparities resolve to the later (drawn-on-top) layer consistently.
    fg.sort(key=lambda layer: layer.plane.range_over(layer.shape.bbox)[0])
    return layers + fg


class ObjectStereo(Dataset):
    """The object world's scenes with exact disparity, deterministic per ``(seed, index)``, rendered on demand.

    Samples are ``{"left", "right": float32 [3, H, W] in [0, 1], "disp": float32 [H, W]}`` as
    :class:`~easnet_search.data.synthetic.SyntheticStereo` gives; ``max_disp`` None: 192 px at 960 columns scaled
    to the width. ``photometric=False`` renders both views with identical colours and no vertical shift;
    ``max_shift`` bounds the vertical misalignment (px). ``render(index)`` gives the extras too.
    """

    def __init__(
        self,
        length: int,
        size: tuple[int, int] = (270, 480),
        max_disp: float | None = None,
        seed: int = 0,
        *,
        photometric: bool = True,
        photo_textures: bool = True,
        objects: tuple[int, int] = (8, 24),
        thin: float = 0.2,
        plain: float = 0.15,
        repetitive: float = 0.1,
        max_shift: float = 1.0,
    ) -> None:
        if int(length) != length or length < 0:
            raise ValueError(f"ObjectStereo length must be a non-negative integer, got {length!r}")
        if len(size) != 2 or min(size) < 8 or any(int(s) != s for s in size):
            raise ValueError(f"ObjectStereo size must be (H, W) integers >= 8, got {size!r}")
        max_disp = default_max_disp(int(size[1])) if max_disp is None else float(max_disp)
        if not max_disp > 2 * MIN_DISP:
            raise ValueError(f"ObjectStereo max_disp must exceed {2 * MIN_DISP}, got {max_disp!r}")
        if not 0 <= objects[0] <= objects[1] <= 250:
            raise ValueError(f"ObjectStereo objects must be (min, max) with 0 <= min <= max <= 250, got {objects!r}")
        for name, share in (("thin", thin), ("plain", plain), ("repetitive", repetitive)):
            if not 0.0 <= share <= 1.0:
                raise ValueError(f"ObjectStereo {name} must be a share in [0, 1], got {share!r}")
        if plain + repetitive > 1.0 or not 0.0 <= max_shift <= 1.0:
            raise ValueError("ObjectStereo: plain + repetitive must be at most 1 and max_shift in [0, 1] px")
        self.length, self.size, self.max_disp, self.seed = (
            int(length),
            (int(size[0]), int(size[1])),
            max_disp,
            int(seed),
        )
        self.photometric, self.photo_textures = photometric, photo_textures
        self.objects = (int(objects[0]), int(objects[1]))
        self.thin, self.plain, self.repetitive, self.max_shift = float(thin), float(plain), float(repetitive), max_shift

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        s = self.render(index)
        return {"left": torch.from_numpy(s.left), "right": torch.from_numpy(s.right), "disp": torch.from_numpy(s.disp)}

    def render(self, index: int) -> SyntheticSample:
        """Render sample ``index`` with its layer maps and non-occlusion mask (of the geometry, before any shift)."""
        if not -self.length <= index < self.length:
            raise IndexError(f"ObjectStereo index {index} out of range for length {self.length}")
        rng = np.random.default_rng([self.seed, index % self.length, 0x0B7EC7])
        photos = list(load_photo_textures().values()) if self.photo_textures else []
        layers = random_object_scene(
            rng, self.size, self.max_disp, self.objects, photos, self.thin, self.plain, self.repetitive
        )
        sample = render_scene(layers, self.size, self.max_disp)
        if self.photometric:
            sample.left, sample.right, _ = camera_nuisances(sample.left, sample.right, rng, self.max_shift)
        return sample


class SyntheticMix(Dataset):
    """Scene ``i`` from ``worlds[k]`` with probability ``shares[k]``, drawn per ``(seed, i)``; lengths are the
    first world's (every world must be at least that long)."""

    def __init__(self, worlds: Sequence[Dataset], shares: Sequence[float], seed: int = 0) -> None:
        if len(worlds) != len(shares) or not worlds or any(s < 0 for s in shares) or sum(shares) <= 0:
            raise ValueError(f"SyntheticMix needs one share >= 0 per world, not all 0; got {list(shares)}")
        self.worlds = list(worlds)
        self.cumulative = np.cumsum(np.asarray(shares, np.float64) / float(sum(shares)))
        self.seed = int(seed)

    def __len__(self) -> int:
        return len(self.worlds[0])  # type: ignore[arg-type]

    def world_of(self, index: int) -> int:
        """Which world scene ``index`` comes from."""
        u = np.random.default_rng([self.seed, int(index), 0x313]).random()
        return min(int(np.searchsorted(self.cumulative, u, side="right")), len(self.worlds) - 1)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return self.worlds[self.world_of(index)][index]


#: the synthetic worlds by name: (length, size, max_disp, seed, **options) -> dataset
SYNTHETIC_WORLDS: dict[str, Callable[..., Dataset]] = {"layers": SyntheticStereo, "objects": ObjectStereo}
