"""Sampled sub-networks of a supernet on the real Scene Flow pair at 270x480 (not a test).

    python bench/eval_population.py easnet_search/assets/supernet.safetensors --json bench/results/zoom/pop_shipped.json
    python bench/eval_population.py runs/shipped/9-sandwich/supernet.safetensors --thin 0.3 --plain 0.1 \\
        --json bench/results/zoom/pop_9.json

Compares two supernets beyond the three presets: the same ``--n`` sub-networks (``Arch.sample`` with seeds 500,
501, ...), each recalibrated on 8 deployment batches rendered in the supernet's training world (``--thin``,
``--plain``), run at 270x480 and scored at 540x960. Deterministic: single measurements, not timings.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

import easnet_search.deploy as deploy
from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate
from easnet_search.io import atomic_write_bytes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("supernet")
    parser.add_argument("--thin", type=float, default=deploy.CALIBRATION_THIN)
    parser.add_argument("--plain", type=float, default=deploy.CALIBRATION_PLAIN)
    parser.add_argument("--n", type=int, default=16)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    deploy.CALIBRATION_THIN, deploy.CALIBRATION_PLAIN = args.thin, args.plain
    net = EASNet.load(args.supernet)
    rows = {}
    for i in range(args.n):
        arch = Arch.sample(np.random.default_rng(500 + i))
        m = evaluate(net.extract(arch, 8).eval(), SceneFlowSample(), resolution=(270, 480)).metrics
        rows[f"sampled{i}"] = {"arch": str(arch), **m}
        print(f"sampled{i}: EPE {m['epe']:.3f} px, bad-3 {m['bad3']:.1f} %", flush=True)
    if args.json:
        atomic_write_bytes(args.json, json.dumps({"args": vars(args), "rows": rows}, indent=2).encode())


if __name__ == "__main__":
    main()
