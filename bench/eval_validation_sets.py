"""Which fixed validation set ranks the refinement depth as the real pair does (not a test).

    python bench/eval_validation_sets.py [--supernet PATH]

EASNet-L and -M at r = 1 and r = 2, each prepared as an accuracy-dataset row is (BN recalibrated on 2 synthetic
batches), scored on the first 4 scenes of the plain synthetic validation set and of its Scene Flow-like twin
(``synthetic-detail``) at 288x576, and on the real Scene Flow pair at 270x480. The accuracy predictor can only
learn what its validation set rewards. Deterministic: single measurements.
"""

from __future__ import annotations

import argparse

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import VALIDATION_SETS, evaluate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--supernet", default=None)
    parser.add_argument("--pairs", type=int, default=4)
    args = parser.parse_args()
    net = EASNet.load(args.supernet) if args.supernet else EASNet.from_pretrained()
    sets = {name: make(args.pairs) for name, make in VALIDATION_SETS.items()}
    pair = [SceneFlowSample()[0]]
    print("| preset | r | " + " | ".join(f"{n} EPE" for n in sets) + " | real 270x480 EPE |")
    print("|---|---|" + "---|" * (len(sets) + 1))
    for name in ("L", "M"):
        for r in (1, 2):
            sub = net.extract(Arch.preset(name).with_refinement(r), 2).eval()
            cells = [evaluate(sub, [s[i] for i in range(args.pairs)]).metrics["epe"] for s in sets.values()]
            cells.append(evaluate(sub, pair, (270, 480)).metrics["epe"])
            print(f"| {name} | {r} | " + " | ".join(f"{c:.3f}" for c in cells) + " |", flush=True)


if __name__ == "__main__":
    main()
