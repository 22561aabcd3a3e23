"""Stereo datasets as torch ``Dataset``s over the folder layouts of the public downloads.

Every ``__getitem__`` returns ``{"left": float32 [3, H, W] RGB in [0, 1], "right": same, "disp": float32 [H, W]}``
with the disparity in pixels of the left view and 0 where it is invalid (non-finite or non-positive values in
the files are treated as invalid too). No normalisation happens here: see :mod:`easnet_search.data.augment`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from easnet_search.data.readers import read_disparity, read_image, read_kitti_disparity, read_sintel_disparity

__all__ = [
    "KITTI2012",
    "KITTI2015",
    "Interleaved",
    "SceneFlow",
    "SceneFlowSample",
    "Sintel",
    "StereoDataset",
    "StereoFolder",
    "default_sample_path",
]

logger = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]
DisparityReader = Callable[[PathLike], np.ndarray]
#: a sample's files: left image, right image, and the left-view disparity (None: no ground truth)
Sample = tuple[Path, Path, Path | None]

_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".bmp", ".tif", ".tiff", ".webp")
_DISP_SUFFIXES = (".pfm", ".png")


def default_sample_path() -> Path:
    """The Scene Flow sample pair: ``$EASNET_SAMPLE_DIR``, else ``shared/data/sceneflow-sample`` beside the
    repository (found from this file in an editable install, or from the working directory in a checkout)."""
    env = os.environ.get("EASNET_SAMPLE_DIR")
    if env:
        return Path(env)
    candidates = sample_candidates()
    return next((c for c in candidates if c.is_dir()), candidates[0])


def sample_candidates() -> list[Path]:
    """Where the sample pair is looked for without ``$EASNET_SAMPLE_DIR``: beside a checkout (from the working
    directory, then from this file, which holds in an editable install), then under the working directory."""
    rel = Path("shared") / "data" / "sceneflow-sample"
    found = [Path.cwd().resolve().parent / rel, Path(__file__).resolve().parents[2].parent / rel, Path.cwd() / rel]
    return list(dict.fromkeys(found))


def _clean_disparity(disp: np.ndarray) -> np.ndarray:
    # One invalid marker for every dataset: 0. NaN/inf and non-positive values cannot be matched against.
    disp = np.asarray(disp, dtype=np.float32)
    return np.where(np.isfinite(disp) & (disp > 0), disp, np.float32(0.0)).astype(np.float32, copy=False)


class StereoDataset(Dataset):
    """A list of (left, right, disparity) files read on demand; the base of every file-backed dataset here."""

    def __init__(self, samples: Sequence[Sample], read_disp: DisparityReader = read_disparity, name: str = "") -> None:
        self.samples: list[Sample] = list(samples)
        self.read_disp = read_disp
        self.name = name or type(self).__name__

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        left_path, right_path, disp_path = self.samples[index]
        left = read_image(left_path)
        right = read_image(right_path)
        if left.shape != right.shape:
            raise ValueError(
                f"{self.name}: left {left_path} is {left.shape[1]}x{left.shape[2]} (HxW) but right {right_path}"
                f" is {right.shape[1]}x{right.shape[2]}"
            )
        if disp_path is None:
            disp = np.zeros(left.shape[1:], np.float32)
        else:
            disp = _clean_disparity(self.read_disp(disp_path))
            if disp.shape != left.shape[1:]:
                raise ValueError(
                    f"{self.name}: disparity {disp_path} is {disp.shape[0]}x{disp.shape[1]} (HxW) but image"
                    f" {left_path} is {left.shape[1]}x{left.shape[2]}"
                )
        return {"left": torch.from_numpy(left), "right": torch.from_numpy(right), "disp": torch.from_numpy(disp)}

    def __repr__(self) -> str:
        return f"{self.name}({len(self)} pairs)"


def _root_dir(root: PathLike, dataset: str, expected: str) -> Path:
    root = Path(root).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"{dataset}: root {root} is not a folder (expected it to hold {expected})")
    return root


def _sub_dir(root: Path, rel: str, dataset: str, expected: str) -> Path:
    path = root / rel
    if not path.is_dir():
        raise FileNotFoundError(f"{dataset}: missing folder {path} under root {root} (expected {expected})")
    return path


def _require(path: Path, dataset: str, what: str) -> Path:
    if not path.is_file():
        raise FileNotFoundError(f"{dataset}: missing {what} {path}")
    return path


def _nonempty(samples: list[Sample], dataset: str, root: Path, expected: str) -> list[Sample]:
    if not samples:
        raise FileNotFoundError(f"{dataset}: no stereo pairs found under {root} (expected {expected})")
    return samples


def _pairs(
    left_dir: Path,
    pattern: str,
    right_of: Callable[[Path], Path],
    disp_of: Callable[[Path], Path] | None,
    dataset: str,
) -> list[Sample]:
    """Every left image matching ``pattern`` under ``left_dir`` with its right image and disparity (all required)."""
    out: list[Sample] = []
    for left in sorted(left_dir.glob(pattern)):
        right = _require(right_of(left), dataset, f"right image for {left}:")
        disp = _require(disp_of(left), dataset, f"disparity for {left}:") if disp_of is not None else None
        out.append((left, right, disp))
    return out


# --------------------------------------------------------------------------------------------------------------
# Scene Flow
# --------------------------------------------------------------------------------------------------------------
def _find_subset(root: Path, name: str) -> Path:
    """``root/<name>`` matched case-insensitively (FlyingThings3D, Monkaa, Driving), else ``root`` itself."""
    for child in sorted(root.iterdir()):
        if child.is_dir() and child.name.lower() == name:
            return child
    return root


def _sceneflow_subset(root: Path, subset: str, split: str, pass_: str) -> list[Sample]:
    base = _find_subset(root, subset)
    frames_name = f"frames_{pass_}"
    # Per subset: the folder of frames below frames_<pass>/ and the glob of left images below it.
    layout = {
        "flyingthings3d": (split.upper(), "*/*/left/*.png", "TRAIN|TEST/{A,B,C}/NNNN/left/NNNN.png"),
        "monkaa": (".", "*/left/*.png", "<scene>/left/NNNN.png"),
        "driving": (
            ".",
            "*_focallength/scene_*/*/left/*.png",
            "{15mm,35mm}_focallength/scene_*/{fast,slow}/left/*.png",
        ),
    }
    rel, pattern, human = layout[subset]
    expected = f"{frames_name}/{human} with disparity/.../left/NNNN.pfm, in {root}/{subset}/ or in {root}/ directly"
    frames = base / frames_name / rel
    disparity = base / "disparity" / rel
    if not frames.is_dir():
        raise FileNotFoundError(
            f"SceneFlow: {subset} not found: no folder {frames} (expected {expected});"
            " pass subsets=... to use only the subsets you have"
        )
    if not disparity.is_dir():
        raise FileNotFoundError(f"SceneFlow: {subset}: no disparity folder {disparity} (expected {expected})")

    def right_of(left: Path) -> Path:
        return left.parent.parent / "right" / left.name

    def disp_of(left: Path) -> Path:
        return (disparity / left.relative_to(frames)).with_suffix(".pfm")

    samples = _pairs(frames, pattern, right_of, disp_of, f"SceneFlow ({subset})")
    return _nonempty(samples, f"SceneFlow ({subset})", frames, expected)


class SceneFlow(StereoDataset):
    """Scene Flow (FlyingThings3D, Monkaa, Driving) in the layout of the official download.

    ``root`` holds each subset in a sub-folder named ``flyingthings3d``, ``monkaa`` and ``driving`` (any
    capitalisation: ``FlyingThings3D/`` works), or the three downloads extracted straight into ``root``::

        flyingthings3d/frames_finalpass/{TRAIN,TEST}/{A,B,C}/NNNN/{left,right}/NNNN.png
        flyingthings3d/disparity/{TRAIN,TEST}/{A,B,C}/NNNN/left/NNNN.pfm
        monkaa/frames_finalpass/<scene>/{left,right}/NNNN.png     monkaa/disparity/<scene>/left/NNNN.pfm
        driving/frames_finalpass/{15mm,35mm}_focallength/scene_{backwards,forwards}/{fast,slow}/{left,right}/NNNN.png
        driving/disparity/...                                     (same sub-path, left/NNNN.pfm)

    The official split: FlyingThings3D ``TRAIN`` vs ``TEST``; Monkaa and Driving are train-only, so
    ``split="test"`` uses FlyingThings3D only. Every requested subset must be present (pass ``subsets`` to choose).
    ``pass_`` is ``"finalpass"`` or ``"cleanpass"``.
    """

    SUBSETS = ("flyingthings3d", "monkaa", "driving")
    TRAIN_ONLY = ("monkaa", "driving")

    def __init__(
        self,
        root: PathLike,
        split: str = "train",
        subsets: Iterable[str] = ("flyingthings3d", "monkaa", "driving"),
        pass_: str = "finalpass",
    ) -> None:
        if split not in ("train", "test"):
            raise ValueError(f"SceneFlow split must be 'train' or 'test', got {split!r}")
        if pass_ not in ("finalpass", "cleanpass"):
            raise ValueError(f"SceneFlow pass_ must be 'finalpass' or 'cleanpass', got {pass_!r}")
        subsets = tuple(s.lower() for s in subsets)
        unknown = sorted(set(subsets) - set(self.SUBSETS))
        if unknown or not subsets:
            raise ValueError(f"SceneFlow subsets must be a non-empty selection of {self.SUBSETS}, got {subsets!r}")
        root = _root_dir(root, "SceneFlow", f"the subsets {', '.join(self.SUBSETS)}")
        used = [s for s in subsets if split == "train" or s not in self.TRAIN_ONLY]
        if not used:
            raise ValueError(f"SceneFlow: {', '.join(subsets)} have no test split (only flyingthings3d does)")
        samples: list[Sample] = []
        for subset in used:
            found = _sceneflow_subset(root, subset, split, pass_)
            logger.info("SceneFlow %s %s: %d pairs", subset, split, len(found))
            samples += found
        super().__init__(samples, read_disparity, name=f"SceneFlow[{split}]")
        self.root, self.split, self.subsets, self.pass_ = root, split, tuple(used), pass_


# --------------------------------------------------------------------------------------------------------------
# KITTI, Sintel, plain folders, the shared sample
# --------------------------------------------------------------------------------------------------------------
def _kitti(root: PathLike, split: str, folders: tuple[str, str, str], dataset: str) -> tuple[Path, list[Sample]]:
    if split not in ("training", "testing"):
        raise ValueError(f"{dataset} split must be 'training' or 'testing', got {split!r}")
    left_name, right_name, disp_name = folders
    expected = f"{split}/{left_name}/*_10.png, {split}/{right_name}/*_10.png" + (
        f" and {split}/{disp_name}/*_10.png" if split == "training" else ""
    )
    root = _root_dir(root, dataset, expected)
    left_dir = _sub_dir(root, f"{split}/{left_name}", dataset, expected)
    right_dir = _sub_dir(root, f"{split}/{right_name}", dataset, expected)
    disp_of = None
    if split == "training":
        # KITTI ships ground truth for the training half only; testing pairs come with an all-invalid map.
        disp_dir = _sub_dir(root, f"{split}/{disp_name}", dataset, expected)

        def disp_of(left: Path) -> Path:
            return disp_dir / left.name

    samples = _pairs(left_dir, "*_10.png", lambda p: right_dir / p.name, disp_of, dataset)
    return root, _nonempty(samples, dataset, left_dir, expected)


class KITTI2015(StereoDataset):
    """KITTI 2015 scene flow benchmark: ``training/image_2``, ``image_3``, ``disp_occ_0`` (``*_10.png``).

    ``split="testing"`` reads ``testing/image_2`` / ``image_3`` with an all-zero (invalid) disparity.
    """

    def __init__(self, root: PathLike, split: str = "training") -> None:
        root, samples = _kitti(root, split, ("image_2", "image_3", "disp_occ_0"), "KITTI2015")
        super().__init__(samples, read_kitti_disparity, name=f"KITTI2015[{split}]")
        self.root, self.split = root, split


class KITTI2012(StereoDataset):
    """KITTI 2012 stereo benchmark: ``training/colored_0``, ``colored_1``, ``disp_occ`` (``*_10.png``)."""

    def __init__(self, root: PathLike, split: str = "training") -> None:
        root, samples = _kitti(root, split, ("colored_0", "colored_1", "disp_occ"), "KITTI2012")
        super().__init__(samples, read_kitti_disparity, name=f"KITTI2012[{split}]")
        self.root, self.split = root, split


class Sintel(StereoDataset):
    """MPI Sintel stereo: ``training/{clean,final}_{left,right}/<scene>/frame_XXXX.png``, ground truth in
    ``training/disparities/<scene>/frame_XXXX.png`` (RGB-encoded)."""

    def __init__(self, root: PathLike, pass_: str = "clean") -> None:
        if pass_ not in ("clean", "final"):
            raise ValueError(f"Sintel pass_ must be 'clean' or 'final', got {pass_!r}")
        expected = (
            f"training/{pass_}_left/<scene>/frame_XXXX.png, training/{pass_}_right/... and"
            " training/disparities/<scene>/frame_XXXX.png"
        )
        root = _root_dir(root, "Sintel", expected)
        left_dir = _sub_dir(root, f"training/{pass_}_left", "Sintel", expected)
        right_dir = _sub_dir(root, f"training/{pass_}_right", "Sintel", expected)
        disp_dir = _sub_dir(root, "training/disparities", "Sintel", expected)
        samples = _pairs(
            left_dir,
            "*/frame_*.png",
            lambda p: right_dir / p.relative_to(left_dir),
            lambda p: disp_dir / p.relative_to(left_dir),
            "Sintel",
        )
        super().__init__(
            _nonempty(samples, "Sintel", left_dir, expected), read_sintel_disparity, name=f"Sintel[{pass_}]"
        )
        self.root, self.pass_ = root, pass_


def _by_stem(folder: Path, suffixes: tuple[str, ...], dataset: str) -> dict[str, Path]:
    found: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.is_file() and path.suffix.lower() in suffixes:
            if path.stem in found:
                raise ValueError(f"{dataset}: {found[path.stem]} and {path} share the stem {path.stem!r}")
            found[path.stem] = path
    return found


class StereoFolder(StereoDataset):
    """Any folder of rectified pairs: ``left/``, ``right/`` and ``disp/`` whose files share stems.

    Images in any format Pillow reads; disparities as ``.pfm`` or KITTI-style 16-bit ``.png``. With
    ``with_disp=False`` no ``disp/`` is needed and every disparity is 0 (invalid), e.g. for inference.
    """

    def __init__(self, root: PathLike, with_disp: bool = True) -> None:
        expected = "left/<name>.png, right/<name>.png" + (" and disp/<name>.pfm or .png" if with_disp else "")
        root = _root_dir(root, "StereoFolder", expected)
        lefts = _by_stem(_sub_dir(root, "left", "StereoFolder", expected), _IMAGE_SUFFIXES, "StereoFolder")
        rights = _by_stem(_sub_dir(root, "right", "StereoFolder", expected), _IMAGE_SUFFIXES, "StereoFolder")
        disps = (
            _by_stem(_sub_dir(root, "disp", "StereoFolder", expected), _DISP_SUFFIXES, "StereoFolder")
            if with_disp
            else {}
        )
        samples: list[Sample] = []
        for stem, left in lefts.items():
            if stem not in rights:
                raise FileNotFoundError(f"StereoFolder: {left} has no right image {root / 'right' / stem}.*")
            if with_disp and stem not in disps:
                raise FileNotFoundError(f"StereoFolder: {left} has no disparity {root / 'disp' / stem}.pfm or .png")
            samples.append((left, rights[stem], disps.get(stem)))
        super().__init__(_nonempty(samples, "StereoFolder", root / "left", expected), read_disparity)
        self.root = root


class SceneFlowSample(StereoDataset):
    """The single real Scene Flow pair in ``shared/data/sceneflow-sample`` (``left.png``, ``right.png``, ``disp.pfm``).

    ``path`` defaults to :func:`default_sample_path`. For tests and benchmarks; never train on it.
    """

    FILES = ("left.png", "right.png", "disp.pfm")

    def __init__(self, path: PathLike | None = None) -> None:
        folder = Path(path).expanduser() if path is not None else default_sample_path()
        if not folder.is_dir():
            hint = (
                "; the pair is not shipped with the package: run from the clone beside ../shared, or point "
                "EASNET_SAMPLE_DIR or sceneflow-sample:<folder> at a folder holding it, or use the synthetic "
                "validation set (--data synthetic)"
            )
            if path is not None:
                where, hint = f"no folder {folder}", ""
            elif os.environ.get("EASNET_SAMPLE_DIR"):
                where = f"no folder {folder} (EASNET_SAMPLE_DIR)"
            else:
                where = "no folder " + " nor ".join(str(c) for c in sample_candidates())
            raise FileNotFoundError(f"SceneFlowSample: {where} (expected it to hold {', '.join(self.FILES)}){hint}")
        left, right, disp = (_require(folder / f, "SceneFlowSample", "file") for f in self.FILES)
        super().__init__([(left, right, disp)], read_disparity)
        self.root = folder


class Interleaved(Dataset):
    """Several datasets taken in turn: index ``i`` is item ``i // n`` of dataset ``i % n``."""

    def __init__(self, datasets: list[Dataset]) -> None:
        if not datasets:
            raise ValueError("Interleaved needs at least one dataset")
        self.datasets = datasets

    def __len__(self) -> int:
        return len(self.datasets) * min(len(d) for d in self.datasets)  # type: ignore[arg-type]

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        n = len(self.datasets)
        return self.datasets[index % n][index // n]
