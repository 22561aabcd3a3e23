"""Latency commands: ``easnet profile`` (a table of this device) and ``easnet latency`` (one sub-network's)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from easnet_search.cli.core import EXIT_OK, register
from easnet_search.cli.options import (
    add_arch_option,
    add_device_option,
    add_resolution_option,
    add_supernet_option,
    load_supernet,
    parse_arch,
    parse_resolution_option,
    tqdm_phases,
)


def _profile_arguments(parser: argparse.ArgumentParser) -> None:
    add_supernet_option(parser)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: cpu)")
    parser.add_argument("--backend", default="torch", help="torch, onnxruntime or openvino (default: torch)")
    parser.add_argument(
        "--dtype",
        default="float32",
        help="float32 or bfloat16 (torch and openvino), int8 (openvino: NNCF-quantized graphs); default: float32",
    )
    parser.add_argument(
        "--deform",
        default=None,
        choices=["deformconv", "columns"],
        help="openvino: export the deformable convolutions as ONNX DeformConv (default) or as their columns "
        "(GridSample + MatMul, which can run in bf16 or int8)",
    )
    add_resolution_option(parser)
    parser.add_argument("-o", "--output", required=True, help="table file to write, e.g. latency_tables/NAME.json")
    parser.add_argument("--repetitions", type=int, default=10, help="timed runs per operation (default: 10)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs per operation first (default: 2)")
    parser.add_argument("--calibrate", type=int, default=8, help="sub-networks measured to fit the calibration")
    parser.add_argument("--validate", type=int, default=0, help="held-out sub-networks measured to validate")
    parser.add_argument("--e2e-repetitions", type=int, default=3, help="timed runs per whole sub-network")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--chunks",
        type=int,
        default=1,
        help="prepare, time and free the work in N interleaved parts, holding one part's compiled graphs at a "
        "time (default: 1; an INT8 540x960 profile needs about 23 GiB in one part)",
    )
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    parser.add_argument("--no-progress", action="store_true")


@register("profile", "profile a latency table of this device", _profile_arguments)
def _profile(args: argparse.Namespace) -> int:
    import torch

    from easnet_search.latency import profile_table

    resolution = parse_resolution_option(args.resolution)
    if args.threads is not None:
        if args.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)
    if Path(args.output).suffix != ".json":
        raise ValueError(f"--output {args.output!r} must be a .json file (the table's name is its stem)")
    table = profile_table(
        load_supernet(args.supernet),
        resolution,
        backend=args.backend,
        device=args.device,
        dtype=args.dtype,
        repetitions=args.repetitions,
        warmup=args.warmup,
        calibrate=args.calibrate,
        validate=args.validate,
        e2e_repetitions=args.e2e_repetitions,
        seed=args.seed,
        progress=None if args.no_progress else tqdm_phases(),
        backend_options={"deform": args.deform} if args.deform else None,
        chunks=args.chunks,
    )
    table.save(args.output)
    line = f"wrote {args.output} ({table.meta['profile_seconds']:.0f} s)"
    if table.validation:
        v = table.validation
        line += (
            f"; validation on {v['n']} sub-networks: {100 * v['within_10pct']:.0f} % within +/-10 %, "
            f"MAPE {v['mape']:.1f} %, Kendall tau {v['kendall_tau']:.3f}"
        )
    print(line)
    return EXIT_OK


def _latency_arguments(parser: argparse.ArgumentParser) -> None:
    add_arch_option(parser)
    add_device_option(parser)
    add_resolution_option(parser, None, "with --device a family or device: its table at HxW")
    parser.add_argument("--measure", action="store_true", help="also measure the sub-network end to end here")
    parser.add_argument("--repetitions", type=int, default=3, help="timed runs with --measure (default: 3)")
    parser.add_argument(
        "--dtype",
        default=None,
        choices=("float32", "bfloat16", "int8"),
        help="with --measure: the precision to time in (default: the table's; float32 for a bf16 table on a CPU "
        "without bf16 hardware)",
    )
    add_supernet_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _measure_dtype(meta: dict[str, Any], asked: str | None) -> str:
    """The precision ``easnet latency --measure`` times in: ``asked``, else the table's where this CPU has it."""
    import sys

    from easnet_search.latency import machine

    dtype = asked or str(meta.get("dtype", "float32"))
    if asked is None and dtype == "bfloat16" and meta.get("device") == "cpu":
        features = set(machine.this_machine(str(meta.get("backend", ""))).features)
        if not features & {"avx512_bf16", "amx_bf16"}:
            print("note: this CPU has no bf16 hardware: timing in float32 (--dtype chooses)", file=sys.stderr)
            return "float32"
    return dtype


@register("latency", "predicted (and optionally measured) latency of a sub-network", _latency_arguments)
def _latency(args: argparse.Namespace) -> int:
    from easnet_search.latency import TableCatalog, measure_arch
    from easnet_search.latency.backends import table_backend
    from easnet_search.stereo import format_resolution

    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    table = TableCatalog().resolve(args.device, resolution).table
    out: dict[str, Any] = {
        "arch": arch.to_json(),
        "table": table.name,
        "resolution": format_resolution(table.resolution),
        "predicted_ms": table.predict(arch),
    }
    if args.measure:
        import warnings

        meta = table.meta
        dtype = _measure_dtype(meta, args.dtype)
        backend = table_backend(meta, dtype)
        with warnings.catch_warnings():
            if args.verbose == 0:  # the tracer's constant-shape warnings are expected for a fixed-size export
                warnings.simplefilter("ignore")
            timing = measure_arch(load_supernet(args.supernet), arch, backend, table.resolution, args.repetitions)
        out["measured_dtype"] = dtype
        out["measured_ms"] = timing.median_ms
        out["error_pct"] = 100 * (out["predicted_ms"] - timing.median_ms) / timing.median_ms
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{arch.summary()} on {table.name} ({out['resolution']}): predicted {out['predicted_ms']:.1f} ms")
        if args.measure:
            print(f"measured {out['measured_ms']:.1f} ms here (prediction off by {out['error_pct']:+.1f} %)")
    return EXIT_OK


def _profile_resize_arguments(parser: argparse.ArgumentParser) -> None:
    add_device_option(parser, required=True)
    parser.add_argument(
        "--camera",
        action="append",
        default=None,
        metavar="HxW",
        help="camera resolution to measure (repeatable; default: 360x640, 540x960, 720x1280 and 1080x1920, "
        "those above the table's)",
    )
    parser.add_argument("--validate", type=int, default=6, help="sub-networks timed as camera-size graphs (6)")
    parser.add_argument("--repetitions", type=int, default=60, help="alternating rounds per resize timing (60)")
    parser.add_argument("--e2e-repetitions", type=int, default=5, help="rounds per validated sub-network (5)")
    parser.add_argument(
        "--dtype", default=None, help="time in this dtype instead of the table's (a CPU without bf16: float32)"
    )
    parser.add_argument("-o", "--output", required=True, help="table file to write (may be the table's own)")
    add_supernet_option(parser)


@register(
    "profile-resize",
    "measure what running below a camera's resolution adds on a table's backend (a minute or two)",
    _profile_resize_arguments,
)
def _profile_resize(args: argparse.Namespace) -> int:
    from easnet_search.latency import TableCatalog
    from easnet_search.latency.profile_resize import profile_resize

    if Path(args.output).suffix != ".json":
        raise ValueError(f"--output {args.output!r} must be a .json file (the table's name is its stem)")
    if args.validate < 0:
        raise ValueError(f"--validate must be >= 0, got {args.validate}")
    cameras = [parse_resolution_option(c, "--camera") for c in args.camera] if args.camera else None
    table = TableCatalog().resolve(args.device).table
    table = profile_resize(
        table,
        load_supernet(args.supernet),
        cameras,
        args.validate,
        None,
        args.repetitions,
        args.e2e_repetitions,
        args.dtype,
    )
    table.save(args.output)
    measured = ", ".join(f"{k}: {v:.2f} ms" for k, v in table.resize.measured.items())
    print(f"wrote {args.output}; resize for {measured}")
    v = table.resize.validation
    if v:
        print(
            f"camera-size graphs at {v['camera']} ({v['n']} sub-networks): {100 * v['within_10pct']:.0f} % within "
            f"+/-10 % of predict + resize (MAPE {v['mape']:.1f} %); measured run graph + resize: "
            f"{100 * v['run_graph_plus_resize']['within_10pct']:.0f} % (MAPE {v['run_graph_plus_resize']['mape']:.1f} %)"
        )
    return EXIT_OK
