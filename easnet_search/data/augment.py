"""Training augmentation and evaluation transform: random crop (+ optional colour jitter) and ImageNet normalisation.

As in the authors' reference training: one random window cropped from left, right and disparity alike, then
the images normalised with the ImageNet statistics the network expects. Colour jitter is off by default.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from easnet_search.stereo import denormalize_image, normalize_image

__all__ = ["EvalTransform", "TrainAugment", "denormalize", "normalize"]

#: the data package's names for the network's input convention, which lives in easnet_search.stereo
normalize = normalize_image
denormalize = denormalize_image


def _check_sample(sample: dict[str, Any], where: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    try:
        left, right, disp = sample["left"], sample["right"], sample["disp"]
    except (KeyError, TypeError):
        raise ValueError(
            f"{where}: expected a dict with 'left', 'right' and 'disp', got {type(sample).__name__}"
        ) from None
    if left.dim() != 3 or left.shape[0] != 3 or right.shape != left.shape or disp.shape != left.shape[1:]:
        raise ValueError(
            f"{where}: expected left/right [3, H, W] and disp [H, W], got {list(left.shape)}, {list(right.shape)},"
            f" {list(disp.shape)}"
        )
    return left, right, disp


def _jitter(rgb: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Brightness, contrast, saturation and gamma, each drawn independently (called once per view)."""
    brightness, contrast, saturation, gamma = rng.uniform(0.8, 1.2, 4)
    rgb = rgb * float(brightness)
    mean = rgb.mean()
    rgb = (rgb - mean) * float(contrast) + mean
    grey = (0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2]).unsqueeze(0)
    rgb = (rgb - grey) * float(saturation) + grey
    return rgb.clamp(0.0, 1.0).pow(float(gamma))


class TrainAugment(Dataset):
    """Wraps a stereo dataset: random ``crop`` (H, W) window, optional colour jitter, ImageNet normalisation.

    Deterministic per ``(seed, epoch, index)``; call :meth:`set_epoch` before each epoch's iterator is created
    (DataLoader workers copy the dataset then, so with ``persistent_workers`` the epoch would not reach them).
    Images smaller than the crop are padded at the bottom/right with zeros after normalisation (the mean colour)
    and disparity 0 (invalid). Jitter, when on, is drawn independently for the two views.
    """

    def __init__(
        self, dataset: Dataset, crop: tuple[int, int] = (288, 576), seed: int = 0, color_jitter: bool = False
    ) -> None:
        if len(crop) != 2 or min(crop) < 1:
            raise ValueError(f"TrainAugment crop must be (H, W) with positive sizes, got {crop!r}")
        self.dataset = dataset
        self.crop = (int(crop[0]), int(crop[1]))
        self.seed = int(seed)
        self.color_jitter = color_jitter
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose random crops (and jitter) ``__getitem__`` draws."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        sample = self.dataset[index]
        left, right, disp = _check_sample(sample, type(self).__name__)
        rng = np.random.default_rng([self.seed, self.epoch, index])
        ch, cw = self.crop
        h, w = disp.shape
        y0 = int(rng.integers(0, h - ch + 1)) if h > ch else 0
        x0 = int(rng.integers(0, w - cw + 1)) if w > cw else 0
        left = left[:, y0 : y0 + ch, x0 : x0 + cw]
        right = right[:, y0 : y0 + ch, x0 : x0 + cw]
        disp = disp[y0 : y0 + ch, x0 : x0 + cw]
        if self.color_jitter:
            left, right = _jitter(left, rng), _jitter(right, rng)
        left, right = normalize(left), normalize(right)
        pad_h, pad_w = ch - left.shape[1], cw - left.shape[2]
        if pad_h or pad_w:
            left = F.pad(left, (0, pad_w, 0, pad_h))
            right = F.pad(right, (0, pad_w, 0, pad_h))
            disp = F.pad(disp, (0, pad_w, 0, pad_h))
        out = dict(sample)
        out.update(left=left.contiguous(), right=right.contiguous(), disp=disp.contiguous())
        return out


class EvalTransform:
    """Only the ImageNet normalisation of both images; a callable on a sample dict, or :meth:`wrap` a dataset."""

    def __call__(self, sample: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        left, right, _ = _check_sample(sample, type(self).__name__)
        out = dict(sample)
        out.update(left=normalize(left), right=normalize(right))
        return out

    def wrap(self, dataset: Dataset) -> Dataset:
        """``dataset`` with this transform applied to every sample."""
        return _Mapped(dataset, self)


class _Mapped(Dataset):
    def __init__(self, dataset: Dataset, transform: EvalTransform) -> None:
        self.dataset = dataset
        self.transform = transform

    def __len__(self) -> int:
        return len(self.dataset)  # type: ignore[arg-type]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return self.transform(self.dataset[index])
