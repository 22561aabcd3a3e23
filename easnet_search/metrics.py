"""Stereo accuracy metrics over valid pixels: EPE, D1 (KITTI), bad-1/2/3."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

import torch

from easnet_search.modules.aggregation import MAX_DISP

#: the metrics ``StereoMetrics.summary`` gives as rates or errors (not counts), the ones a mean over pairs averages
METRICS = ("epe", "bad1", "bad2", "bad3", "d1")


@dataclass
class StereoMetrics:
    """Pixel-weighted accumulator of end-point error and outlier rates."""

    abs_err_sum: float = 0.0
    d1: int = 0
    bad1: int = 0
    bad2: int = 0
    bad3: int = 0
    pixels: int = 0
    pairs: int = 0

    def update(
        self, pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor | None = None, max_disp: float = MAX_DISP
    ) -> None:
        """Add one batch: ``pred`` and ``gt`` are ``[B, H, W]`` in pixels; gt 0 marks invalid, as does gt at or
        beyond ``max_disp`` (the network's range; ``inf`` scores every ground-truth pixel, as the benchmarks do);
        ``mask`` (bool, same shape) keeps only the pixels where it is True (e.g. the non-occluded ones)."""
        if pred.shape != gt.shape:
            raise ValueError(f"prediction {list(pred.shape)} and ground truth {list(gt.shape)} differ in shape")
        if mask is not None and mask.shape != gt.shape:
            raise ValueError(f"mask {list(mask.shape)} and ground truth {list(gt.shape)} differ in shape")
        # train.loss.valid_mask's rule, written here: importing easnet_search.train would import the trainer, whose
        # checkpoint evaluation imports easnet_search.evaluate, which imports this module (a cycle)
        valid = (gt > 0) & (gt < max_disp)
        mask = valid if mask is None else valid & mask.bool()
        err = (pred.float() - gt.float()).abs()[mask]
        g = gt.float()[mask]
        self.abs_err_sum += float(err.sum())
        self.d1 += int(((err > 3) & (err > 0.05 * g)).sum())
        self.bad1 += int((err > 1).sum())
        self.bad2 += int((err > 2).sum())
        self.bad3 += int((err > 3).sum())
        self.pixels += int(mask.sum())
        self.pairs += pred.size(0)

    def summary(self) -> dict[str, float]:
        """EPE in px; D1 and bad-k in percent of valid pixels."""
        n = max(self.pixels, 1)
        return {
            "epe": self.abs_err_sum / n,
            "d1": 100.0 * self.d1 / n,
            "bad1": 100.0 * self.bad1 / n,
            "bad2": 100.0 * self.bad2 / n,
            "bad3": 100.0 * self.bad3 / n,
            "pixels": self.pixels,
            "pairs": self.pairs,
        }

    def to_json(self) -> dict[str, float]:
        """The raw counters (for merging across processes)."""
        return asdict(self)


def mean_over_pairs(summaries: Iterable[Mapping[str, float]]) -> dict[str, float]:
    """Each of ``METRICS`` averaged over pairs (each pair weighs the same, as the benchmarks' tables do), with the
    number of pairs; an empty input gives ``{"pairs": 0}``."""
    rows = list(summaries)
    if not rows:
        return {"pairs": 0}
    return {**{k: sum(float(r[k]) for r in rows) / len(rows) for k in METRICS}, "pairs": len(rows)}
