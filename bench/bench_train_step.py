"""Training throughput (not a test): steps/s of the full supernet, fp32 vs bf16 autocast, NCHW vs channels_last.

    python bench/bench_train_step.py --crop 144x288 --batch-size 4 --runs 5

One step = forward of the largest sub-network, multi-scale loss, backward and an Adam update, on random
normalised inputs; median of ``--runs`` steps after ``--warmup``, every mode measured in the same process.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from easnet_search import Arch, EASNet
from easnet_search.export import parse_resolution
from easnet_search.train.loss import multiscale_loss

MODES = {
    "fp32_nchw": (False, False),
    "fp32_channels_last": (False, True),
    "bf16_channels_last": (True, True),
}


def step_seconds(bf16: bool, channels_last: bool, crop: tuple[int, int], batch: int, runs: int, warmup: int) -> float:
    """Median seconds per training step in one mode."""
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
    times = []
    for i in range(warmup + runs):
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            outputs = net(left, right, Arch.largest())
        loss = multiscale_loss(outputs, gt)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= warmup:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crop", default="144x288")
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--modes", default=",".join(MODES))
    args = parser.parse_args()
    crop = parse_resolution(args.crop)
    out = {}
    for mode in args.modes.split(","):
        s = step_seconds(*MODES[mode], crop, args.batch_size, args.runs, args.warmup)
        out[mode] = {"seconds_per_step": s, "steps_per_s": 1 / s}
        print(f"{mode:20s} {s:.2f} s/step  {1 / s:.3f} steps/s", flush=True)
    print(json.dumps({"crop": list(crop), "batch_size": args.batch_size, "threads": torch.get_num_threads(), **out}))


if __name__ == "__main__":
    main()
