"""The deployment recipe's data: the built-in synthetic batches ``EASNet.extract`` re-estimates BN statistics on."""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache

import torch
from torch.utils.data import Dataset

from easnet_search.data import SyntheticStereo, TrainAugment

#: what BN recalibration draws from: crops of synthetic training scenes, as the shipped supernet saw them
RECALIBRATION_CROP = (144, 288)
RECALIBRATION_SCENE = (288, 576)
RECALIBRATION_LAYERS = (10, 28)
#: the disparity range the shipped supernet was trained on (scripts/train_shipped.sh: --synthetic-max-disp 96)
RECALIBRATION_MAX_DISP = 96.0
#: its shares of thin structures and textureless layers (scripts/train_shipped.sh: --synthetic-thin/--synthetic-plain)
RECALIBRATION_THIN = 0.3
RECALIBRATION_PLAIN = 0.1


def recalibration_batches(
    n: int,
    batch_size: int = 4,
    crop: tuple[int, int] = RECALIBRATION_CROP,
    seed: int = 7,
    scene: tuple[int, int] | None = RECALIBRATION_SCENE,
    layers: tuple[int, int] = RECALIBRATION_LAYERS,
    zoom: float = 1.0,
) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """``n`` normalised synthetic training batches for BN recalibration (deterministic per ``seed``): random
    ``crop`` windows of scenes rendered at ``scene`` (None: rendered at the crop size) with ``layers`` layers;
    ``zoom`` renders the same world ``zoom`` times larger (scene size and disparities), as training's
    ``--synthetic-scales`` does."""
    if n < 0:
        raise ValueError(f"calibration batch count must be >= 0, got {n}")
    if not 1.0 <= zoom <= 8.0:
        raise ValueError(f"calibration zoom must be in [1, 8], got {zoom}")
    yield from _rendered(n, batch_size, tuple(crop), seed, tuple(scene) if scene else None, tuple(layers), zoom)


@lru_cache(maxsize=4)
def _rendered(
    n: int,
    batch_size: int,
    crop: tuple[int, int],
    seed: int,
    scene: tuple[int, int] | None,
    layers: tuple[int, int],
    zoom: float = 1.0,
) -> tuple[tuple[torch.Tensor, torch.Tensor], ...]:
    # Rendering the scenes costs as much as the recalibration passes; every extract of a process reuses them
    # (8 batches of 4 at 144x288 are 32 MB; recalibration only reads them).
    size = scene or crop
    size = (round(size[0] * zoom), round(size[1] * zoom))
    ds: Dataset = SyntheticStereo(
        length=n * batch_size,
        size=size,
        max_disp=RECALIBRATION_MAX_DISP * zoom,
        seed=seed,
        layers=layers,
        thin=RECALIBRATION_THIN,
        plain=RECALIBRATION_PLAIN,
    )
    ds = TrainAugment(ds, crop=crop, seed=seed)
    out = []
    for b in range(n):
        items = [ds[b * batch_size + i] for i in range(batch_size)]
        out.append((torch.stack([it["left"] for it in items]), torch.stack([it["right"] for it in items])))
    return tuple(out)
