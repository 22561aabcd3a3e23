"""Inference benchmark of extracted EASNet-L/M/S (not a test): PyTorch fp32 / bf16 and onnxruntime on this CPU.

    python bench/bench_inference.py --resolution 540x960 --runs 5 --json bench/results/inference.json

Each figure is the median of ``--runs`` timed runs after ``--warmup`` untimed ones, measured side by side in one
process. FLOPs are 2 x multiply-adds of convolutions and correlation (``easnet info``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from easnet_search import Arch, EASNet
from easnet_search.export import export_onnx, parse_resolution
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
        sub = net.extract(Arch.preset(name)).fuse().to(memory_format=torch.channels_last)
        with torch.no_grad():
            fp32 = sub(left, right)
            with torch.autocast("cpu", dtype=torch.bfloat16):
                bf16 = sub(left.contiguous(memory_format=torch.channels_last), right)
        out[f"{name}_rel_l2"] = float(torch.linalg.norm(bf16 - fp32) / torch.linalg.norm(fp32))
        out[f"{name}_max_abs_px"] = float((bf16 - fp32).abs().max())
    return out


def bench_preset(name: str, resolution: tuple[int, int], runs: int, warmup: int) -> dict[str, float]:
    """Seconds per pair for one preset in each execution mode."""
    import onnxruntime as ort

    torch.manual_seed(0)
    sub = EASNet().extract(Arch.preset(name)).eval()
    fused = sub.fuse()
    h, w = resolution
    x = torch.randn(1, 3, h, w)
    row: dict[str, float] = {"params": sub.num_params(), "flops": count_flops(sub, resolution)}
    with torch.no_grad():
        row["torch_fp32_nchw_s"] = median_seconds(lambda: fused(x, x), runs, warmup)
        cl = fused.to(memory_format=torch.channels_last)
        xc = x.contiguous(memory_format=torch.channels_last)
        row["torch_fp32_cl_s"] = median_seconds(lambda: cl(xc, xc), runs, warmup)

        def bf16() -> torch.Tensor:
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return cl(xc, xc)

        row["torch_bf16_cl_s"] = median_seconds(bf16, runs, warmup)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.onnx"
        export_onnx(sub, path, resolution)
        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        feed = {"left": x.numpy(), "right": x.numpy()}
        row["ort_fp32_s"] = median_seconds(lambda: sess.run(None, feed), runs, warmup)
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

    info = {
        "date": dt.date.today().isoformat(),
        "cpu": device_model("cpu"),
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "onnxruntime": ort.__version__,
        "resolution": list(resolution),
        "runs": args.runs,
        "matmul_fp32_gflops": matmul_gflops(torch.float32),
        "matmul_bf16_gflops": matmul_gflops(torch.bfloat16),
    }
    results = {name: bench_preset(name, resolution, args.runs, args.warmup) for name in args.presets.split(",")}
    info["bf16_vs_fp32_reference"] = bf16_reference_error()
    report = {"machine": info, "presets": results}
    print(json.dumps(report, indent=2))
    peak = info["matmul_fp32_gflops"]
    print(f"\n{info['cpu']}, {info['threads']} threads, torch {info['torch']}, onnxruntime {info['onnxruntime']}")
    print(
        "| preset | params | GFLOPs | torch fp32 NCHW | torch fp32 channels_last | torch bf16 channels_last | "
        "onnxruntime fp32 | best fp32 GFLOP/s (share of fp32 matmul) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, r in results.items():
        best = min(r["torch_fp32_nchw_s"], r["torch_fp32_cl_s"], r["ort_fp32_s"])
        rate = r["flops"] / best / 1e9
        print(
            f"| {name} | {r['params'] / 1e6:.3f} M | {r['flops'] / 1e9:.1f} | {r['torch_fp32_nchw_s']:.3f} s | "
            f"{r['torch_fp32_cl_s']:.3f} s | {r['torch_bf16_cl_s']:.3f} s | {r['ort_fp32_s']:.3f} s | "
            f"{rate:.0f} ({100 * rate / peak:.0f} %) |"
        )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
