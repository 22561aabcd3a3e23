"""Helpers that write tiny fake stereo files and dataset trees (the tests call them with tmp_path)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from PIL import Image

from easnet_search.data.readers import write_pfm

H, W = 8, 12
REPO = Path(__file__).resolve().parents[2]
SAMPLE_DIR = REPO.parent / "shared" / "data" / "sceneflow-sample"


def rgb_image(seed: int) -> np.ndarray:
    """A reproducible uint8 [H, W, 3] image."""
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


def disparity(seed: int) -> np.ndarray:
    """A reproducible positive disparity [H, W], multiples of 1/256 so KITTI's encoding is exact."""
    return np.random.default_rng(seed).integers(1, 64 * 256, (H, W)).astype(np.float32) / 256.0


def save_rgb(path: Path, seed: int) -> np.ndarray:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = rgb_image(seed)
    Image.fromarray(img).save(path)
    return img


def save_kitti(path: Path, disp: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.round(disp * 256.0).astype(np.uint16)).save(path)


def encode_sintel(disp: np.ndarray) -> np.ndarray:
    """Sintel's RGB encoding of ``disp`` (exact for multiples of 2**-14 below 1024)."""
    r = np.floor(disp / 4.0)
    rest = disp - r * 4.0
    g = np.floor(rest * 2.0**6)
    b = np.round((rest - g / 2.0**6) * 2.0**14)
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


def save_sintel(path: Path, disp: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(encode_sintel(disp)).save(path)


def save_pfm(path: Path, disp: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_pfm(path, disp)


PairWriter = Callable[[Path, Path, Path, int], None]


def sceneflow_pair(left: Path, right: Path, disp: Path, seed: int) -> None:
    save_rgb(left, seed)
    save_rgb(right, seed + 1000)
    save_pfm(disp, disparity(seed))


def make_sceneflow(root: Path, nested: bool = True) -> Path:
    """Two pairs per part: FlyingThings3D TRAIN and TEST, one Monkaa scene, one Driving sequence."""
    parts = {
        "flyingthings3d": ["TRAIN/A/0000", "TEST/A/0000"],
        "monkaa": ["a_rain_of_stones_x2"],
        "driving": ["15mm_focallength/scene_forwards/fast"],
    }
    seed = 0
    for subset, seqs in parts.items():
        base = root / subset if nested else root
        for seq in seqs:
            for frame in ("0006", "0007"):
                sceneflow_pair(
                    base / "frames_finalpass" / seq / "left" / f"{frame}.png",
                    base / "frames_finalpass" / seq / "right" / f"{frame}.png",
                    base / "disparity" / seq / "left" / f"{frame}.pfm",
                    seed,
                )
                seed += 1
    return root


def make_kitti(root: Path, left: str, right: str, disp: str, split: str = "training") -> Path:
    for i in range(2):
        name = f"{i:06d}_10.png"
        save_rgb(root / split / left / name, i)
        save_rgb(root / split / right / name, i + 100)
        if split == "training":
            d = disparity(i)
            d[0, :3] = 0.0  # KITTI's invalid pixels
            save_kitti(root / split / disp / name, d)
        # The _11 frames of the flow benchmark sit beside and must be ignored.
        save_rgb(root / split / left / f"{i:06d}_11.png", i + 200)
    return root


def make_sintel(root: Path) -> Path:
    for i, (scene, frame) in enumerate([("alley_1", "frame_0001"), ("bamboo_1", "frame_0001")]):
        for p in ("clean", "final"):
            save_rgb(root / "training" / f"{p}_left" / scene / f"{frame}.png", i)
            save_rgb(root / "training" / f"{p}_right" / scene / f"{frame}.png", i + 100)
        save_sintel(root / "training" / "disparities" / scene / f"{frame}.png", disparity(i))
    return root


def make_folder(root: Path) -> Path:
    save_rgb(root / "left" / "a.png", 0)
    save_rgb(root / "right" / "a.png", 1)
    save_pfm(root / "disp" / "a.pfm", disparity(0))
    save_rgb(root / "left" / "b.jpg", 2)
    save_rgb(root / "right" / "b.png", 3)
    save_kitti(root / "disp" / "b.png", disparity(1))
    return root
