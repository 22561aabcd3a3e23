"""Real stereo pairs without ground truth (``../shared/data/real-unlabeled``: Middlebury 2014 test scenes), for
self-supervised adaptation: random rescaled crops, with optional sparse pseudo-labels.

The pairs are read from the folder, never copied into the package. ``$EASNET_REAL_UNLABELED`` names another one.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from easnet_search.data.readers import read_image
from easnet_search.stereo import normalize_image

__all__ = ["ENV_VAR", "RealUnlabeled", "UnlabeledPair", "default_unlabeled_path", "load_unlabeled_pairs"]

log = logging.getLogger(__name__)
ENV_VAR = "EASNET_REAL_UNLABELED"


def default_unlabeled_path() -> Path:
    """``$EASNET_REAL_UNLABELED``, else ``shared/data/real-unlabeled`` beside the checkout (from the working
    directory, then from this file, which holds in an editable install)."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    rel = Path("shared") / "data" / "real-unlabeled"
    candidates = [Path.cwd().resolve().parent / rel, Path(__file__).resolve().parents[2].parent / rel]
    return next((c for c in candidates if c.is_dir()), candidates[0])


class UnlabeledPair:
    """One rectified pair as uint8 ``[H, W, 3]`` arrays, its name and its stated disparity range (or None)."""

    def __init__(self, name: str, left: np.ndarray, right: np.ndarray, ndisp: int | None) -> None:
        if left.shape != right.shape:
            raise ValueError(f"{name}: left {left.shape} and right {right.shape} differ in size")
        self.name, self.left, self.right, self.ndisp = name, left, right, ndisp


def _ndisp(calib: Path) -> int | None:
    if not calib.is_file():
        return None
    for line in calib.read_text().splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "ndisp":
            try:
                return int(float(value))
            except ValueError:
                return None
    return None


def load_unlabeled_pairs(root: str | os.PathLike[str] | None = None) -> list[UnlabeledPair]:
    """Every ``<scene>/left.png`` + ``right.png`` under ``root`` (default :func:`default_unlabeled_path`)."""
    root = Path(root) if root else default_unlabeled_path()
    if not root.is_dir():
        raise FileNotFoundError(
            f"no real unlabeled pairs at {root}: expected folders holding left.png and right.png (set "
            f"${ENV_VAR} or --real-unlabeled to another folder)"
        )
    pairs = []
    for folder in sorted(p for p in root.iterdir() if (p / "left.png").is_file() and (p / "right.png").is_file()):
        left = np.rint(read_image(folder / "left.png").transpose(1, 2, 0) * 255).astype(np.uint8)
        right = np.rint(read_image(folder / "right.png").transpose(1, 2, 0) * 255).astype(np.uint8)
        pairs.append(UnlabeledPair(folder.name, left, right, _ndisp(folder / "calib.txt")))
    if not pairs:
        raise FileNotFoundError(f"{root}: no pair folders (each needs left.png and right.png)")
    return pairs


class RealUnlabeled(Dataset):
    """Random crops of real pairs, each rescaled by a random factor first (disparities scale with it).

    Sample ``i`` (deterministic per ``(seed, i)``) is ``{"left", "right": normalised [3, h, w], "disp": [h, w]}``
    with ``disp`` the pair's pseudo-label rescaled (nearest) and cropped alike, 0 where it has none (all 0 without
    ``labels``). ``labels(pair)`` gives a float32 ``[H, W]`` label per pair, computed once here. A pair's scale is
    capped so that its stated disparity range (``ndisp``) stays within ``max_disp`` (the network's 192 px).
    """

    def __init__(
        self,
        pairs: list[UnlabeledPair],
        crop: tuple[int, int],
        scales: tuple[float, float] = (0.6, 1.4),
        seed: int = 0,
        labels: Callable[[UnlabeledPair], np.ndarray] | None = None,
        length: int = 10**9,
        max_disp: float = 192.0,
    ) -> None:
        if not pairs:
            raise ValueError("RealUnlabeled needs at least one pair")
        if not 0 < scales[0] <= scales[1]:
            raise ValueError(f"RealUnlabeled scales must be 0 < min <= max, got {scales!r}")
        self.pairs, self.crop, self.scales, self.seed, self.length = pairs, tuple(crop), scales, int(seed), int(length)
        self.max_disp = float(max_disp)
        self.images = [
            (
                torch.from_numpy(p.left).permute(2, 0, 1).contiguous(),
                torch.from_numpy(p.right).permute(2, 0, 1).contiguous(),
            )
            for p in pairs
        ]
        self.labels = [torch.from_numpy(labels(p)) if labels else None for p in pairs]

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, int(index), 0x5E1F])
        k = int(rng.integers(len(self.pairs)))
        left, right = self.images[k]
        label = self.labels[k]
        h, w = left.shape[-2:]
        ch, cw = self.crop
        cap = self.max_disp / self.pairs[k].ndisp if self.pairs[k].ndisp else math.inf
        lo = max(ch / h, cw / w, min(self.scales[0], cap))  # the crop must fit, whatever the cap
        hi = max(lo, min(self.scales[1], cap))
        s = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        size = (max(ch, round(h * s)), max(cw, round(w * s)))
        y0 = int(rng.integers(0, size[0] - ch + 1))
        x0 = int(rng.integers(0, size[1] - cw + 1))
        both = torch.stack((left, right)).float() / 255.0
        if size != (h, w):
            both = F.interpolate(both, size=size, mode="bilinear", align_corners=False, antialias=size[1] < w)
        both = both[..., y0 : y0 + ch, x0 : x0 + cw].clamp(0.0, 1.0)
        disp = torch.zeros(ch, cw)
        if label is not None:
            full = label[None, None]
            if size != (h, w):
                full = F.interpolate(full, size=size, mode="nearest") * (size[1] / w)
            disp = full[0, 0, y0 : y0 + ch, x0 : x0 + cw].contiguous()
        return {"left": normalize_image(both[0]), "right": normalize_image(both[1]), "disp": disp}
