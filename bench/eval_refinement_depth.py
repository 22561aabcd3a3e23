"""EPE of L/M/S with 0, 1 and 2 refinement stages (not a test): what the refinement depth r costs in accuracy.

    python bench/eval_refinement_depth.py --json bench/results/refinement_depth.json

Each preset at each r is prepared as `easnet eval` does (BN recalibrated on 8 synthetic batches) and run in fp32 on
the real Scene Flow sample pair at 270x480 and 540x960 (scored at the ground truth's 540x960) and on the first
``--synthetic-pairs`` scenes of the fixed synthetic validation set at their native 288x576.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

import torch

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import detail_validation_set, evaluate, synthetic_validation_set

RESOLUTIONS = ((270, 480), (540, 960))


def main() -> None:
    """Print (and optionally write) EPE and bad-3 per preset, r and data."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="LMS")
    parser.add_argument("--synthetic-pairs", type=int, default=8)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    pair = [SceneFlowSample()[0]]
    synthetic = synthetic_validation_set(args.synthetic_pairs)
    detail = detail_validation_set(args.synthetic_pairs)
    net = EASNet.from_pretrained()
    rows: dict[str, dict[str, float]] = {}
    print(
        "| preset | r | real 270x480 EPE / bad-3 | real 540x960 EPE / bad-3 | synthetic 288x576 EPE / bad-3 "
        "| synthetic-detail EPE / bad-3 |"
    )
    print("|---|---|---|---|---|---|")
    for name in args.presets:
        for r in (0, 1, 2):
            arch = Arch.preset(name).with_refinement(r)
            sub = net.extract(arch).eval().fuse()
            row: dict[str, float] = {}
            with torch.no_grad():
                for h, w in RESOLUTIONS:
                    m = evaluate(sub, pair, (h, w)).metrics
                    row[f"real_{h}x{w}_epe"], row[f"real_{h}x{w}_bad3"] = m["epe"], m["bad3"]
                m = evaluate(sub, synthetic).metrics
                row["synthetic_epe"], row["synthetic_bad3"] = m["epe"], m["bad3"]
                m = evaluate(sub, detail).metrics
                row["detail_epe"], row["detail_bad3"] = m["epe"], m["bad3"]
            rows[f"{name} r{r}"] = row
            cells = [f"{row[f'real_{h}x{w}_epe']:.2f} / {row[f'real_{h}x{w}_bad3']:.1f} %" for h, w in RESOLUTIONS] + [
                f"{row['synthetic_epe']:.2f} / {row['synthetic_bad3']:.1f} %",
                f"{row['detail_epe']:.2f} / {row['detail_bad3']:.1f} %",
            ]
            print(f"| {name} | {r} | " + " | ".join(cells) + " |", flush=True)
    if args.json:
        report = {
            "command": f"python bench/eval_refinement_depth.py --presets {args.presets} "
            f"--synthetic-pairs {args.synthetic_pairs}",
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "rows": rows,
        }
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
