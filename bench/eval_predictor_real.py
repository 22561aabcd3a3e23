"""How the accuracy predictor ranks sub-networks the protocol choice and the fit never saw, on the real pair
(deterministic computations, not timings).

    python bench/eval_predictor_real.py --json bench/results/predictor_real.json

The held-out split of the shipped dataset (``fit``'s own: 20 %, seed 0), minus every sub-network of the protocol
study (``bench/results/protocol_study.json``): for each, its EPE on the real pair's part ``b`` (never a row
target) at each run resolution, against

- the shipped predictor asked at that resolution;
- ``--old``: a predictor fitted on the synthetic protocol (default: the one shipped before this protocol);
- the stricter check: a predictor fitted (same split, same candidates) on the pair's *left half* only, judged on
  its right half, content the rows never saw;
- the FLOPs baseline (fewer FLOPs at that resolution, higher EPE).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.stats import kendalltau

from easnet_search.arch import Arch
from easnet_search.io import atomic_write_bytes
from easnet_search.search.encoding import arch_flops
from easnet_search.search.predictor import DEFAULT_DATA, AccuracyPredictor, fit, read_accuracy_csv
from easnet_search.search.predictor.fitting import TEST_FRACTION, _split


def _tau(a: np.ndarray, b: np.ndarray) -> float:
    return float(kendalltau(a, b).statistic)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=str(DEFAULT_DATA))
    parser.add_argument("--predictor", default=None, help="default: the shipped one")
    parser.add_argument("--old", default="bench/results/accuracy_predictor_synthetic.json")
    parser.add_argument("--study", default="bench/results/protocol_study.json")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()

    data = read_accuracy_csv(args.data)
    predictor = AccuracyPredictor.open(args.predictor)
    _, test = _split(len(data.archs), 0, TEST_FRACTION)
    study = {Arch.from_json(r["arch"]).canonical() for r in json.loads(Path(args.study).read_text())["rows"].values()}
    rows = [i for i in test if data.archs[i] not in study]
    archs = [data.archs[i] for i in rows]
    strict, _ = fit(args.data, target="real-pair-left")
    old = AccuracyPredictor.load(args.old) if Path(args.old).is_file() else None
    out: dict = {"n": len(rows), "held_out": len(test), "resolutions": {}}
    print(f"{len(rows)} held-out sub-networks outside the protocol study ({len(test)} held out)")
    print(
        "| run at | shipped predictor vs part b | synthetic-protocol predictor vs part b | "
        "fitted on the left half, vs the right half | FLOPs vs part b |"
    )
    print("|---|---|---|---|---|")
    for res in predictor.resolutions:
        # an extra run resolution was measured on the first rows only: those of them held out
        at = [i for i in rows if f"real{res[0]}_b" in data.terms[i]]
        archs = [data.archs[i] for i in at]
        b = np.array([data.terms[i][f"real{res[0]}_b"] for i in at])
        right = np.array([data.terms[i][f"real{res[0]}_right"] for i in at])
        fig = {
            "shipped_vs_b": _tau(predictor.at(res).predict(archs), b),
            "synthetic_vs_b": _tau(old.at(res).predict(archs), b) if old is not None else None,
            "left_fit_vs_right": _tau(strict.at(res).predict(archs), right),
            "flops_vs_b": _tau(-np.array([arch_flops(a, res) for a in archs], dtype=float), b),
        }
        fig["n"] = len(at)
        out["resolutions"][f"{res[0]}x{res[1]}"] = fig
        syn = f"{fig['synthetic_vs_b']:.3f}" if fig["synthetic_vs_b"] is not None else "-"
        print(
            f"| {res[0]}x{res[1]} | {fig['shipped_vs_b']:.3f} | {syn} | {fig['left_fit_vs_right']:.3f} | "
            f"{fig['flops_vs_b']:.3f} |"
        )
    if args.json:
        atomic_write_bytes(args.json, (json.dumps(out, indent=2) + "\n").encode())


if __name__ == "__main__":
    main()
