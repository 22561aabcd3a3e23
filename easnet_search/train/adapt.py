"""Self-supervised adaptation to real images: each sub-network of a step learns the synthetic batch (supervised)
and a real unlabeled batch (photometric, left-right consistency, smoothness, SGBM pseudo-labels), gradients summed.

The real batch runs once per sub-network as one pass over ``[left; mirrored right]``: the first half answers the
left view's disparity, the second, mirrored back, the right view's (:func:`~easnet_search.train.selfsup.mirror_pair`).
Every output of the pass (pyramid maps and refinements, upsampled to the crop) is scored, weighted as the
supervised multi-scale loss weights them, so that sub-networks of every refinement depth learn.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from easnet_search.arch import Arch
from easnet_search.ops.disparity import upsample_disparity
from easnet_search.stereo import denormalize_image
from easnet_search.train.loss import multiscale_loss, output_weights
from easnet_search.train.selfsup import lr_consistency_loss, mirror_pair, photometric_loss, smoothness_loss

__all__ = ["LOSS_TERMS", "AdaptConfig", "AdaptLosses", "adapt_step", "build_real_set"]

#: the terms of one sub-network's loss, in the order they are logged
LOSS_TERMS = ("supervised", "photometric", "lr", "smooth", "pseudo")
PSEUDO_CACHE = "pseudo-labels"


@dataclass
class AdaptConfig:
    """The real unlabeled data and the weight of each loss term (0 turns a term off)."""

    root: str | None = None  # None: $EASNET_REAL_UNLABELED or ../shared/data/real-unlabeled
    batch_size: int = 2
    scales: tuple[float, float] = (0.6, 1.4)
    supervised: float = 1.0
    photometric: float = 2.0
    lr: float = 0.05
    smooth: float = 0.1
    pseudo: float = 0.5

    def __post_init__(self) -> None:
        weights = [getattr(self, t) for t in LOSS_TERMS]
        if any(not (math.isfinite(w) and w >= 0) for w in weights) or not any(weights[1:]):
            raise ValueError(f"adaptation weights must be numbers >= 0, one real-data term at least; got {weights}")
        if self.batch_size < 1 or not 0 < self.scales[0] <= self.scales[1]:
            raise ValueError(f"adaptation needs batch_size >= 1 and scales 0 < min <= max; got {self}")


def build_real_set(cfg: AdaptConfig, crop: tuple[int, int], out_dir: Path, seed: int) -> Any:
    """The real unlabeled crops, with SGBM pseudo-labels computed once per pair and cached in the run folder."""
    from easnet_search.data.real_unlabeled import RealUnlabeled, load_unlabeled_pairs
    from easnet_search.train.pseudo_labels import cached_pseudo_label, num_disparities

    pairs = load_unlabeled_pairs(cfg.root)
    labels = None
    if cfg.pseudo > 0:
        cache = Path(out_dir) / PSEUDO_CACHE

        def labels(p: Any) -> Any:
            return cached_pseudo_label(p.left, p.right, num_disparities(p.left.shape[1], p.ndisp), cache, p.name)

    return RealUnlabeled(pairs, crop, scales=tuple(cfg.scales), seed=seed, labels=labels)


@dataclass
class AdaptLosses:
    """One step's summed loss, its terms summed over sub-networks, and the last sub-network's synthetic outputs."""

    total: float
    terms: dict[str, float]
    outputs: list[torch.Tensor]


def _full(outputs: list[torch.Tensor], size: tuple[int, int]) -> list[torch.Tensor]:
    return [upsample_disparity(o.float().unsqueeze(1), size).squeeze(1) for o in outputs]


def real_losses(
    outputs: list[torch.Tensor], left: torch.Tensor, right: torch.Tensor, pseudo: torch.Tensor, cfg: AdaptConfig
) -> dict[str, torch.Tensor]:
    """The self-supervised terms of one pass over ``[left; mirrored right]`` (normalised inputs of batch B)."""
    b = left.size(0)
    size = tuple(left.shape[-2:])
    rgb_l, rgb_r = denormalize_image(left).clamp(0, 1), denormalize_image(right).clamp(0, 1)
    zero = left.new_zeros(())
    terms = {t: zero for t in LOSS_TERMS[1:]}
    for w, out in zip(output_weights(len(outputs)), _full(outputs, size)):
        d_left, d_right = out[:b], out[b:].flip(-1)
        if cfg.photometric:
            photo = photometric_loss(rgb_l, rgb_r, d_left) + photometric_loss(rgb_r.flip(-1), rgb_l.flip(-1), out[b:])
            terms["photometric"] = terms["photometric"] + w * photo / 2
        if cfg.lr:
            terms["lr"] = terms["lr"] + w * lr_consistency_loss(d_left, d_right)
        if cfg.smooth:
            smooth = smoothness_loss(d_left, rgb_l) + smoothness_loss(d_right, rgb_r)
            terms["smooth"] = terms["smooth"] + w * smooth / 2
    if cfg.pseudo:
        terms["pseudo"] = multiscale_loss([o[:b] for o in outputs], pseudo)
    return terms


def adapt_step(
    model: torch.nn.Module,
    synthetic: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    real: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
    archs: list[Arch],
    amp: contextlib.AbstractContextManager[Any],
    cfg: AdaptConfig,
) -> AdaptLosses:
    """Forward and backward of every sub-network of one step on both batches (gradients summed; the optimizer
    step is the caller's)."""
    left, right, gt = synthetic
    r_left, r_right, pseudo = real
    # one pass answers both views: [left; mirrored right] against [right; mirrored left]
    m_left, m_right = mirror_pair(r_left, r_right)
    both_l, both_r = torch.cat((r_left, m_left)), torch.cat((r_right, m_right))
    totals = dict.fromkeys(LOSS_TERMS, 0.0)
    total = 0.0
    outputs: list[torch.Tensor] = []
    for arch in archs:
        loss = left.new_zeros(())
        if cfg.supervised:
            with amp:
                outputs = model(left, right, arch)
            sup = multiscale_loss(outputs, gt)
            totals["supervised"] += float(sup.detach())
            (cfg.supervised * sup).backward()
            loss = loss + cfg.supervised * sup.detach()
        with amp:
            real_out = model(both_l, both_r, arch)
        terms = real_losses(real_out, r_left, r_right, pseudo, cfg)
        real_loss = sum(getattr(cfg, t) * v for t, v in terms.items())
        real_loss.backward()
        for t, v in terms.items():
            totals[t] += float(v.detach())
        total += float((loss + real_loss).detach())
        if not cfg.supervised:
            outputs = [o[: r_left.size(0)].detach() for o in real_out]
    return AdaptLosses(total, totals, outputs)
