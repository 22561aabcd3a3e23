"""The progressive-shrinking ablation (not a test): EPE of L/M/S and ten uniform settings, before and after PS.

    python bench/eval_ps_ablation.py --large runs/shipped/stage0_large.safetensors \
        --final easnet_search/assets/supernet.safetensors --json bench/results/ps_ablation.json

(a) the fixed synthetic validation set (``easnet_search.evaluate.synthetic_validation_set``, run at its native
288x576) and (b) the real Scene Flow sample pair, run at ``--sample-resolution`` and scored at 540x960 with the
prediction's disparities rescaled. Every sub-network's BN statistics are recalibrated first (8 synthetic batches).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

from easnet_search import Arch, EASNet
from easnet_search.arch import UNIFORM_SETTINGS
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate, synthetic_validation_set
from easnet_search.export import parse_resolution


def archs() -> dict[str, Arch]:
    """The presets and the ten uniform settings, by display name."""
    out = {f"EASNet-{p}": Arch.preset(p) for p in "LMS"}
    out.update({f"K{k} W{w} D{d} S{s}": Arch.uniform(k, w, d, s) for k, w, d, s in UNIFORM_SETTINGS})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--large", required=True, help="supernet after the large stage (no shrinking)")
    parser.add_argument("--final", required=True, help="supernet after all stages")
    parser.add_argument("--synthetic-pairs", type=int, default=8)
    parser.add_argument("--sample-resolution", default="270x480")
    parser.add_argument("--recalibrate", type=int, default=8)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    res = parse_resolution(args.sample_resolution)
    sample = SceneFlowSample()
    synthetic = synthetic_validation_set(args.synthetic_pairs)
    rows: dict[str, dict[str, float]] = {}
    for tag, path in (("large", args.large), ("final", args.final)):
        net = EASNet.load(path)
        for name, arch in archs().items():
            sub = net.extract(arch, args.recalibrate).eval()
            syn = evaluate(sub, synthetic).metrics
            real = evaluate(sub, sample, resolution=res).metrics
            row = rows.setdefault(name, {})
            row[f"{tag}_synthetic_epe"] = syn["epe"]
            row[f"{tag}_sample_epe"] = real["epe"]
            row[f"{tag}_sample_bad3"] = real["bad3"]
            print(
                f"{tag:5s} {name:16s} synthetic EPE {syn['epe']:.3f}  sample EPE {real['epe']:.3f} "
                f"bad-3 {real['bad3']:.1f} %",
                flush=True,
            )
    print(
        "\n| sub-network | synthetic EPE, large only | synthetic EPE, after PS | sample EPE, large only | "
        "sample EPE, after PS | sample bad-3, after PS |"
    )
    print("|---|---|---|---|---|---|")
    for name, r in rows.items():
        print(
            f"| {name} | {r['large_synthetic_epe']:.2f} | {r['final_synthetic_epe']:.2f} | "
            f"{r['large_sample_epe']:.2f} | {r['final_sample_epe']:.2f} | {r['final_sample_bad3']:.1f} % |"
        )
    if args.json:
        report = {"date": dt.date.today().isoformat(), "args": vars(args), "rows": rows}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
