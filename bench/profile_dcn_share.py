"""Share of the deformable convolutions in one extracted sub-network's inference time (not a test).

    python bench/profile_dcn_share.py --arch S --resolution 270x480 --runs 7

Times every ``ModulatedDeformConv2d`` call with forward hooks during whole-network runs (fused, channels_last,
bf16 autocast unless --fp32) and prints the median of the per-run share and the whole-network median.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from easnet_search import Arch, EASNet
from easnet_search.export import parse_resolution
from easnet_search.ops.deform_conv import ModulatedDeformConv2d


def main() -> None:
    """Print the median whole-network time and the deformable convolutions' share of it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="S")
    parser.add_argument("--resolution", default="270x480")
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--fp32", action="store_true")
    args = parser.parse_args()
    sub = (
        EASNet.from_pretrained()
        .extract(Arch.parse(args.arch), calibration=None)
        .fuse()
        .to(memory_format=torch.channels_last)
    )
    x = torch.rand(1, 3, *parse_resolution(args.resolution)).contiguous(memory_format=torch.channels_last)
    spent = [0.0]
    started: dict[int, float] = {}
    for m in sub.modules():
        if isinstance(m, ModulatedDeformConv2d):
            m.register_forward_pre_hook(lambda mod, _in: started.__setitem__(id(mod), time.perf_counter()))
            m.register_forward_hook(
                lambda mod, _in, _out: spent.__setitem__(0, spent[0] + time.perf_counter() - started[id(mod)])
            )
    totals, shares = [], []
    for i in range(args.runs + 1):
        spent[0] = 0.0
        t0 = time.perf_counter()
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=not args.fp32):
            sub(x, x)
        total = time.perf_counter() - t0
        if i:  # the first run warms up
            totals.append(total)
            shares.append(spent[0] / total)
    print(
        f"{args.arch} {args.resolution} {'fp32' if args.fp32 else 'bf16'}: {1e3 * statistics.median(totals):.1f} ms, "
        f"deformable convolutions {100 * statistics.median(shares):.1f} % (median of {args.runs} runs)"
    )


if __name__ == "__main__":
    main()
