"""EPE on the real Scene Flow sample pair of L/M/S in fp32 and bf16, with either way of sampling the deformable
convolution (not a test): does the gather path, which gathers in bf16 under autocast, cost accuracy?

    python bench/eval_dcn_paths.py --resolution 270x480 --json bench/results/dcn_paths_epe.json

Each sub-network is prepared as `easnet eval` does (BN recalibrated on 8 synthetic batches), fused and
channels_last; bf16 runs under CPU autocast. Scored at the ground truth's 540x960.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

import torch

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate
from easnet_search.export import parse_resolution
from easnet_search.ops import deform_conv

PATHS = {"gather": deform_conv._columns_gather, "grid_sample": deform_conv._columns_grid_sample}


def main() -> None:
    """Print (and optionally write) the EPE table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="270x480")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    resolution = parse_resolution(args.resolution)
    pair = SceneFlowSample()
    net = EASNet.from_pretrained()
    rows: dict[str, dict[str, float]] = {}
    for name in "LMS":
        sub = net.extract(Arch.preset(name)).eval().fuse().to(memory_format=torch.channels_last)
        for path, fn in PATHS.items():
            deform_conv._columns_gather = fn
            for dtype in ("fp32", "bf16"):
                with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == "bf16"):
                    epe = evaluate(sub, [pair[0]], resolution).metrics["epe"]
                rows[f"{name} {dtype} {path}"] = epe
                print(f"{name} {dtype:4s} {path:11s} EPE {epe:.4f} px", flush=True)
        deform_conv._columns_gather = PATHS["gather"]
    if args.json:
        report = {
            "command": f"python bench/eval_dcn_paths.py --resolution {args.resolution}",
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "epe_px": rows,
        }
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
