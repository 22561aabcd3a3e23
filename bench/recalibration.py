"""BN recalibration in the default layout against channels-last (what ``EASNet.extract`` runs), side by side.

For each preset: the deployment recipe's batches (``deploy.recalibration_batches``), one extracted sub-network per
layout, recalibrated in alternating rounds (``harness.alternate``); the median seconds, their ratio, the largest
difference between the two layouts' BN statistics (relative to the largest statistic) and, with ``--real-pair``,
both sub-networks' dense EPE on the real pair at each ``--resolutions``.

    python bench/recalibration.py --presets S,L --rounds 3 --real-pair --json bench/results/recalibration/layouts.json
"""

from __future__ import annotations

import argparse
from typing import Any

import harness
import torch

RESULTS = harness.RESULTS / "recalibration" / "layouts.json"
LAYOUTS = {"default": False, "channels_last": True}


def _largest_difference(a: torch.nn.Module, b: torch.nn.Module) -> float:
    """The largest difference of the two modules' BN running statistics, over the largest of them."""
    worst = 0.0
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        if "running_" in name:
            worst = max(worst, (x - y).abs().max().item() / max(x.abs().max().item(), 1e-12))
    return worst


def main(argv: list[str] | None = None) -> int:
    """Time both layouts per preset and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    harness.add_presets(parser, "S,L")
    harness.add_rounds(parser, rounds=3, warmup=1)
    parser.add_argument("--batches", type=int, default=8, help="recalibration batches (EASNET_RECALIBRATE)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (EASNET_BUILD_THREADS)")
    parser.add_argument("--real-pair", action="store_true", help="also score both layouts on the real pair")
    harness.add_resolutions(parser, "270x480,540x960")
    harness.add_sample_dir(parser)
    harness.add_json(parser, str(RESULTS))
    args = parser.parse_args(argv)

    from easnet_search import Arch, EASNet, deploy
    from easnet_search.evaluate import evaluate
    from easnet_search.modules.bn_recalibration import recalibrate_bn

    torch.set_num_threads(args.threads)
    net = EASNet.from_pretrained()
    batches = list(deploy.recalibration_batches(args.batches))
    pair = harness.real_pair(args.sample_dir) if args.real_pair else None
    figures: dict[str, Any] = {}
    for preset in args.presets:
        subs = {name: net.extract(Arch.preset(preset), recalibrate=None) for name in LAYOUTS}
        variants = {
            name: (lambda s=subs[name], cl=cl: recalibrate_bn(s, batches, s.trace, channels_last=cl))
            for name, cl in LAYOUTS.items()
        }
        seconds = harness.medians(harness.alternate(variants, args.rounds, args.warmup))
        row: dict[str, Any] = {
            "seconds": seconds,
            "ratio": harness.ratios(seconds, "default"),
            "largest_relative_difference": _largest_difference(subs["default"], subs["channels_last"]),
        }
        if pair is not None:
            row["epe"] = {
                name: {f"{h}x{w}": evaluate(sub, pair, (h, w)).metrics["epe"] for h, w in args.resolutions}
                for name, sub in subs.items()
            }
        figures[preset] = row
        print(preset, row, flush=True)
    harness.write_report(args.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
