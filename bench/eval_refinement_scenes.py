"""Per-scene EPE of sampled sub-networks at r = 0 and r = 2 (not a test): where the refinement stages help.

    python bench/eval_refinement_scenes.py --n 12 --json bench/results/refinement_scenes.json

Each of ``--n`` sub-networks (``Arch.sample`` with seeds 900, 901, ...) at r = 0 and r = 2 is extracted from the
shipped supernet as ``easnet eval`` prepares it (BN recalibrated on the 8 deployment batches), then scored on each
of the first 8 ``synthetic-detail`` scenes alone (the accuracy dataset scores the first 4 together) and on the
real Scene Flow pair at 270x480. Prints one line per sub-network and depth, then r2 - r0 per score.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import detail_validation_set, evaluate
from easnet_search.io import atomic_write_bytes


def main() -> None:
    """Print (and optionally write) per-scene and real-pair EPE at r = 0 and 2."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=12)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    net = EASNet.from_pretrained().eval()
    detail = detail_validation_set(8)
    scenes = [detail[i] for i in range(8)]
    pair = SceneFlowSample()
    rows = []
    for i in range(args.n):
        base = Arch.sample(np.random.default_rng(900 + i))
        for r in (0, 2):
            sub = net.extract(base.with_refinement(r)).eval().fuse()
            with torch.no_grad():
                per = [evaluate(sub, [s]).metrics["epe"] for s in scenes]
                real = evaluate(sub, pair, resolution=(270, 480)).metrics["epe"]
            row = {"i": i, "r": r, "arch": base.with_refinement(r).to_json(), "scenes": per, "real": real}
            rows.append(row)
            print(
                f"{i} r{r}: first 4 {np.mean(per[:4]):.2f}, last 4 {np.mean(per[4:]):.2f}, real {real:.2f};",
                " ".join(f"{x:.1f}" for x in per),
                flush=True,
            )
            if args.json:  # written after every row, so a stopped run keeps what it measured
                atomic_write_bytes(args.json, json.dumps({"args": vars(args), "rows": rows}, indent=1).encode())
    done = sorted({row["i"] for row in rows})
    for name, score in (
        ("first 4 scenes", lambda row: float(np.mean(row["scenes"][:4]))),
        ("last 4 scenes", lambda row: float(np.mean(row["scenes"][4:]))),
        ("real pair", lambda row: row["real"]),
    ):
        by = {(row["i"], row["r"]): score(row) for row in rows}
        d = [by[i, 2] - by[i, 0] for i in done]
        print(f"{name}: r2 - r0 mean {np.mean(d):+.2f} px, r2 better for {sum(v < 0 for v in d)} of {len(d)}")


if __name__ == "__main__":
    main()
