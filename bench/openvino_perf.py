"""OpenVINO profiling: where a compiled sub-network spends its time, and INT8 against f32.

    python bench/openvino_perf.py nodes --arch S --resolution 270x480 --dtype bfloat16 --rounds 10 \\
        --json bench/results/openvino/nodes_S_270x480.json
    python bench/openvino_perf.py int8 --resolution 270x480 --presets SML --rounds 3 --deform deformconv --keep Add \\
        --json bench/results/openvino/int8_270x480.json

``nodes``: the graph ``easnet export`` writes, compiled with per-node performance counters (``PERF_COUNT``), run
``--rounds`` times after a warm-up; each node's ``real_time`` summed (median over runs) by the torch module it
came from (the first component of the ONNX node name) and by OpenVINO node type; the deformable convolutions'
share is the ``DeformableConvolution`` nodes' time. ``int8``: each preset extracted with the deployment recipe
(BN recalibrated), exported, compiled at f32 and, quantized with NNCF (``easnet_search.quantize``: calibration on
the recipe's synthetic scenes), at INT8 for each ``--keep`` variant (op types, or ``re:PATTERN`` node names, left
in float; ``-``: none); EPE on the real Scene Flow pair scored at its 540x960; latency of every compiled model in
alternating rounds (``harness.alternate``), medians and ratios to the first.
"""

from __future__ import annotations

import argparse
import statistics
from collections import defaultdict
from typing import Any

import harness

from easnet_search import Arch, EASNet
from easnet_search.export import subnet_onnx
from easnet_search.openvino_ir import PRECISIONS, read_onnx, subnet_model


def node_part(name: str, node_type: str) -> str:
    """The torch module a node came from: ``/aggregation/stages.0/...`` -> ``aggregation``.

    The deformable convolutions are created by the conversion extension and carry no module path; they all live in
    the aggregation.
    """
    parts = [p for p in name.split("/") if p]
    if len(parts) > 1:
        return parts[0].split(".")[0]
    return "aggregation" if node_type == "DeformableConvolution" else "(unnamed: layout reorders, inputs)"


def _nodes(args: argparse.Namespace) -> None:
    import openvino as ov
    import torch

    resolution = args.resolution[0]
    arch = Arch.parse(args.arch)
    sub = EASNet.from_pretrained().extract(arch, recalibrate=None).eval()
    model = subnet_model(sub, resolution, args.dtype)  # quantized with the shipped recipe for int8
    config = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_PRECISION_HINT": PRECISIONS[args.dtype], "PERF_COUNT": True}
    request = ov.Core().compile_model(model, "CPU", config).create_infer_request()
    x = torch.randn(1, 3, *resolution).numpy()
    request.infer([x, x])
    walls: list[float] = []
    by_part: dict[str, list[float]] = defaultdict(list)
    by_type: dict[str, list[float]] = defaultdict(list)
    for _ in range(args.rounds):  # one variant: the counters of each run are read right after it
        walls.append(1e3 * harness.time_call(lambda: request.infer([x, x])))
        part_ms: dict[str, float] = defaultdict(float)
        type_ms: dict[str, float] = defaultdict(float)
        for info in request.profiling_info:
            ms = info.real_time.total_seconds() * 1e3
            part_ms[node_part(info.node_name, info.node_type)] += ms
            type_ms[info.node_type] += ms
        for k, v in part_ms.items():
            by_part[k].append(v)
        for k, v in type_ms.items():
            by_type[k].append(v)
    wall = statistics.median(walls)
    parts, types = harness.medians(by_part), harness.medians(by_type)
    total = sum(parts.values())
    print(f"{arch.summary()} {resolution[0]}x{resolution[1]} OpenVINO {args.dtype}: {wall:.1f} ms wall "
          f"(median of {args.rounds}), {total:.1f} ms in nodes")  # fmt: skip
    for title, rows in (("part", parts), ("node type", types)):
        print(f"| {title} | ms | share |\n|---|---|---|")
        for k, v in sorted(rows.items(), key=lambda kv: -kv[1])[:12]:
            print(f"| {k} | {v:.1f} | {100 * v / total:.1f} % |")
    dcn = types.get("DeformableConvolution", 0.0)
    print(f"deformable convolutions: {dcn:.1f} ms, {100 * dcn / total:.1f} % of node time")
    if args.json:
        figures = {"arch": arch.to_json(), "resolution": list(resolution), "dtype": args.dtype, "wall_ms": wall,
                   "node_ms": total, "by_part_ms": parts, "by_node_type_ms": types, "deformable_share": dcn / total}  # fmt: skip
        harness.write_report(args.json, figures)


def _int8(args: argparse.Namespace) -> None:
    from easnet_search.evaluate import evaluate
    from easnet_search.openvino_ir import OpenVinoSubnet, compile_model
    from easnet_search.quantize import QuantizeRecipe, calibration_inputs, quantize_model

    resolution = args.resolution[0]
    keeps = [tuple(t for t in k.split(",") if t and t != "-") for k in (args.keep or ["-"])]
    pair = harness.real_pair(args.sample_dir)
    net = EASNet.from_pretrained()
    calib = calibration_inputs(resolution, args.samples)
    rows: dict[str, dict[str, Any]] = {}
    for name in args.presets:
        sub = net.extract(Arch.preset(name)).eval()
        compiled: dict[str, Any] = {}
        row: dict[str, Any] = {"epe_px": {}, "quantize_s": {}, "fake_quantize_nodes": {}}
        for form in args.deform.split(","):
            compiled[f"{form}/f32"] = compile_model(read_onnx(subnet_onnx(sub, resolution, form)), "float32")
            for keep in keeps:
                label = f"{form}/int8" + ("" if not keep else "-keep-" + "+".join(keep))
                types = tuple(t for t in keep if not t.startswith("re:"))
                patterns = tuple(t[3:] for t in keep if t.startswith("re:"))
                recipe = QuantizeRecipe(args.samples, types, patterns, args.preset)
                report = quantize_model(read_onnx(subnet_onnx(sub, resolution, form)), calib, recipe)
                compiled[label] = compile_model(report.model, "float32")
                row["quantize_s"][label] = report.seconds
                row["fake_quantize_nodes"][label] = report.fake_quantize_nodes
        for label, c in compiled.items():
            row["epe_px"][label] = evaluate(OpenVinoSubnet(c, sub.arch), pair, resolution).metrics["epe"]
        requests = {label: c.create_infer_request() for label, c in compiled.items()}
        calls = {label: (lambda r=r: r.infer(calib[0])) for label, r in requests.items()}
        med = harness.medians(harness.alternate(calls, args.rounds, args.warmup))
        row["latency_ms"] = {k: 1e3 * v for k, v in med.items()}
        first = next(iter(compiled))
        row["ratio_to_" + first] = harness.ratios(row["latency_ms"], first)
        rows[name] = row
        print(name, {k: round(v, 4) for k, v in row["epe_px"].items()}, row["ratio_to_" + first], flush=True)
    if args.json:
        harness.write_report(args.json, {"resolution": list(resolution), "rows": rows})


def _add_nodes(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arch", default="S", help="a preset name or an arch string")
    harness.add_resolutions(p, "270x480", "--resolution")
    p.add_argument("--dtype", default="bfloat16", choices=sorted(PRECISIONS))
    p.add_argument("--rounds", type=int, default=10, help="profiled runs after one warm-up")
    harness.add_json(p)


def _add_int8(p: argparse.ArgumentParser) -> None:
    from easnet_search.quantize import QuantizeRecipe

    harness.add_resolutions(p, "270x480", "--resolution")
    harness.add_presets(p, "S")
    p.add_argument("--keep", action="append", default=None, help="comma-separated op types kept in float (repeatable)")
    p.add_argument("--deform", default="deformconv,columns", help="export forms of the deformable conv")
    p.add_argument("--samples", type=int, default=QuantizeRecipe().samples)
    p.add_argument("--preset", default=QuantizeRecipe().preset, help="NNCF preset: mixed or performance")
    harness.add_rounds(p, 7, 2)
    harness.add_sample_dir(p)
    harness.add_json(p)


COMMANDS: dict[str, harness.Command] = {
    "nodes": ("where a compiled sub-network spends its time, by part and node type", _add_nodes, _nodes),
    "int8": ("INT8 (NNCF) against f32: EPE on the real pair, latency, quantization time", _add_int8, _int8),
}


if __name__ == "__main__":
    harness.run_commands(__doc__.splitlines()[0], COMMANDS)
