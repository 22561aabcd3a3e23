"""Training throughput: steps/s of the full supernet, fp32 vs bf16 autocast, NCHW vs channels_last.

    python bench/train_step.py --crop 144x288 --batch-size 4 --rounds 5 --json bench/results/train_step/modes.json

One step = forward of the largest sub-network, multi-scale loss, backward and an Adam update, on random
normalised inputs. Each mode has its own network and optimizer, prepared first; after ``--warmup`` untimed steps
of each, ``--rounds`` rounds time one step of every mode in turn (``harness.alternate``); medians.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import harness
import torch

from easnet_search import Arch, EASNet
from easnet_search.stereo import parse_resolution
from easnet_search.train.loss import multiscale_loss

#: name -> (bf16 autocast, channels_last)
MODES = {
    "fp32_nchw": (False, False),
    "fp32_channels_last": (False, True),
    "bf16_channels_last": (True, True),
}


def train_step(bf16: bool, channels_last: bool, crop: tuple[int, int], batch: int) -> Callable[[], object]:
    """One training step of a freshly initialised supernet (seed 0) in one mode, ready to call repeatedly."""
    g = torch.Generator().manual_seed(0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        net = EASNet().train()
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    net = net.to(memory_format=fmt)
    opt = torch.optim.Adam(net.parameters(), 1e-4)
    h, w = crop
    left = torch.randn(batch, 3, h, w, generator=g).contiguous(memory_format=fmt)
    right = torch.randn(batch, 3, h, w, generator=g).contiguous(memory_format=fmt)
    gt = torch.rand(batch, h, w, generator=g) * 90 + 1
    arch = Arch.largest()

    def step() -> object:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            outputs = net(left, right, arch)
        loss = multiscale_loss(outputs, gt)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return loss

    return step


def main() -> None:
    """Time the modes and print (and optionally write) seconds per step."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crop", type=parse_resolution, default=(144, 288))
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--modes", default=",".join(MODES), help="comma-separated, of " + ", ".join(MODES))
    harness.add_rounds(parser, 5, 2)
    harness.add_json(parser)
    args = parser.parse_args()
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    unknown = set(modes) - set(MODES)
    if unknown:
        parser.error(f"unknown --modes {sorted(unknown)}")
    steps = {m: train_step(*MODES[m], args.crop, args.batch_size) for m in modes}
    med = harness.medians(harness.alternate(steps, args.rounds, args.warmup))
    out = {m: {"seconds_per_step": s, "steps_per_s": 1 / s} for m, s in med.items()}
    for m, s in med.items():
        print(f"{m:20s} {s:.2f} s/step  {1 / s:.3f} steps/s", flush=True)
    if args.json:
        harness.write_report(args.json, {"crop": list(args.crop), "batch_size": args.batch_size, "modes": out})


if __name__ == "__main__":
    main()
