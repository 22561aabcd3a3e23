"""INT8 against f32 in OpenVINO (not a test): EPE on the real Scene Flow pair, latency, quantization time.

    python bench/bench_int8.py --resolution 270x480 --presets LMS --runs 7 --json bench/results/int8_270x480.json

Each preset is extracted with the deployment recipe (BN recalibrated), exported as ``easnet export`` writes it,
compiled at f32 and, quantized with NNCF (``easnet_search.quantize``: calibration on the recipe's synthetic
scenes at the resolution), at INT8 for each ``--keep`` variant (operation types left in floating point; ``-``:
none). Latency: every round runs each compiled model once (alternating), after ``--warmup`` untimed rounds; the
median per model is reported with its ratio to f32. EPE is scored at the ground truth's 540x960.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import statistics
import time

import numpy as np

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate
from easnet_search.export import subnet_onnx
from easnet_search.io import atomic_write_bytes
from easnet_search.latency.catalog import machine_model
from easnet_search.openvino_ir import OpenVinoSubnet, compile_model, read_onnx
from easnet_search.quantize import QuantizeRecipe, calibration_inputs, quantize_model
from easnet_search.stereo import parse_resolution


def _time_alternating(models: dict[str, object], inputs: list[np.ndarray], runs: int, warmup: int) -> dict[str, float]:
    requests = {name: m.create_infer_request() for name, m in models.items()}
    for _ in range(warmup):
        for r in requests.values():
            r.infer(inputs)
    times: dict[str, list[float]] = {name: [] for name in models}
    for _ in range(runs):
        for name, r in requests.items():
            t0 = time.perf_counter()
            r.infer(inputs)
            times[name].append((time.perf_counter() - t0) * 1e3)
    return {name: statistics.median(t) for name, t in times.items()}


def main() -> None:
    """Measure and print (and optionally write) the INT8 comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="270x480")
    parser.add_argument("--presets", default="S")
    parser.add_argument("--keep", action="append", default=None, help="comma-separated op types kept in float")
    parser.add_argument("--deform", default="deformconv,columns", help="export forms of the deformable conv")
    parser.add_argument("--samples", type=int, default=QuantizeRecipe().samples)
    parser.add_argument("--preset", default=QuantizeRecipe().preset, help="NNCF preset: mixed or performance")
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    resolution = parse_resolution(args.resolution)
    # each --keep: comma-separated op types, or re:PATTERN items (node names), or - for nothing kept
    keeps = [tuple(t for t in k.split(",") if t and t != "-") for k in (args.keep or ["-"])]
    pair = [SceneFlowSample()[0]]
    net = EASNet.from_pretrained()
    calib = calibration_inputs(resolution, args.samples)
    rows: dict[str, dict] = {}
    for name in args.presets:
        sub = net.extract(Arch.preset(name)).eval()
        compiled: dict[str, object] = {}
        row: dict = {"epe_px": {}, "quantize_s": {}, "fake_quantize_nodes": {}}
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
        row["latency_ms"] = _time_alternating(compiled, calib[0], args.runs, args.warmup)
        first = next(iter(compiled))
        row["ratio_to_" + first] = {k: v / row["latency_ms"][first] for k, v in row["latency_ms"].items()}
        rows[name] = row
        print(name, json.dumps(row, indent=1), flush=True)
    if args.json:
        report_json = {
            "command": "python bench/bench_int8.py "
            + " ".join(
                [f"--resolution {args.resolution}", f"--presets {args.presets}", f"--runs {args.runs}"]
                + [f"--deform {args.deform}", f"--samples {args.samples}", f"--preset {args.preset}"]
                + [f"--keep {','.join(k) or '-'}" for k in keeps]
            ),
            "machine": f"{machine_model('cpu')}, {platform.machine()}",
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "rows": rows,
        }
        atomic_write_bytes(args.json, (json.dumps(report_json, indent=1) + "\n").encode())


if __name__ == "__main__":
    main()
