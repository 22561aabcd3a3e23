"""Where a camera-size graph's resize time goes, per CPU backend (a probe, not a test).

    python bench/probe_resize_backends.py --json bench/results/resize_backends.json

For a 540x960 camera and a 270x480 run, each backend (float32) times, in one process, median of 40 calls after 3
warm-up calls: the stand-in network (a channel mean of the pair's difference) on a run-size pair and on a
camera-size pair, the stand-in after bilinear downscales of a camera-size pair (as the deployed graph resizes),
the same with 2x2 average pooling (equal to the bilinear half-pixel downscale at exactly half size), and a
bilinear upscale of a run-size disparity to the camera's size.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import torch
import torch.nn.functional as F
from torch import nn

from easnet_search.latency.backends import make_backend
from easnet_search.latency.profile import _image_pair


class _Down(nn.Module):
    def __init__(self, run: tuple[int, int], mode: str) -> None:
        super().__init__()
        self.run, self.mode = run, mode

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        if self.mode == "bilinear":
            left = F.interpolate(left, size=self.run, mode="bilinear", align_corners=False)
            right = F.interpolate(right, size=self.run, mode="bilinear", align_corners=False)
        elif self.mode == "pool":
            left, right = F.avg_pool2d(left, 2), F.avg_pool2d(right, 2)
        return (left - right).mean(1, keepdim=True)


class _Up(nn.Module):
    def __init__(self, camera: tuple[int, int]) -> None:
        super().__init__()
        self.camera = camera

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        disp = (left - right).mean(1, keepdim=True)
        return F.interpolate(disp, size=self.camera, mode="bilinear", align_corners=False) * 2


def _median_ms(run, n: int = 40) -> float:
    for _ in range(3):
        run()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        run()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    camera, run = (540, 960), (270, 480)
    out = {}
    for name in ("openvino", "onnxruntime", "torch"):
        backend = make_backend(name, "cpu", "float32")
        graphs = {
            "stand_in_at_run": (_Down(run, "none"), run),
            "stand_in_at_camera": (_Down(run, "none"), camera),
            "bilinear_down_then_stand_in": (_Down(run, "bilinear"), camera),
            "avg_pool_down_then_stand_in": (_Down(run, "pool"), camera),
            "stand_in_then_bilinear_up": (_Up(camera), run),
        }
        out[name] = {k: round(_median_ms(backend.prepare(m, _image_pair(res, 0))), 2) for k, (m, res) in graphs.items()}
        print(name, out[name], flush=True)
    report = {
        "command": "python bench/probe_resize_backends.py",
        "cpu": open("/proc/cpuinfo").read().split("model name")[1].split(":")[1].split("\n")[0].strip(),
        "machine": platform.machine(),
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "ms": out,
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
