"""EPE on the real Scene Flow sample pair of L/M/S on every CPU backend (not a test): what does each precision cost?

    python bench/eval_backend_epe.py --resolution 270x480 --json bench/results/backend_epe_270x480.json

Each sub-network is prepared as `easnet eval` does (BN recalibrated on 8 synthetic batches) and fused; torch runs
channels_last (bf16 under CPU autocast); onnxruntime and OpenVINO run the graph `easnet export` writes at the
resolution. Scored at the ground truth's 540x960; the difference to torch fp32 is what the backend costs.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

import numpy as np
import torch

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate
from easnet_search.export import parse_resolution, subnet_onnx
from easnet_search.openvino_ir import OpenVinoSubnet


class _Ort:
    """An onnxruntime session called like a sub-network."""

    def __init__(self, sub, resolution):  # noqa: ANN001
        import onnxruntime as ort

        self.arch = sub.arch
        self.sess = ort.InferenceSession(subnet_onnx(sub, resolution), providers=["CPUExecutionProvider"])

    def eval(self):  # noqa: ANN201
        return self

    def __call__(self, left, right):  # noqa: ANN001, ANN204
        return torch.from_numpy(self.sess.run(None, {"left": left.numpy(), "right": right.numpy()})[0])


def main() -> None:
    """Print (and optionally write) the EPE table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="270x480")
    parser.add_argument("--presets", default="LMS")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    resolution = parse_resolution(args.resolution)
    pair = [SceneFlowSample()[0]]
    net = EASNet.from_pretrained()
    rows: dict[str, dict[str, float]] = {}
    for name in args.presets:
        sub = net.extract(Arch.preset(name)).eval().fuse()
        cl = sub.to(memory_format=torch.channels_last)
        row: dict[str, float] = {}
        for dtype in ("fp32", "bf16"):
            with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == "bf16"):
                row[f"torch_{dtype}"] = evaluate(cl, pair, resolution).metrics["epe"]
        row["onnxruntime_fp32"] = evaluate(_Ort(sub, resolution), pair, resolution).metrics["epe"]
        for dtype, key in (("float32", "fp32"), ("bfloat16", "bf16")):
            runner = OpenVinoSubnet.from_subnet(sub, resolution, dtype)
            row[f"openvino_{key}"] = evaluate(runner, pair, resolution).metrics["epe"]
        rows[name] = row
        ref = row["torch_fp32"]
        print(name, "  ".join(f"{k} {v:.4f} ({v - ref:+.4f})" for k, v in row.items()), flush=True)
    if args.json:
        report = {
            "command": f"python bench/eval_backend_epe.py --resolution {args.resolution}",
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "epe_px": rows,
            "max_abs_change_px": {
                k: float(np.max([abs(r[k] - r["torch_fp32"]) for r in rows.values()]))
                for k in next(iter(rows.values()))
            },
        }
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
