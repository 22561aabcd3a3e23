"""Evaluate a sub-network on a dataset at a chosen resolution, scoring at the ground truth's own resolution."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from dataclasses import dataclass

import torch
from torch.utils.data import Dataset

from easnet_search.arch import Arch
from easnet_search.metrics import StereoMetrics
from easnet_search.ops.disparity import resize, upsample_disparity
from easnet_search.stereo import PAD_MULTIPLE, normalize_image
from easnet_search.subnet import EASNetSubnet

log = logging.getLogger(__name__)
#: the fixed synthetic validation set: its own seed, never used for training (training uses --seed, default 0)
VALIDATION_SEED = 1_000_003
VALIDATION_SIZE = (288, 576)
VALIDATION_MAX_DISP = 96.0


#: the Scene Flow-like validation set (thin structures, textureless layers: the world of the shipped supernet's
#: latest training runs, scripts/train_shipped.sh): another seed, also never trained on
DETAIL_VALIDATION_SEED = 1_000_004
DETAIL_THIN, DETAIL_PLAIN = 0.3, 0.1


def synthetic_validation_set(length: int = 16) -> Dataset:
    """The project's fixed synthetic validation set (``length`` scenes at 288x576, disparities up to 96 px)."""
    from easnet_search.data import SyntheticStereo

    return SyntheticStereo(length=length, size=VALIDATION_SIZE, max_disp=VALIDATION_MAX_DISP, seed=VALIDATION_SEED)


def detail_validation_set(length: int = 16) -> Dataset:
    """The fixed Scene Flow-like validation set: as ``synthetic_validation_set``, with 30 % of the layers thin
    structures (poles, wires, fences) and 10 % textureless ones, where the refinement stages earn their keep."""
    from easnet_search.data import SyntheticStereo

    return SyntheticStereo(
        length=length,
        size=VALIDATION_SIZE,
        max_disp=VALIDATION_MAX_DISP,
        seed=DETAIL_VALIDATION_SEED,
        layers=(10, 28),
        thin=DETAIL_THIN,
        plain=DETAIL_PLAIN,
    )


#: the fixed validation sets by name (``easnet eval --data``, ``easnet accuracy-dataset --val-set``)
VALIDATION_SETS = {"synthetic": synthetic_validation_set, "synthetic-detail": detail_validation_set}


@dataclass
class EvalResult:
    """Accuracy and timing of one evaluation."""

    arch: Arch
    resolution: tuple[int, int] | None
    metrics: dict[str, float]
    seconds_per_pair: float

    def to_json(self) -> dict[str, object]:
        """A JSON-ready dict."""
        return {
            "arch": self.arch.to_json(),
            "resolution": list(self.resolution) if self.resolution else None,
            **self.metrics,
            "seconds_per_pair": self.seconds_per_pair,
        }


@torch.no_grad()
def predict_disparity(
    sub: EASNetSubnet, left: torch.Tensor, right: torch.Tensor, resolution: tuple[int, int] | None = None
) -> torch.Tensor:
    """Disparity ``[B, H, W]`` at the images' own size; with ``resolution``, the net runs at that size and the
    prediction is resized back with its values rescaled by the width ratio."""
    h, w = left.shape[-2:]
    if resolution is not None and tuple(resolution) != (h, w):
        disp = sub(resize(left, resolution), resize(right, resolution))
        return upsample_disparity(disp.unsqueeze(1), (h, w)).squeeze(1)
    return sub(left, right)


def evaluate(
    sub: EASNetSubnet,
    samples: Iterable[dict[str, torch.Tensor]],
    resolution: tuple[int, int] | None = None,
    limit: int | None = None,
) -> EvalResult:
    """EPE, D1 and bad-k of ``sub`` over ``samples`` (dicts with [0, 1] ``left``/``right`` and ``disp``)."""
    if resolution is not None and min(resolution) < PAD_MULTIPLE:
        raise ValueError(f"resolution must be at least {PAD_MULTIPLE}x{PAD_MULTIPLE}, got {resolution}")
    metrics = StereoMetrics()
    seconds = 0.0
    sub.eval()
    for i, sample in enumerate(samples):
        if limit is not None and i >= limit:
            break
        left = normalize_image(sample["left"].unsqueeze(0))
        right = normalize_image(sample["right"].unsqueeze(0))
        t0 = time.perf_counter()
        pred = predict_disparity(sub, left, right, resolution)
        seconds += time.perf_counter() - t0
        metrics.update(pred, sample["disp"].unsqueeze(0))
    if metrics.pairs == 0:
        raise ValueError("the dataset gave no samples to evaluate")
    return EvalResult(sub.arch, resolution, metrics.summary(), seconds / metrics.pairs)
