"""BN-recalibration noise: the EPE spread of one sub-network recalibrated on different synthetic batches (not a test).

    python bench/eval_bn_noise.py --counts 2,8 --seeds 5 --json bench/results/bn_noise.json

Five sub-networks (L, M, S and two sampled archs), each recalibrated with 5 seeds at each batch count (2: the
accuracy dataset's ``--recalibrate``; 8: the deployment default), scored on the real Scene Flow pair at 270x480
and on the fixed synthetic validation set (8 scenes). This spread is the ceiling on what an accuracy predictor
fitted on such measurements can resolve. Deterministic per seed: single measurements, not timings.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
from pathlib import Path

import numpy as np

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.deploy import calibration_batches
from easnet_search.evaluate import VALIDATION_SETS, evaluate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--supernet", default=None, help="default: the shipped one")
    parser.add_argument("--counts", default="2,8")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--synthetic-pairs", type=int, default=8)
    parser.add_argument("--val-set", default="synthetic", choices=sorted(VALIDATION_SETS))
    parser.add_argument("--no-real", action="store_true", help="skip the real pair (synthetic set only)")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    net = EASNet.load(args.supernet) if args.supernet else EASNet.from_pretrained()
    archs = {name: Arch.preset(name) for name in ("L", "M", "S")}
    archs.update({f"sampled{i}": Arch.sample(np.random.default_rng(100 + i)) for i in range(2)})
    real = SceneFlowSample()
    synthetic = VALIDATION_SETS[args.val_set](args.synthetic_pairs)
    rows = []
    for name, arch in archs.items():
        for count in (int(c) for c in args.counts.split(",")):
            real_epe, synth_epe = [], []
            for seed in range(args.seeds):
                sub = net.extract(arch, calibration_batches(count, seed=1000 + seed)).eval()
                if not args.no_real:
                    real_epe.append(evaluate(sub, real, resolution=(270, 480)).metrics["epe"])
                synth_epe.append(evaluate(sub, (synthetic[i] for i in range(len(synthetic)))).metrics["epe"])
            row = {"arch": name, "summary": arch.summary(), "batches": count, "real": real_epe, "synthetic": synth_epe}
            for key in ("real", "synthetic"):
                v = row[key]
                if not v:  # --no-real
                    row[f"{key}_mean"] = row[f"{key}_std"] = row[f"{key}_range"] = float("nan")
                    continue
                row[f"{key}_mean"], row[f"{key}_std"] = statistics.fmean(v), statistics.stdev(v)
                row[f"{key}_range"] = max(v) - min(v)
            rows.append(row)
            print(
                f"{name:9s} {count} batches: real {row['real_mean']:.2f} +/- {row['real_std']:.3f} "
                f"(range {row['real_range']:.2f}), synthetic {row['synthetic_mean']:.2f} +/- {row['synthetic_std']:.3f} "
                f"(range {row['synthetic_range']:.2f})",
                flush=True,
            )
    if args.json:
        report = {"date": dt.date.today().isoformat(), "args": vars(args), "rows": rows}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
