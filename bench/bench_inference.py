"""Inference benchmark of extracted EASNet-L/M/S (not a test): PyTorch fp32/bf16, onnxruntime, OpenVINO f32/bf16.

    python bench/bench_inference.py --resolution 540x960 --runs 5 --json bench/results/inference.json

Each figure is the median of ``--runs`` timed runs after ``--warmup`` untimed ones, measured side by side in one
process: every round runs each mode once, so a drifting machine biases none of them. The shipped supernet's
sub-networks, fused (BN folded); torch runs channels_last (bf16 under autocast); onnxruntime and OpenVINO run the
graph ``easnet export`` writes (compiled once, as a deployment keeps it). FLOPs are 2 x multiply-adds of convolutions and correlation (``easnet info``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from easnet_search import Arch, EASNet
from easnet_search.export import parse_resolution
from easnet_search.flops import count_flops
from easnet_search.latency.profile import device_model

REFERENCE = Path(__file__).resolve().parents[1].parent / "shared" / "reference"


def median_seconds(fn: Callable[[], object], runs: int, warmup: int) -> float:
    """Median wall time of ``fn`` over ``runs`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def matmul_gflops(dtype: torch.dtype, n: int = 2048, runs: int = 5) -> float:
    """Achieved GEMM throughput (GFLOP/s) of an ``n x n x n`` matmul in ``dtype``."""
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    return 2 * n**3 / median_seconds(lambda: a @ b, runs, 2) / 1e9


def bf16_reference_error() -> dict[str, float] | None:
    """bf16 vs fp32 on the authors' reference weights and input: relative L2 and max abs px of the disparity."""
    weights = REFERENCE / "reference-random-weights.safetensors"
    if not weights.is_file():
        return None
    ref = np.load(REFERENCE / "reference-outputs.npz")
    left, right = torch.from_numpy(ref["left"]), torch.from_numpy(ref["right"])
    net = EASNet.from_reference_checkpoint(weights)
    out: dict[str, float] = {}
    for name in ("L", "M", "S"):
        sub = net.extract(Arch.preset(name), calibration=None).fuse().to(memory_format=torch.channels_last)
        with torch.no_grad():
            fp32 = sub(left, right)
            with torch.autocast("cpu", dtype=torch.bfloat16):
                bf16 = sub(left.contiguous(memory_format=torch.channels_last), right)
        out[f"{name}_rel_l2"] = float(torch.linalg.norm(bf16 - fp32) / torch.linalg.norm(fp32))
        out[f"{name}_max_abs_px"] = float((bf16 - fp32).abs().max())
    return out


def conv_gflops(dtype: torch.dtype, runs: int = 5) -> float:
    """Achieved throughput (GFLOP/s) of a 64->64 channel 3x3 channels_last conv at 1/3 of 540x960 in ``dtype``."""
    conv = torch.nn.Conv2d(64, 64, 3, padding=1, bias=False).eval().to(memory_format=torch.channels_last)
    x = torch.randn(1, 64, 180, 320).contiguous(memory_format=torch.channels_last)
    flops = 2 * 64 * 64 * 9 * 180 * 320

    def run() -> torch.Tensor:
        with torch.no_grad(), torch.autocast("cpu", dtype=dtype, enabled=dtype != torch.float32):
            return conv(x)

    return flops / median_seconds(run, runs, 2) / 1e9


MODES = ("torch_fp32", "torch_bf16", "onnxruntime_fp32", "openvino_fp32", "openvino_bf16")


def prepare_modes(name: str, resolution: tuple[int, int]) -> tuple[dict[str, Callable[[], object]], dict[str, float]]:
    """One ready-to-run callable per mode for one preset of the shipped supernet (fused; compiled once)."""
    import onnxruntime as ort

    from easnet_search.export import subnet_onnx
    from easnet_search.openvino_ir import compile_model, read_onnx

    sub = EASNet.from_pretrained().extract(Arch.preset(name), calibration=None).eval()
    fused = sub.fuse().to(memory_format=torch.channels_last)
    h, w = resolution
    g = torch.Generator().manual_seed(0)
    left, right = torch.randn(1, 3, h, w, generator=g), torch.randn(1, 3, h, w, generator=g)
    cl = [t.contiguous(memory_format=torch.channels_last) for t in (left, right)]
    info = {"params": sub.num_params(), "flops": count_flops(sub, resolution)}

    def torch_run(dtype: torch.dtype) -> Callable[[], object]:
        def run() -> object:
            with torch.no_grad(), torch.autocast("cpu", dtype=dtype, enabled=dtype != torch.float32):
                return fused(*cl)

        return run

    graph = subnet_onnx(sub, resolution)
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(graph, opts, providers=["CPUExecutionProvider"])
    feed = {"left": left.numpy(), "right": right.numpy()}
    model = read_onnx(graph)
    requests = {d: compile_model(model, d).create_infer_request() for d in ("float32", "bfloat16")}
    arrays = [left.numpy(), right.numpy()]
    modes: dict[str, Callable[[], object]] = {
        "torch_fp32": torch_run(torch.float32),
        "torch_bf16": torch_run(torch.bfloat16),
        "onnxruntime_fp32": lambda: sess.run(None, feed),
        "openvino_fp32": lambda: requests["float32"].infer(arrays),
        "openvino_bf16": lambda: requests["bfloat16"].infer(arrays),
    }
    return modes, info


def bench_preset(name: str, resolution: tuple[int, int], runs: int, warmup: int) -> dict[str, float]:
    """Seconds per pair for one preset in each mode: rounds that run every mode once, alternating; medians."""
    modes, row = prepare_modes(name, resolution)
    for fn in modes.values():
        for _ in range(warmup):
            fn()
    times: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(runs):
        for mode, fn in modes.items():
            t0 = time.perf_counter()
            fn()
            times[mode].append(time.perf_counter() - t0)
    row.update({f"{m}_s": statistics.median(t) for m, t in times.items()})
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="540x960")
    parser.add_argument("--presets", default="L,M,S")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args()
    resolution = parse_resolution(args.resolution)
    import onnxruntime as ort
    import openvino as ov

    info = {
        "date": dt.date.today().isoformat(),
        "command": f"python bench/bench_inference.py --resolution {args.resolution} --runs {args.runs}",
        "cpu": device_model("cpu"),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "onnxruntime": ort.__version__,
        "openvino": ov.__version__,
        "resolution": list(resolution),
        "runs": args.runs,
        "matmul_fp32_gflops": matmul_gflops(torch.float32),
        "matmul_bf16_gflops": matmul_gflops(torch.bfloat16),
        "conv3x3_bf16_gflops": conv_gflops(torch.bfloat16),
    }
    results = {name: bench_preset(name, resolution, args.runs, args.warmup) for name in args.presets.split(",")}
    info["bf16_vs_fp32_reference"] = bf16_reference_error()
    report = {"machine": info, "presets": results}
    print(json.dumps(report, indent=2))
    rate = info["conv3x3_bf16_gflops"]
    print(
        f"\n{info['cpu']}, {info['threads']} threads, torch {info['torch']}, onnxruntime {info['onnxruntime']}, "
        f"openvino {info['openvino']}; floor = FLOPs / bf16 3x3-conv rate ({rate:.0f} GFLOP/s)"
    )
    print("| preset | GFLOPs | " + " | ".join(MODES) + " | floor | best / floor |")
    print("|---|---|" + "---|" * len(MODES) + "---|---|")
    for name, r in results.items():
        floor = r["flops"] / rate / 1e9
        best = min(r[f"{m}_s"] for m in MODES)
        cells = " | ".join(f"{1000 * r[f'{m}_s']:.0f} ms" for m in MODES)
        print(f"| {name} | {r['flops'] / 1e9:.1f} | {cells} | {1000 * floor:.0f} ms | {best / floor:.1f}x |")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
