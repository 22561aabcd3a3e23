"""EASNet-L/M/S on the real Scene Flow sample pair at several input resolutions (not a test).

    python bench/eval_sample_resolutions.py --large runs/shipped/2-large/supernet.safetensors \
        --final easnet_search/assets/supernet.safetensors --json bench/results/sample_resolutions.json

Each sub-network is BN-recalibrated on 8 synthetic batches, run at each resolution and scored at the ground
truth's 540x960 with its disparities rescaled. One pair: single measurements of a deterministic computation.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate
from easnet_search.export import parse_resolution


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--large", required=True, help="supernet after the large stage (no shrinking)")
    parser.add_argument("--final", required=True, help="supernet after all stages")
    parser.add_argument("--resolutions", default="270x480,360x640,540x960")
    parser.add_argument("--archs", default="L,M,S")
    parser.add_argument("--recalibrate", type=int, default=8)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    resolutions = [parse_resolution(r) for r in args.resolutions.split(",")]
    rows: dict[str, dict[str, float]] = {}
    for tag, path in (("large", args.large), ("final", args.final)):
        net = EASNet.load(path)
        for name in args.archs.split(","):
            sub = net.extract(Arch.parse(name), args.recalibrate).eval()
            for h, w in resolutions:
                m = evaluate(sub, SceneFlowSample(), resolution=(h, w)).metrics
                rows[f"{tag} {name} {h}x{w}"] = m
                print(f"{tag:5s} {name} {h}x{w}: EPE {m['epe']:.2f}  bad-3 {m['bad3']:.1f} %  D1 {m['d1']:.1f} %")
    if args.json:
        report = {"date": dt.date.today().isoformat(), "args": vars(args), "rows": rows}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
