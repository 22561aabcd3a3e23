"""The deployment recipe: extract a sub-network, BN-recalibrate it on built-in synthetic batches, set eval mode."""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch.utils.data import Dataset

from easnet_search.arch import Arch
from easnet_search.data import SyntheticStereo, TrainAugment
from easnet_search.subnet import EASNetSubnet
from easnet_search.supernet import EASNet

#: what BN recalibration draws from: crops of synthetic training scenes, as the shipped supernet saw them
CALIBRATION_CROP = (144, 288)
CALIBRATION_SCENE = (288, 576)
CALIBRATION_LAYERS = (10, 28)
#: the disparity range the shipped supernet was trained on (scripts/train_shipped.sh: --synthetic-max-disp 96)
CALIBRATION_MAX_DISP = 96.0


def calibration_batches(
    n: int,
    batch_size: int = 4,
    crop: tuple[int, int] = CALIBRATION_CROP,
    seed: int = 7,
    scene: tuple[int, int] | None = CALIBRATION_SCENE,
    layers: tuple[int, int] = CALIBRATION_LAYERS,
) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """``n`` normalised synthetic training batches for BN recalibration (deterministic per ``seed``): random
    ``crop`` windows of scenes rendered at ``scene`` (None: rendered at the crop size) with ``layers`` layers."""
    size = scene or crop
    ds: Dataset = SyntheticStereo(
        length=n * batch_size, size=size, max_disp=CALIBRATION_MAX_DISP, seed=seed, layers=layers
    )
    ds = TrainAugment(ds, crop=crop, seed=seed)
    for b in range(n):
        items = [ds[b * batch_size + i] for i in range(batch_size)]
        yield torch.stack([it["left"] for it in items]), torch.stack([it["right"] for it in items])


def prepare_subnet(net: EASNet, arch: Arch, recalibrate: int = 8) -> EASNetSubnet:
    """Extract ``arch`` and, with ``recalibrate`` > 0, re-estimate its BN statistics on that many synthetic batches."""
    return net.extract(arch, calibration_batches(recalibrate) if recalibrate > 0 else None).eval()
