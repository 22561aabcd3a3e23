"""What every EASNet network shares: input checks, padding, cost volumes, aggregation, regression, refinement."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from easnet_search.modules.aggregation import DISPARITIES, MAX_DISP, Aggregation
from easnet_search.modules.refinement import Refinement
from easnet_search.ops.cost_volume import correlation_volume
from easnet_search.ops.disparity import resize, soft_argmax, upsample_disparity

#: inputs are padded up to a multiple of this (1/24 features, one more /2 inside fusion)
PAD_MULTIPLE = 48
MIN_SIZE = 48
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "MAX_DISP",
    "StereoNet",
    "StereoTrace",
    "check_resolution",
    "denormalize_image",
    "format_resolution",
    "normalize_image",
    "padded_size",
    "parse_resolution",
]


def _imagenet_stats(like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    # built in the input's own dtype (not cast from float32), so float64 inputs get the exact constants
    mean = torch.tensor(IMAGENET_MEAN, dtype=like.dtype, device=like.device).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=like.dtype, device=like.device).view(3, 1, 1)
    return mean, std


def normalize_image(rgb: torch.Tensor) -> torch.Tensor:
    """``[B, 3, H, W]`` (or one ``[3, H, W]``) RGB in [0, 1] -> the ImageNet-normalised input the network expects."""
    mean, std = _imagenet_stats(rgb)
    return (rgb - mean) / std


def denormalize_image(x: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`normalize_image`, e.g. to look at a training crop."""
    mean, std = _imagenet_stats(x)
    return x * std + mean


def padded_size(resolution: tuple[int, int]) -> tuple[int, int]:
    """The size the network runs at for an ``(H, W)`` input: both rounded up to a multiple of ``PAD_MULTIPLE``."""
    h, w = resolution
    return h + (-h) % PAD_MULTIPLE, w + (-w) % PAD_MULTIPLE


def check_resolution(resolution: object) -> tuple[int, int]:
    """``resolution`` as ``(H, W)`` ints of at least ``MIN_SIZE``; a ``ValueError`` naming the problem otherwise."""
    if (
        not isinstance(resolution, (tuple, list))
        or len(resolution) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) for v in resolution)
    ):
        raise ValueError(f"resolution must be a pair of ints (H, W), got {resolution!r}")
    h, w = resolution
    if h < MIN_SIZE or w < MIN_SIZE:
        raise ValueError(f"resolution must be at least {MIN_SIZE}x{MIN_SIZE}, got {h}x{w}")
    return h, w


def parse_resolution(text: str) -> tuple[int, int]:
    """``"540x960"`` -> ``(540, 960)``; anything else is a ``ValueError`` naming the accepted form."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isascii() and p.strip().isdigit() for p in parts):
        raise ValueError(f"resolution {text!r} is not of the form HxW, e.g. 540x960")
    return check_resolution((int(parts[0]), int(parts[1])))


def format_resolution(resolution: Sequence[int]) -> str:
    """``(540, 960)`` -> ``"540x960"``."""
    return f"{int(resolution[0])}x{int(resolution[1])}"


@dataclass
class StereoTrace:
    """Every intermediate of one forward pass (left-view features, costs, aggregated volumes, outputs)."""

    features: list[torch.Tensor]
    costs: list[torch.Tensor]
    aggregated: list[torch.Tensor]
    #: the S regressed maps from coarsest to finest, then the refined maps that ran (1/2, then full resolution)
    outputs: list[torch.Tensor]

    @property
    def disparity(self) -> torch.Tensor:
        """The final disparity ``[B, h, w]``: full resolution with both refinements, else the last that ran."""
        return self.outputs[-1]


def check_pair(left: object, right: object) -> None:
    """Raise ``ValueError`` naming the problem if ``left``/``right`` are not a valid image pair."""
    for name, t in (("left", left), ("right", right)):
        if not isinstance(t, torch.Tensor):
            raise ValueError(f"{name} must be a torch.Tensor [B, 3, H, W], got {type(t).__name__}")
        if t.dim() != 4:
            raise ValueError(f"{name} must be 4-D [B, 3, H, W], got shape {list(t.shape)}")
        if t.size(1) != 3:
            raise ValueError(f"{name} must have 3 (RGB) channels, got {t.size(1)} (shape {list(t.shape)})")
        if not t.is_floating_point():
            raise ValueError(f"{name} must be a floating-point tensor (normalised RGB), got dtype {t.dtype}")
        if t.size(2) < MIN_SIZE or t.size(3) < MIN_SIZE:
            raise ValueError(f"{name} is {t.size(2)}x{t.size(3)}; images must be at least {MIN_SIZE}x{MIN_SIZE} pixels")
    assert isinstance(left, torch.Tensor) and isinstance(right, torch.Tensor)
    if left.shape != right.shape:
        raise ValueError(f"left and right must have the same shape, got {list(left.shape)} and {list(right.shape)}")


def trace_inputs(left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Checked float32 inputs of a traced pass, which runs at the input's own size: a multiple of ``PAD_MULTIPLE``."""
    check_pair(left, right)
    h, w = left.shape[-2:]
    if padded_size((h, w)) != (h, w):
        raise ValueError(
            f"trace runs at the input's own size, which must be a multiple of {PAD_MULTIPLE} (got {h}x{w}); "
            "call the network itself for other sizes (it pads), or crop"
        )
    return as_input(left), as_input(right)


def as_input(x: torch.Tensor) -> torch.Tensor:
    """Images as float32 (float64 from ``numpy / 255`` and half inputs alike); autocast lowers them where it pays."""
    return x if x.dtype == torch.float32 else x.float()


class StereoNet(nn.Module):
    """Base of the supernet and of extracted sub-networks: everything after the feature pyramid."""

    aggregation: Aggregation
    refinement: nn.ModuleList

    def _init_head(self, num_scales: int, num_refinements: int = 2) -> None:
        self.aggregation = Aggregation(num_scales)
        self.refinement = nn.ModuleList([Refinement() for _ in range(num_refinements)])

    def _trace(
        self,
        left: torch.Tensor,
        right: torch.Tensor,
        features: Callable[[torch.Tensor], list[torch.Tensor]],
        refine: int = 2,
    ) -> StereoTrace:
        """One pass, running the first ``refine`` refinement stages (0: the outputs stop at the 1/3 regression)."""
        b = left.size(0)
        both = features(torch.cat((left, right), 0))
        fl = [f[:b] for f in both]
        fr = [f[b:] for f in both]
        costs = [correlation_volume(a, c, DISPARITIES[s]) for s, (a, c) in enumerate(zip(fl, fr))]
        aggregated = self.aggregation(costs)
        pyramid = [soft_argmax(a) for a in aggregated]
        outputs = pyramid[::-1]
        if refine >= 1:
            h, w = left.shape[-2:]
            half = (h // 2, w // 2)
            outputs.append(self.refinement[0](pyramid[0], resize(left, half), resize(right, half)))
        if refine >= 2:
            outputs.append(self.refinement[1](outputs[-1], left, right))
        return StereoTrace(fl, costs, aggregated, outputs)

    def _run(
        self,
        left: torch.Tensor,
        right: torch.Tensor,
        features: Callable[[torch.Tensor], list[torch.Tensor]],
        refine: int = 2,
    ) -> torch.Tensor | list[torch.Tensor]:
        check_pair(left, right)
        left, right = as_input(left), as_input(right)
        h, w = left.shape[-2:]
        full_h, full_w = padded_size((h, w))
        ph, pw = full_h - h, full_w - w
        if self.training:
            if ph or pw:
                raise ValueError(
                    f"in train mode the input size must be a multiple of {PAD_MULTIPLE} (got {h}x{w}); "
                    "crop training samples accordingly"
                )
            return self._trace(left, right, features, refine).outputs
        if ph or pw:
            # pad at the top and on the right, as the authors' evaluation does; disparity is unaffected
            left = F.pad(left, (0, pw, ph, 0))
            right = F.pad(right, (0, pw, ph, 0))
        disp = self._trace(left, right, features, refine).disparity
        # with fewer than two refinements the answer is at 1/3 or 1/2 scale: upsampled, values rescaled
        # [:, 0], not squeeze(1): the exporter turns squeeze into an ONNX If on the run-time shape, which NNCF's
        # INT8 quantization walks as extra graphs (a third of its time)
        disp = upsample_disparity(disp.unsqueeze(1), (full_h, full_w))[:, 0]
        return disp[:, ph:, : disp.size(-1) - pw]
