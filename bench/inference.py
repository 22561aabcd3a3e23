"""Inference speed of extracted sub-networks: every CPU backend, the deformable conv's two paths, in-graph resizes.

    python bench/inference.py backends --resolution 540x960 --rounds 5 --json bench/results/inference/backends_540x960.json
    python bench/inference.py deform --resolution 270x480 --rounds 7 --json bench/results/inference/deform_paths.json
    python bench/inference.py resize --json bench/results/inference/resize_backends.json

``backends``: L/M/S of the shipped supernet, fused (BN folded), in PyTorch fp32/bf16 (channels_last, bf16 under
autocast), onnxruntime and OpenVINO f32/bf16/INT8 (the graph ``easnet export`` writes, compiled once, as a deployment
keeps it; bf16 where the CPU has it; INT8 quantized with the shipped NNCF recipe); with the machine's GEMM / conv throughput, FLOPs (2 x multiply-adds, ``easnet info``) and the bf16
error on the authors' reference weights. ``deform``: the deformable convolution's eager gather path against the
grid_sample (export) path: one 64-channel DCN call at 1/3 of the padded input, and whole S and L, fp32 and bf16.
``resize``: where a camera-size graph's resize time goes per backend (a 540x960 camera, a 270x480 run; a stand-in
network, bilinear downscales, 2x2 average pooling, a bilinear upscale). All: variants prepared first, then
alternating rounds in one process (``harness.alternate``), medians.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import harness
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from easnet_search import Arch, EASNet
from easnet_search.flops import count_flops
from easnet_search.ops import deform_conv
from easnet_search.stereo import padded_size

REFERENCE = harness.REPO.parent / "shared" / "reference"
BACKEND_MODES = ("torch_fp32", "torch_bf16", "onnxruntime_fp32", "openvino_fp32", "openvino_bf16", "openvino_int8")


def torch_call(net: nn.Module, inputs: tuple[torch.Tensor, ...], bf16: bool) -> Callable[[], object]:
    """One inference of ``net`` under ``no_grad`` (and bf16 autocast when ``bf16``)."""

    def run() -> object:
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            return net(*inputs)

    return run


def _gflops(flops: float, fn: Callable[[], object]) -> float:
    return flops / harness.median_seconds(fn, 5, 2) / 1e9


def throughput() -> dict[str, float]:
    """Achieved GEMM (2048^3) and 64->64 3x3 channels_last conv (at 1/3 of 540x960) GFLOP/s."""
    n = 2048
    out = {}
    for name, dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16)):
        a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
        out[f"matmul_{name}_gflops"] = _gflops(2 * n**3, lambda a=a, b=b: a @ b)
    conv = torch.nn.Conv2d(64, 64, 3, padding=1, bias=False).eval().to(memory_format=torch.channels_last)
    x = torch.randn(1, 64, 180, 320).contiguous(memory_format=torch.channels_last)
    for name, bf16 in (("fp32", False), ("bf16", True)):
        out[f"conv3x3_{name}_gflops"] = _gflops(2 * 64 * 64 * 9 * 180 * 320, torch_call(conv, (x,), bf16))
    return out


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
        sub = net.extract(Arch.preset(name), recalibrate=None).fuse().to(memory_format=torch.channels_last)
        fp32 = torch_call(sub, (left, right), False)()
        bf16 = torch_call(sub, (left.contiguous(memory_format=torch.channels_last), right), True)()
        out[f"{name}_rel_l2"] = float(torch.linalg.norm(bf16 - fp32) / torch.linalg.norm(fp32))
        out[f"{name}_max_abs_px"] = float((bf16 - fp32).abs().max())
    return out


def backend_modes(sub: nn.Module, resolution: tuple[int, int]) -> dict[str, Callable[[], object]]:
    """One ready-to-run callable per backend mode for one extracted sub-network (fused; graphs compiled once)."""
    import onnxruntime as ort
    import openvino as ov

    from easnet_search.export import subnet_onnx
    from easnet_search.openvino_ir import compile_model, quantize_subnet, read_onnx

    fused = sub.fuse().to(memory_format=torch.channels_last)
    g = torch.Generator().manual_seed(0)
    left, right = (torch.randn(1, 3, *resolution, generator=g) for _ in range(2))
    cl = tuple(t.contiguous(memory_format=torch.channels_last) for t in (left, right))
    graph = subnet_onnx(sub, resolution)
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    sess = ort.InferenceSession(graph, opts, providers=["CPUExecutionProvider"])
    feed = {"left": left.numpy(), "right": right.numpy()}
    model = read_onnx(graph)
    # OpenVINO bf16 only where the CPU has it (an AVX2-only one lacks it); INT8 is the shipped NNCF recipe
    bf16 = "BF16" in ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    requests = {d: compile_model(model, d).create_infer_request() for d in ("float32", "bfloat16")[: 1 + bf16]}
    requests["int8"] = compile_model(quantize_subnet(sub, resolution).model, "int8").create_infer_request()
    arrays = [left.numpy(), right.numpy()]
    modes: dict[str, Callable[[], object]] = {
        "torch_fp32": torch_call(fused, cl, False),
        "torch_bf16": torch_call(fused, cl, True),
        "onnxruntime_fp32": lambda: sess.run(None, feed),
    }
    names = {"float32": "openvino_fp32", "bfloat16": "openvino_bf16", "int8": "openvino_int8"}
    for dtype, request in requests.items():
        modes[names[dtype]] = lambda r=request: r.infer(arrays)
    return modes


def _backends(args: argparse.Namespace) -> None:
    res = args.resolution[0]
    net = EASNet.from_pretrained()
    info = throughput()
    presets = {}
    for name in args.presets:
        sub = net.extract(Arch.preset(name), recalibrate=None).eval()
        row: dict[str, float] = {"params": sub.num_params(), "flops": count_flops(sub, res)}
        modes = {k: v for k, v in backend_modes(sub, res).items() if k not in args.skip}
        med = harness.medians(harness.alternate(modes, args.rounds, args.warmup))
        row.update({f"{m}_s": v for m, v in med.items()})
        presets[name] = row
    info["bf16_vs_fp32_reference"] = bf16_reference_error()
    # the floor is the faster float 3x3-conv rate: bf16 where the CPU has it (AMX), else fp32
    rate = max(info["conv3x3_bf16_gflops"], info["conv3x3_fp32_gflops"])
    print(f"floor = FLOPs / the best float 3x3-conv rate ({rate:.0f} GFLOP/s)")
    print("| preset | GFLOPs | " + " | ".join(BACKEND_MODES) + " | floor | best / floor |")
    print("|---|---|" + "---|" * len(BACKEND_MODES) + "---|---|")
    for name, r in presets.items():
        floor = r["flops"] / rate / 1e9
        best = min(r[f"{m}_s"] for m in BACKEND_MODES if f"{m}_s" in r)
        cells = " | ".join(f"{1000 * r[f'{m}_s']:.0f} ms" if f"{m}_s" in r else "-" for m in BACKEND_MODES)
        print(f"| {name} | {r['flops'] / 1e9:.1f} | {cells} | {1000 * floor:.0f} ms | {best / floor:.1f}x |")
    if args.json:
        harness.write_report(args.json, {"resolution": list(res), "throughput": info, "presets": presets})


DEFORM_PATHS = {"gather": deform_conv._columns_gather, "grid_sample": deform_conv._columns_grid_sample}


def deform_cases(resolution: tuple[int, int], presets: list[str]) -> dict[str, Callable[[], object]]:
    """Every timed deformable-conv case, by name: one DCN call and whole sub-networks, fp32 and bf16."""
    torch.manual_seed(0)
    h, w = (v // 3 for v in padded_size(resolution))
    layer = deform_conv.ModulatedDeformConv2d(64, 64, 3, dilation=2, deform_groups=2)
    torch.nn.init.normal_(layer.offset_conv.weight, std=0.01)
    x = torch.randn(1, 64, h, w).contiguous(memory_format=torch.channels_last)
    out = {"dcn64_fp32": torch_call(layer, (x,), False), "dcn64_bf16": torch_call(layer, (x,), True)}
    net = EASNet.from_pretrained()
    left = torch.rand(1, 3, *resolution).contiguous(memory_format=torch.channels_last)
    for name in presets:
        sub = net.extract(Arch.preset(name), recalibrate=None).fuse().to(memory_format=torch.channels_last)
        out[f"{name}_bf16"] = torch_call(sub, (left, left), True)
        out[f"{name}_fp32"] = torch_call(sub, (left, left), False)
    return out


def _deform(args: argparse.Namespace) -> None:
    def use(path: str) -> None:  # untimed, before each call: which sampling the DCN takes
        deform_conv._columns_gather = DEFORM_PATHS[path]

    eager = deform_conv._columns_gather
    median_ms: dict[str, dict[str, float]] = {}
    try:
        for case, fn in deform_cases(args.resolution[0], args.presets).items():
            med = harness.medians(harness.alternate(dict.fromkeys(DEFORM_PATHS, fn), args.rounds, 1, before=use))
            median_ms[case] = {p: 1e3 * v for p, v in med.items()}
            print(f"{case:12s} gather {median_ms[case]['gather']:9.1f} ms  grid_sample "
                  f"{median_ms[case]['grid_sample']:9.1f} ms  ratio {med['gather'] / med['grid_sample']:.2f}",
                  flush=True)  # fmt: skip
    finally:
        deform_conv._columns_gather = eager
    if args.json:
        harness.write_report(args.json, {"resolution": list(args.resolution[0]), "median_ms": median_ms})


class _Down(nn.Module):
    """The stand-in network (a channel mean of the pair's difference), after a downscale of the pair."""

    def __init__(self, run: tuple[int, int], mode: str) -> None:
        super().__init__()
        self.run, self.mode = run, mode

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """The stand-in's disparity."""
        if self.mode == "bilinear":
            left = F.interpolate(left, size=self.run, mode="bilinear", align_corners=False)
            right = F.interpolate(right, size=self.run, mode="bilinear", align_corners=False)
        elif self.mode == "pool":
            left, right = F.avg_pool2d(left, 2), F.avg_pool2d(right, 2)
        return (left - right).mean(1, keepdim=True)


class _Up(nn.Module):
    """The stand-in network, then a bilinear upscale of its disparity to the camera's size."""

    def __init__(self, camera: tuple[int, int]) -> None:
        super().__init__()
        self.camera = camera

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """The stand-in's upscaled disparity."""
        disp = (left - right).mean(1, keepdim=True)
        return F.interpolate(disp, size=self.camera, mode="bilinear", align_corners=False) * 2


def _resize(args: argparse.Namespace) -> None:
    from easnet_search.latency import make_backend
    from easnet_search.latency.timing import image_pair

    camera, run = args.camera, args.run
    ms: dict[str, dict[str, float]] = {}
    for name in ("openvino", "onnxruntime", "torch"):
        backend = make_backend(name, "cpu", "float32")
        graphs = {
            "stand_in_at_run": (_Down(run, "none"), run),
            "stand_in_at_camera": (_Down(run, "none"), camera),
            "bilinear_down_then_stand_in": (_Down(run, "bilinear"), camera),
            "avg_pool_down_then_stand_in": (_Down(run, "pool"), camera),
            "stand_in_then_bilinear_up": (_Up(camera), run),
        }
        calls = {k: backend.prepare(m, image_pair(res, 0)) for k, (m, res) in graphs.items()}
        med = harness.medians(harness.alternate(calls, args.rounds, args.warmup))
        ms[name] = {k: round(1e3 * v, 2) for k, v in med.items()}
        print(name, ms[name], flush=True)
    if args.json:
        harness.write_report(args.json, {"camera": list(camera), "run": list(run), "ms": ms})


def _add_backends(p: argparse.ArgumentParser) -> None:
    harness.add_resolutions(p, "540x960", "--resolution")
    harness.add_presets(p)
    harness.add_rounds(p, 5, 1)
    harness.add_json(p)
    p.add_argument(
        "--skip",
        action="append",
        default=[],
        choices=BACKEND_MODES,
        help="leave a mode out (repeatable; e.g. torch_bf16 where the CPU emulates bf16, ~10x slower)",
    )


def _add_deform(p: argparse.ArgumentParser) -> None:
    harness.add_resolutions(p, "270x480", "--resolution")
    harness.add_presets(p, "S,L")
    harness.add_rounds(p, 7, 1)
    harness.add_json(p)


def _add_resize(p: argparse.ArgumentParser) -> None:
    from easnet_search.stereo import parse_resolution

    p.add_argument("--camera", type=parse_resolution, default=(540, 960))
    p.add_argument("--run", type=parse_resolution, default=(270, 480))
    harness.add_rounds(p, 40, 3)
    harness.add_json(p)


COMMANDS: dict[str, harness.Command] = {
    "backends": ("L/M/S on every CPU backend, side by side", _add_backends, _backends),
    "deform": ("the deformable conv's gather path against grid_sample", _add_deform, _deform),
    "resize": ("where a camera-size graph's resize time goes, per backend", _add_resize, _resize),
}


if __name__ == "__main__":
    harness.run_commands(__doc__.splitlines()[0], COMMANDS)
