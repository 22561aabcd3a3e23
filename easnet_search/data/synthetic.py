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

The generator is split by job: :mod:`~easnet_search.data.synth_geometry` (planes and shapes),
:mod:`~easnet_search.data.synth_sampling` and :mod:`~easnet_search.data.synth_textures` (surface textures),
:mod:`~easnet_search.data.synth_scene` (scene composition and rendering) and
:mod:`~easnet_search.data.synth_photometric` (per-view camera effects); this module is the dataset.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from easnet_search.data.synth_geometry import MIN_DISP
from easnet_search.data.synth_photometric import degrade_view
from easnet_search.data.synth_scene import SyntheticSample, random_scene, render_scene
from easnet_search.data.synth_textures import load_photo_textures

__all__ = ["MIN_DISP", "SyntheticSample", "SyntheticStereo", "load_photo_textures"]


class SyntheticStereo(Dataset):
    """Random layered scenes with exact disparity, deterministic per ``(seed, index)``, rendered on demand.

    ``__getitem__`` returns ``{"left", "right": float32 [3, H, W] in [0, 1], "disp": float32 [H, W]}`` like the
    real datasets; every pixel is valid (disparity in ``[MIN_DISP, max_disp]``), including left pixels occluded
    in the right view. ``photometric=False`` renders both views with identical colours (no noise, jitter or blur),
    ``photo_textures=False`` uses procedural textures only; ``thin`` and ``plain`` are the shares of thin
    structures and of textureless layers (see :func:`~easnet_search.data.synth_scene.random_scene`). ``render(index)`` gives the extras too.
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
        thin: float = 0.0,
        plain: float = 0.0,
    ) -> None:
        if int(length) != length or length < 0:
            raise ValueError(f"SyntheticStereo length must be a non-negative integer, got {length!r}")
        if len(size) != 2 or min(size) < 2 or any(int(s) != s for s in size):
            raise ValueError(f"SyntheticStereo size must be (H, W) integers >= 2, got {size!r}")
        if not max_disp > 2 * MIN_DISP:
            raise ValueError(f"SyntheticStereo max_disp must exceed {2 * MIN_DISP}, got {max_disp!r}")
        if not (0 <= layers[0] <= layers[1] <= 250):
            raise ValueError(f"SyntheticStereo layers must be (min, max) with 0 <= min <= max <= 250, got {layers!r}")
        for name, share in (("thin", thin), ("plain", plain)):
            if not 0.0 <= share <= 1.0:
                raise ValueError(f"SyntheticStereo {name} must be a share in [0, 1], got {share!r}")
        self.length = int(length)
        self.size = (int(size[0]), int(size[1]))
        self.max_disp = float(max_disp)
        self.seed = int(seed)
        self.photometric = photometric
        self.photo_textures = photo_textures
        self.layers = (int(layers[0]), int(layers[1]))
        self.thin = float(thin)
        self.plain = float(plain)

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        s = self.render(index)
        return {"left": torch.from_numpy(s.left), "right": torch.from_numpy(s.right), "disp": torch.from_numpy(s.disp)}

    def render(self, index: int) -> SyntheticSample:
        """Render sample ``index`` with its layer maps and non-occlusion mask."""
        if not -self.length <= index < self.length:
            raise IndexError(f"SyntheticStereo index {index} out of range for length {self.length}")
        index = index % self.length
        rng = np.random.default_rng([self.seed, index])
        photos = list(load_photo_textures().values()) if self.photo_textures else []
        layers = random_scene(rng, self.size, self.max_disp, self.layers, photos, self.thin, self.plain)
        sample = render_scene(layers, self.size, self.max_disp)
        if self.photometric:
            # Drawn from the same stream after the scene, left view first: any other order changes every sample.
            sample.left = degrade_view(sample.left, rng)
            sample.right = degrade_view(sample.right, rng)
        return sample
