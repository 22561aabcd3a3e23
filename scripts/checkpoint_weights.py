"""Write the supernet weights held in a training checkpoint as a supernet file (e.g. to evaluate a run midway).

    python scripts/checkpoint_weights.py runs/distill/plain/checkpoint.pt runs/distill/plain/step50.safetensors
"""

from __future__ import annotations

import sys

from easnet_search import EASNet
from easnet_search.train.checkpoint import load_checkpoint


def main(src: str, dst: str) -> None:
    ckpt = load_checkpoint(src)
    net = EASNet()
    net.load_state_dict(ckpt["model"])
    net.save(dst)
    print(f"{src}: stage {ckpt['stage_index']} step {ckpt['step']} -> {dst}")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: checkpoint_weights.py CHECKPOINT OUT.safetensors")
    main(sys.argv[1], sys.argv[2])
