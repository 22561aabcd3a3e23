"""Where an OpenVINO-compiled sub-network spends its time, by part of the network and by kind of node (not a test).

    python bench/profile_openvino.py --arch S --resolution 270x480 --dtype bfloat16 --runs 10 --json bench/results/openvino_profile_S.json

Compiles the graph ``easnet export`` writes with OpenVINO's per-node performance counters (``PERF_COUNT``), runs it
``--runs`` times after a warm-up and sums each node's ``real_time`` (median over runs). Nodes are grouped by the torch
module they came from (the first component of the ONNX node name: features, cost volume, aggregation, refinement,
...) and by OpenVINO's node type; the deformable convolutions' share is the ``DeformableConvolution`` nodes' time.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import time
from collections import defaultdict
from pathlib import Path

import torch

from easnet_search import Arch, EASNet
from easnet_search.export import parse_resolution, subnet_onnx
from easnet_search.latency.profile import device_model
from easnet_search.openvino_ir import PRECISIONS, read_onnx


def _part(name: str, node_type: str) -> str:
    """The torch module a node came from: ``/aggregation/stages.0/...`` -> ``aggregation``.

    The deformable convolutions are created by the conversion extension and carry no module path; they all live in
    the aggregation.
    """
    parts = [p for p in name.split("/") if p]
    if len(parts) > 1:
        return parts[0].split(".")[0]
    return "aggregation" if node_type == "DeformableConvolution" else "(unnamed: layout reorders, inputs)"


def main() -> None:
    """Print the per-part and per-type shares; optionally write them as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="S")
    parser.add_argument("--resolution", default="270x480")
    parser.add_argument("--dtype", default="bfloat16", choices=sorted(PRECISIONS))
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    import openvino as ov

    resolution = parse_resolution(args.resolution)
    sub = EASNet.from_pretrained().extract(Arch.parse(args.arch), calibration=None).eval()
    model = read_onnx(subnet_onnx(sub, resolution))
    config = {"PERFORMANCE_HINT": "LATENCY", "INFERENCE_PRECISION_HINT": PRECISIONS[args.dtype], "PERF_COUNT": True}
    compiled = ov.Core().compile_model(model, "CPU", config)
    request = compiled.create_infer_request()
    x = torch.randn(1, 3, *resolution).numpy()
    request.infer([x, x])
    walls: list[float] = []
    by_part: dict[str, list[float]] = defaultdict(list)
    by_type: dict[str, list[float]] = defaultdict(list)
    for _ in range(args.runs):
        t0 = time.perf_counter()
        request.infer([x, x])
        walls.append(1e3 * (time.perf_counter() - t0))
        part_ms: dict[str, float] = defaultdict(float)
        type_ms: dict[str, float] = defaultdict(float)
        for info in request.profiling_info:
            ms = info.real_time.total_seconds() * 1e3
            part_ms[_part(info.node_name, info.node_type)] += ms
            type_ms[info.node_type] += ms
        for k, v in part_ms.items():
            by_part[k].append(v)
        for k, v in type_ms.items():
            by_type[k].append(v)
    wall = statistics.median(walls)
    parts = {k: statistics.median(v) for k, v in by_part.items()}
    types = {k: statistics.median(v) for k, v in by_type.items()}
    total = sum(parts.values())
    print(
        f"{Arch.parse(args.arch).summary()} {args.resolution} OpenVINO {args.dtype}: {wall:.1f} ms wall "
        f"(median of {args.runs}), {total:.1f} ms in nodes"
    )
    for title, rows in (("part", parts), ("node type", types)):
        print(f"| {title} | ms | share |\n|---|---|---|")
        for k, v in sorted(rows.items(), key=lambda kv: -kv[1])[:12]:
            print(f"| {k} | {v:.1f} | {100 * v / total:.1f} % |")
    dcn = types.get("DeformableConvolution", 0.0)
    print(f"deformable convolutions: {dcn:.1f} ms, {100 * dcn / total:.1f} % of node time")
    if args.json:
        report = {
            "command": f"python bench/profile_openvino.py --arch {args.arch} --resolution {args.resolution} "
            f"--dtype {args.dtype} --runs {args.runs}",
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "cpu": device_model("cpu"),
            "openvino": ov.__version__,
            "wall_ms": wall,
            "node_ms": total,
            "by_part_ms": parts,
            "by_node_type_ms": types,
            "deformable_share": dcn / total,
        }
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
