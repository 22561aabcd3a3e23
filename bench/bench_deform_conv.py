"""Deformable convolution: the eager gather path against the grid_sample (export) path, side by side (not a test).

    python bench/bench_deform_conv.py --resolution 270x480 --rounds 7 --json bench/results/deform_conv.json

In one process, alternating the two paths round by round (so the VM's speed drift biases neither), it times
(a) one 64-channel DCN call as EASNet's aggregation makes it at 1/3 of the padded input, inference in fp32 and bf16
autocast; (b) the whole extracted, fused, channels_last EASNet-S and -L in bf16 autocast and fp32. Medians.
(Training always takes grid_sample: the gather's backward is slower on CPU.)
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch

from easnet_search import Arch, EASNet
from easnet_search.export import parse_resolution
from easnet_search.latency.profile import device_model
from easnet_search.ops import deform_conv
from easnet_search.ops.deform_conv import ModulatedDeformConv2d
from easnet_search.stereo import padded_size

PATHS = {"gather": deform_conv._columns_gather, "grid_sample": deform_conv._columns_grid_sample}
_EAGER = deform_conv._columns_gather


def timed(fn: Callable[[], object]) -> float:
    """Seconds of one call."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def cases(resolution: tuple[int, int]) -> dict[str, Callable[[], object]]:
    """Every timed case, by name."""
    torch.manual_seed(0)
    h, w = (v // 3 for v in padded_size(resolution))
    layer = ModulatedDeformConv2d(64, 64, 3, dilation=2, deform_groups=2)
    torch.nn.init.normal_(layer.offset_conv.weight, std=0.01)
    x = torch.randn(1, 64, h, w).contiguous(memory_format=torch.channels_last)

    def dcn_fp32() -> object:
        with torch.no_grad():
            return layer(x)

    def dcn_bf16() -> object:
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            return layer(x)

    out: dict[str, Callable[[], object]] = {"dcn64_fp32": dcn_fp32, "dcn64_bf16": dcn_bf16}
    net = EASNet.from_pretrained()
    left = torch.rand(1, 3, *resolution).contiguous(memory_format=torch.channels_last)
    for name in ("S", "L"):
        sub = net.extract(Arch.preset(name), calibration=None).fuse().to(memory_format=torch.channels_last)

        def run_bf16(sub: torch.nn.Module = sub) -> object:
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
                return sub(left, left)

        def run_fp32(sub: torch.nn.Module = sub) -> object:
            with torch.no_grad():
                return sub(left, left)

        out[f"{name}_bf16"] = run_bf16
        out[f"{name}_fp32"] = run_fp32
    return out


def main() -> None:
    """Run the comparison and print (and optionally write) the medians and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="270x480")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    resolution = parse_resolution(args.resolution)
    timings: dict[str, dict[str, list[float]]] = {}
    for name, fn in cases(resolution).items():
        for path in PATHS:  # warm both once
            deform_conv._columns_gather = PATHS[path]
            fn()
        rows = timings[name] = {p: [] for p in PATHS}
        for _ in range(args.rounds):
            for path in PATHS:
                deform_conv._columns_gather = PATHS[path]
                rows[path].append(timed(fn))
        deform_conv._columns_gather = _EAGER
        med = {p: statistics.median(v) for p, v in rows.items()}
        print(f"{name:28s} gather {1e3 * med['gather']:9.1f} ms  grid_sample {1e3 * med['grid_sample']:9.1f} ms  "
              f"ratio {med['gather'] / med['grid_sample']:.2f}", flush=True)  # fmt: skip
    if args.json:
        report = {
            "command": "python bench/bench_deform_conv.py "
            + " ".join(f"--{k} {v}" for k, v in vars(args).items() if v),
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "cpu": device_model("cpu"),
            "threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "resolution": list(resolution),
            "median_ms": {n: {p: 1e3 * statistics.median(v) for p, v in r.items()} for n, r in timings.items()},
        }
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
