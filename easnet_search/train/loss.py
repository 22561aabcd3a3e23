"""The multi-scale smooth-L1 disparity loss of the paper (section 3.2), and in-place distillation to the largest net."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from easnet_search.modules.aggregation import MAX_DISP
from easnet_search.ops.disparity import upsample_disparity


def output_weights(num_outputs: int) -> list[float]:
    """1/3 and 2/3 for the two coarsest pyramid maps, 1 for every other output."""
    if num_outputs < 3:
        raise ValueError(f"expected at least 3 outputs (2 pyramid maps + refinement), got {num_outputs}")
    return [1 / 3, 2 / 3] + [1.0] * (num_outputs - 2)


def valid_mask(gt: torch.Tensor, max_disp: float = MAX_DISP) -> torch.Tensor:
    """Pixels whose ground truth is usable: 0 < gt < max_disp (0 marks invalid)."""
    return (gt > 0) & (gt < max_disp)


def multiscale_loss(outputs: list[torch.Tensor], gt: torch.Tensor, max_disp: float = MAX_DISP) -> torch.Tensor:
    """Weighted sum over outputs of smooth-L1 at full resolution over valid pixels; ``gt`` is ``[B, H, W]``."""
    mask = valid_mask(gt, max_disp)
    if not bool(mask.any()):
        # keep the graph (and DDP's gradient hooks) alive on a batch with no valid pixel
        return sum(o.sum() * 0.0 for o in outputs)
    size = tuple(gt.shape[-2:])
    total = gt.new_zeros(())
    for w, out in zip(output_weights(len(outputs)), outputs):
        full = upsample_disparity(out.float().unsqueeze(1), size).squeeze(1)
        total = total + w * F.smooth_l1_loss(full[mask], gt[mask], reduction="mean")
    return total


def distillation_loss(outputs: list[torch.Tensor], teacher: list[torch.Tensor]) -> torch.Tensor:
    """In-place distillation: smooth-L1 of each output to the teacher's output at the same scale, at full resolution.

    Outputs are matched from the finest end (both lists end with the refined 1/2 and full-resolution maps; a
    sub-network with fewer scales lacks only the teacher's coarsest), weighted as ``multiscale_loss`` weights them,
    over every pixel: the teacher's dense answer teaches where the ground truth is missing too. The targets are
    detached, so no gradient reaches the teacher through its own answer.
    """
    if len(teacher) < len(outputs):
        raise ValueError(f"the teacher has {len(teacher)} outputs, fewer than the student's {len(outputs)}")
    targets = [t.detach().float() for t in teacher[len(teacher) - len(outputs) :]]
    size = tuple(targets[-1].shape[-2:])
    total = targets[-1].new_zeros(())
    for w, out, target in zip(output_weights(len(outputs)), outputs, targets):
        student = upsample_disparity(out.float().unsqueeze(1), size).squeeze(1)
        goal = upsample_disparity(target.unsqueeze(1), size).squeeze(1)
        total = total + w * F.smooth_l1_loss(student, goal, reduction="mean")
    return total
