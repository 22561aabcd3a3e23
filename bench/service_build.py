"""Time to first weights of a service build (issue 27 item 2): the phases of one build and when its weights can
be downloaded, before (published with the whole entry) and after (published once written), in one process.

One build is what a build worker runs (``service.builder.SubnetBuilder``, the shipped supernet, the worker's torch
threads, ``EASNET_RECALIBRATE`` batches) for a preset at a camera resolution, with the default OpenVINO IR (an
OpenVINO table's answer). Its phases are timed by wrapping the functions the builder calls: extraction (the
supernet's slices), BN recalibration, the safetensors write, the ONNX export, the IR conversion and write, and the
SHA-256 the cache takes of the files. The variants alternate per preset and round:

- ``before``: the weights are downloadable once the entry is complete: the whole build and the hashes of every file;
- ``after``: once ``on_weights`` has been called and the weights hashed (``cache_early.publish_early``).

``render_s`` is the scenes' rendering, paid by the first build of a worker before and at the worker's start now.

    python bench/service_build.py --presets S,L --resolution 270x480 --rounds 2
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import tempfile
import time
import warnings
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

BENCH = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH))
from harness import RESULTS, parse_presets, write_report  # noqa: E402

PHASES = ("extract", "recalibrate", "safetensors", "onnx", "ir", "sha256")


def _timed(phases: dict[str, float], name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            phases[name] += time.perf_counter() - t0

    return wrapper


def main(argv: list[str] | None = None) -> int:
    """Run the rounds and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", default="S,L", type=parse_presets)
    parser.add_argument("--resolution", default="270x480")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2, help="torch threads (EASNET_BUILD_THREADS)")
    parser.add_argument("--recalibrate", type=int, default=8, help="batches (EASNET_RECALIBRATE)")
    parser.add_argument("-o", "--out", default=str(RESULTS / "service" / "build_phases.json"))
    args = parser.parse_args(argv)

    import torch

    from easnet_search import deploy, export, openvino_ir, supernet
    from easnet_search.arch import Arch
    from easnet_search.io import sha256_file
    from easnet_search.service.builder import DEFAULT_IR, SubnetBuilder
    from easnet_search.stereo import parse_resolution
    from easnet_search.subnet import EASNetSubnet

    torch.set_num_threads(args.threads)
    resolution = parse_resolution(args.resolution)
    net = supernet.EASNet.from_pretrained()
    builder = SubnetBuilder(net, args.recalibrate)
    t0 = time.perf_counter()
    for _ in deploy.recalibration_batches(args.recalibrate):
        pass
    render_s = time.perf_counter() - t0

    phases: dict[str, float] = defaultdict(float)
    # the builder's own calls, wrapped (extraction is what extract costs less its recalibration)
    supernet.recalibrate_bn = _timed(phases, "recalibrate", supernet.recalibrate_bn)
    extract = _timed(phases, "extract", supernet.EASNet.extract)
    supernet.EASNet.extract = extract  # type: ignore[method-assign]
    EASNetSubnet.save = _timed(phases, "safetensors", EASNetSubnet.save)  # type: ignore[method-assign]
    export.export_onnx = _timed(phases, "onnx", export.export_onnx)
    openvino_ir.read_onnx = _timed(phases, "ir", openvino_ir.read_onnx)
    openvino_ir.save_ir = _timed(phases, "ir", openvino_ir.save_ir)
    hash_file = _timed(phases, "sha256", sha256_file)

    rows: list[dict[str, Any]] = []
    for rnd in range(args.rounds):
        for preset in args.presets:
            for variant in ("before", "after"):
                phases.clear()
                folder = Path(tempfile.mkdtemp(prefix="easnet-bench-build-"))
                start = time.perf_counter()
                first: list[float] = []

                def publish(folder: Path = folder, start: float = start, first: list[float] = first) -> None:
                    for p in sorted(folder.iterdir()):
                        hash_file(p)
                    first.append(time.perf_counter() - start)

                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    if variant == "before":
                        builder(Arch.preset(preset), resolution, folder, openvino=DEFAULT_IR)
                    else:
                        builder(Arch.preset(preset), resolution, folder, openvino=DEFAULT_IR, on_weights=publish)
                    for p in sorted(folder.iterdir()):
                        hash_file(p)
                total = time.perf_counter() - start
                times = {k: round(phases.get(k, 0.0), 3) for k in PHASES}
                times["extract"] = round(times["extract"] - times["recalibrate"], 3)
                row = {
                    "round": rnd,
                    "preset": preset,
                    "variant": variant,
                    "first_weights_s": round(first[0] if first else total, 3),
                    "total_s": round(total, 3),
                    "phases_s": times,
                }
                rows.append(row)
                print(row, flush=True)
    summary: dict[str, Any] = {}
    for preset in args.presets:
        mine = [r for r in rows if r["preset"] == preset]
        med = {
            v: statistics.median(r["first_weights_s"] for r in mine if r["variant"] == v) for v in ("before", "after")
        }
        total = statistics.median(r["total_s"] for r in mine)
        shares = {k: statistics.median(r["phases_s"][k] / r["total_s"] for r in mine) for k in PHASES}
        summary[preset] = {
            "first_weights_s": med,
            "after_over_before": med["after"] / med["before"],
            "total_s": total,
            "phase_shares": {k: round(v, 4) for k, v in shares.items()},
        }
    figures = {
        "resolution": args.resolution,
        "threads": args.threads,
        "recalibrate": args.recalibrate,
        "ir": DEFAULT_IR,
        "render_s": round(render_s, 3),
        "summary": summary,
        "rows": rows,
    }
    print(write_report(args.out, figures, argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
