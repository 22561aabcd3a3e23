"""How to split the real pair into a part the rows are scored on and a part that judges them (measurements).

    python bench/study_protocol_splits.py --json bench/results/protocol_splits.json

The protocol study's sub-networks (``bench/study_accuracy_protocol.py``), each extracted with the deployment
recipe and run on the real Scene Flow pair at 270x480 and 540x960, scored at 540x960 on complementary parts of
the image: left / right halves, top / bottom halves, the two colours of a checkerboard of 60x60-pixel tiles, and
the halves without the left border (columns 160-559 / 560-959: the left 160 columns hold the pixels whose match
leaves the right image). For each split, Kendall tau of the sub-networks' EPE on one part against the other: the
ceiling of any predictor fitted on one part and judged on the other.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from pathlib import Path

import numpy as np
import torch
from scipy.stats import kendalltau
from study_accuracy_protocol import study_archs

from easnet_search.io import atomic_write_bytes

SPLITS = (("left", "right"), ("top", "bottom"), ("tiles_a", "tiles_b"), ("noborder_left", "noborder_right"))
_W: dict = {}


def masks(h: int, w: int) -> dict[str, torch.Tensor]:
    """The parts of an ``h`` x ``w`` image."""
    cols = torch.arange(w)[None, :].expand(h, w)
    rows = torch.arange(h)[:, None].expand(h, w)
    tiles = ((rows // 60 + cols // 60) % 2) == 0
    return {
        "left": cols < w // 2,
        "right": cols >= w // 2,
        "top": rows < h // 2,
        "bottom": rows >= h // 2,
        "tiles_a": tiles,
        "tiles_b": ~tiles,
        "full": torch.ones(h, w, dtype=torch.bool),
        "noborder_left": (cols >= 160) & (cols < w // 2 + 80),
        "noborder_right": cols >= w // 2 + 80,
    }


def _init() -> None:
    from easnet_search import EASNet
    from easnet_search.data import SceneFlowSample

    torch.set_num_threads(1)
    _W.update(net=EASNet.from_pretrained().eval(), real=SceneFlowSample()[0])


def _work(item: tuple[str, dict]) -> tuple[str, dict]:
    from easnet_search import Arch
    from easnet_search.evaluate import predict_disparity
    from easnet_search.stereo import normalize_image
    from easnet_search.train.loss import valid_mask

    name, arch_json = item
    sub = _W["net"].extract(Arch.from_json(arch_json), 8).eval().fuse()
    s = _W["real"]
    left, right, gt = normalize_image(s["left"][None]), normalize_image(s["right"][None]), s["disp"][None]
    valid = valid_mask(gt)[0]
    out = {}
    for res in ((270, 480), (540, 960)):
        err = (predict_disparity(sub, left, right, res) - gt).abs()[0]
        for k, m in masks(*gt.shape[-2:]).items():
            out[f"{res[0]}_{k}"] = float(err[m & valid].mean())
    return name, out


def report(rows: dict[str, dict]) -> None:
    """Print each split's agreement between its two parts at each run resolution."""
    names = list(rows)

    def col(k: str) -> np.ndarray:
        return np.array([rows[n][k] for n in names])

    print(f"{len(names)} sub-networks: Kendall tau between the EPEs on the two parts of each split")
    print("| split | run at 270x480 | run at 540x960 |\n|---|---|---|")
    for a, b in SPLITS:
        t = [float(kendalltau(col(f"{r}_{a}"), col(f"{r}_{b}")).statistic) for r in ("270", "540")]
        print(f"| {a} / {b} | {t[0]:.3f} | {t[1]:.3f} |")
    print(
        f"(the whole image run at 270x480 against at 540x960: {kendalltau(col('270_full'), col('540_full')).statistic:.3f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=Path("bench/results/protocol_splits.json"))
    parser.add_argument("--report", action="store_true", help="only print the report of --json")
    args = parser.parse_args()
    if not args.report:
        rows = {}
        with mp.get_context("spawn").Pool(2, initializer=_init) as pool:
            for name, out in pool.imap_unordered(_work, study_archs(28)):
                rows[name] = out
        atomic_write_bytes(args.json, json.dumps(rows, indent=1).encode())
    report(json.loads(args.json.read_text()))


if __name__ == "__main__":
    main()
