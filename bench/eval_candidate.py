"""A candidate supernet's EASNet-L/M/S on the real Scene Flow pair at three resolutions (not a test).

    python bench/eval_candidate.py runs/shipped/6-sandwich/supernet.safetensors --thin 0.3 --plain 0.1 \
        --json bench/results/candidate.json

Each sub-network is recalibrated on 8 deployment batches rendered in the candidate's training world (``--thin``
and ``--plain``: its shares of thin structures and textureless layers; default: the shipped supernet's), run at each
resolution and scored at the ground truth's 540x960. Deterministic: single measurements, not timings.
"""

from __future__ import annotations

import argparse
import json

import easnet_search.deploy as deploy
from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate
from easnet_search.export import parse_resolution
from easnet_search.io import atomic_write_bytes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("supernet")
    parser.add_argument("--thin", type=float, default=deploy.CALIBRATION_THIN)
    parser.add_argument("--plain", type=float, default=deploy.CALIBRATION_PLAIN)
    parser.add_argument("--archs", default="L,M,S")
    parser.add_argument("--resolutions", default="270x480,360x640,540x960")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    # the deployment batches read these when rendered (once per process)
    deploy.CALIBRATION_THIN, deploy.CALIBRATION_PLAIN = args.thin, args.plain
    net = EASNet.load(args.supernet)
    rows = {}
    for name in args.archs.split(","):
        sub = net.extract(Arch.parse(name), 8).eval()
        for h, w in (parse_resolution(r) for r in args.resolutions.split(",")):
            m = evaluate(sub, SceneFlowSample(), resolution=(h, w)).metrics
            rows[f"{name} {h}x{w}"] = m
            print(f"{name} {h}x{w}: EPE {m['epe']:.2f} px, bad-3 {m['bad3']:.1f} %", flush=True)
    if args.json:
        atomic_write_bytes(args.json, json.dumps({"args": vars(args), "rows": rows}, indent=2).encode())


if __name__ == "__main__":
    main()
