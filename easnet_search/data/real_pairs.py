"""The real-pairs folder: rectified pairs from public benchmarks with ground truth, one sub-folder per pair.

Each pair folder holds ``left.png``, ``right.png``, ``disp.pfm`` (float32 disparity of the left view, ``inf`` = no
ground truth), optionally ``mask-nonocc.png`` (255 where the pixel is visible in both views) and ``source.json``
(``{"dataset": "kitti2015", "real": true, ...}``). The data is not shipped with the package (its terms are the
datasets' authors'): it is read from ``$EASNET_REAL_PAIRS``, ``../shared/data/real-pairs`` or a folder a user names.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset

from easnet_search.data.datasets import _clean_disparity
from easnet_search.data.readers import read_image, read_pfm

__all__ = [
    "DATASET_NAMES",
    "PAIR_FILES",
    "RealPair",
    "RealPairDamaged",
    "RealPairs",
    "RealPairsError",
    "RealPairsMissing",
    "dataset_name",
    "default_real_pairs_path",
    "load_real_pair",
    "load_real_pairs",
    "pair_folders",
    "real_pairs_candidates",
]

log = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]
T = TypeVar("T")
#: the files every pair folder must hold; the mask and source.json are optional
PAIR_FILES = ("left.png", "right.png", "disp.pfm")
MASK_FILE = "mask-nonocc.png"
SOURCE_FILE = "source.json"
ENV_VAR = "EASNET_REAL_PAIRS"
EXPECTED = (
    "one sub-folder per pair holding left.png, right.png, disp.pfm (float32 PFM, inf = no ground truth), "
    "optionally mask-nonocc.png (255 = non-occluded) and source.json (with a 'dataset' name)"
)

#: source.json's dataset (lower case) -> the benchmark it is reported under; the first matching prefix wins,
#: so kitti2012 and kitti2015 are both KITTI, middlebury2005 and middlebury2014Q both Middlebury
DATASET_NAMES: tuple[tuple[str, str], ...] = (
    ("eth3d", "ETH3D"),
    ("kitti", "KITTI"),
    ("middlebury", "Middlebury"),
    ("sceneflow", "FlyingThings3D"),
    ("flyingthings", "FlyingThings3D"),
)


class RealPairsError(OSError):
    """The real-pairs data cannot be used: a folder or file is missing or damaged (the message says which)."""


class RealPairsMissing(RealPairsError, FileNotFoundError):
    """The real-pairs folder, a pair folder or one of its files does not exist."""


class RealPairDamaged(RealPairsError):
    """A pair's file exists but cannot be read, or disagrees with the others (size, channels, no ground truth)."""


def dataset_name(raw: str) -> str:
    """The benchmark a pair is reported under (``kitti2015`` -> ``KITTI``); an unknown name is kept as it is."""
    low = raw.strip().lower()
    return next((name for prefix, name in DATASET_NAMES if low.startswith(prefix)), raw.strip())


def real_pairs_candidates() -> list[Path]:
    """Where the folder is looked for without ``$EASNET_REAL_PAIRS``: ``../shared`` beside a checkout (from the
    working directory, then from this file, which holds in an editable install), then under the working directory."""
    rel = Path("shared") / "data" / "real-pairs"
    found = [Path.cwd().resolve().parent / rel, Path(__file__).resolve().parents[2].parent / rel, Path.cwd() / rel]
    return list(dict.fromkeys(found))


def default_real_pairs_path() -> Path:
    """``$EASNET_REAL_PAIRS``, else the first of :func:`real_pairs_candidates` that exists (else the first)."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).expanduser()
    candidates = real_pairs_candidates()
    return next((c for c in candidates if c.is_dir()), candidates[0])


@dataclass
class RealPair:
    """One pair in memory: images ``[3, H, W]`` RGB in [0, 1], disparity ``[H, W]`` (0 = no ground truth)."""

    name: str
    dataset: str
    folder: Path
    left: torch.Tensor
    right: torch.Tensor
    disp: torch.Tensor
    #: True where the pixel is visible in both views; None when the folder has no mask
    nonocc: torch.Tensor | None = None
    #: source.json as read (empty when the folder has none)
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def size(self) -> tuple[int, int]:
        """``(H, W)`` of the pair."""
        return int(self.left.shape[-2]), int(self.left.shape[-1])

    @property
    def real(self) -> bool:
        """Whether the scene is real (source.json's ``real``; without it, every dataset but Scene Flow is)."""
        flag = self.source.get("real")
        return bool(flag) if isinstance(flag, bool) else self.dataset != "FlyingThings3D"

    def sample(self) -> dict[str, torch.Tensor]:
        """The pair as the package's datasets give one: ``left``, ``right``, ``disp`` (and ``nonocc`` if known)."""
        out = {"left": self.left, "right": self.right, "disp": self.disp}
        if self.nonocc is not None:
            out["nonocc"] = self.nonocc
        return out


def _read(reader: Callable[[Path], T], path: Path, what: str) -> T:
    """``reader(path)``, a missing file as ``RealPairsMissing`` and an unreadable one as ``RealPairDamaged``."""
    if not path.is_file():
        raise RealPairsMissing(
            f"real-pairs: {path.parent} has no {path.name} ({what}); each pair folder holds {', '.join(PAIR_FILES)}"
        )
    try:
        return reader(path)
    except (ValueError, OSError) as exc:
        raise RealPairDamaged(f"real-pairs: damaged {what} {path}: {exc}") from exc


def _read_mask(path: Path) -> np.ndarray:
    """``mask-nonocc.png``: an 8-bit grey (or 1-bit) PNG, 255 = non-occluded -> bool ``[H, W]``."""
    with Image.open(path) as img:
        img.load()
        if img.mode not in ("L", "1"):
            raise ValueError(f"expected an 8-bit grey PNG (255 = non-occluded), got mode {img.mode!r}")
        # only 255 means "visible in both views": MiddEval3's own masks also hold 128 (occluded) and 0 (no GT)
        return np.asarray(img.convert("L")) == 255


def _read_source(path: Path) -> dict[str, Any]:
    """``source.json`` as a dict with a string ``dataset``."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not valid JSON ({exc})") from exc
    if not isinstance(data, dict) or not isinstance(data.get("dataset"), str) or not data["dataset"].strip():
        raise ValueError("expected a JSON object with a non-empty string 'dataset'")
    return data


def _read_disp(path: Path) -> np.ndarray:
    disp = read_pfm(path)
    if disp.ndim != 2:
        raise ValueError(f"expected a single-channel ('Pf') disparity PFM, got shape {disp.shape}")
    return disp


def _size_check(folder: Path, name: str, shape: tuple[int, ...], want: tuple[int, int]) -> None:
    if tuple(shape[-2:]) != want:
        raise RealPairDamaged(
            f"real-pairs: {folder / name} is {shape[-2]}x{shape[-1]} (HxW) but left.png is {want[0]}x{want[1]}"
        )


def load_real_pair(folder: PathLike) -> RealPair:
    """Read one pair folder; ``RealPairsMissing`` / ``RealPairDamaged`` name the file and what it should be."""
    folder = Path(folder)
    left = _read(read_image, folder / "left.png", "left image (8-bit PNG)")
    size = (int(left.shape[1]), int(left.shape[2]))
    right = _read(read_image, folder / "right.png", "right image (8-bit PNG)")
    _size_check(folder, "right.png", right.shape, size)
    raw = _read(_read_disp, folder / "disp.pfm", "disparity (float32 PFM, inf = no ground truth)")
    _size_check(folder, "disp.pfm", raw.shape, size)
    # inf (and NaN, and non-positive values) become the package's one "no ground truth" marker, 0
    disp = _clean_disparity(raw)
    if not (disp > 0).any():
        raise RealPairDamaged(f"real-pairs: {folder / 'disp.pfm'} has no ground-truth pixel (all inf or <= 0)")
    nonocc = None
    if (folder / MASK_FILE).exists():
        mask = _read(_read_mask, folder / MASK_FILE, "occlusion mask (8-bit grey PNG, 255 = non-occluded)")
        _size_check(folder, MASK_FILE, mask.shape, size)
        nonocc = torch.from_numpy(mask)
    if (folder / SOURCE_FILE).exists():
        source = _read(_read_source, folder / SOURCE_FILE, "source.json")
        dataset = dataset_name(source["dataset"])
    else:
        # a user's own folder may lack source.json: the folder name's prefix (kitti2015-000000_10 -> kitti2015)
        source, dataset = {}, dataset_name(folder.name.split("-")[0])
        log.info("real-pairs: %s has no %s; reporting it under %s", folder, SOURCE_FILE, dataset)
    return RealPair(
        name=folder.name,
        dataset=dataset,
        folder=folder,
        left=torch.from_numpy(left),
        right=torch.from_numpy(right),
        disp=torch.from_numpy(disp),
        nonocc=nonocc,
        source=source,
    )


def pair_folders(root: PathLike | None = None) -> list[Path]:
    """The pair folders under ``root`` (default :func:`default_real_pairs_path`), sorted by name; ``root`` itself
    when it is one pair folder. ``RealPairsMissing`` says where it looked and what it expects."""
    folder = Path(root).expanduser() if root is not None else default_real_pairs_path()
    if not folder.is_dir():
        if root is not None:
            where = f"no folder {folder}"
        elif os.environ.get(ENV_VAR):
            where = f"no folder {folder} ({ENV_VAR})"
        else:
            where = "no folder " + " nor ".join(str(c) for c in real_pairs_candidates())
        raise RealPairsMissing(
            f"real-pairs: {where} (expected {EXPECTED}); the pairs are not shipped with the package: run from the "
            f"clone beside ../shared, or point {ENV_VAR} or real-pairs:<folder> at a folder holding them"
        )
    if (folder / "left.png").exists():
        return [folder]
    found = []
    for child in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if (child / "left.png").exists():
            found.append(child)
        elif any((child / f).exists() for f in PAIR_FILES):
            raise RealPairsMissing(f"real-pairs: {child} has no left.png (a pair folder holds {', '.join(PAIR_FILES)})")
    if not found:
        raise RealPairsMissing(f"real-pairs: no pair folder in {folder} (expected {EXPECTED})")
    return found


def load_real_pairs(root: PathLike | None = None, limit: int | None = None) -> list[RealPair]:
    """Every pair under ``root`` read into memory once (at most ``limit``), sorted by folder name."""
    folders = pair_folders(root)[:limit] if limit is not None else pair_folders(root)
    pairs = [load_real_pair(f) for f in folders]
    log.info("real-pairs: %d pairs from %s", len(pairs), folders[0].parent if folders else root)
    return pairs


class RealPairs(Dataset):
    """The real-pairs folder as a dataset of the package's sample dicts (plus ``nonocc`` where a mask exists)."""

    def __init__(self, root: PathLike | None = None, pairs: Sequence[RealPair] | None = None) -> None:
        self.pairs: list[RealPair] = list(pairs) if pairs is not None else load_real_pairs(root)
        self.root = self.pairs[0].folder.parent if self.pairs else Path(root or default_real_pairs_path())
        self.name = "RealPairs"

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        return self.pairs[index].sample()

    def __repr__(self) -> str:
        return f"RealPairs({len(self)} pairs in {self.root})"
