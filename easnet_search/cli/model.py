"""Commands on one sub-network: ``info``, ``export``, ``eval`` and ``predict``."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from easnet_search.cli.core import EXIT_OK, register
from easnet_search.cli.options import (
    FORMATS,
    add_arch_option,
    add_recalibrate_option,
    add_resolution_option,
    add_supernet_option,
    export_subnet,
    load_supernet,
    non_negative,
    parse_arch,
    parse_resolution_option,
    print_rows,
    resolve_format,
)

EVAL_DATA = "synthetic"


def _info_arguments(parser: argparse.ArgumentParser) -> None:
    add_arch_option(parser)
    add_resolution_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


@register("info", "parameter and FLOP counts of a sub-network", _info_arguments)
def _info(args: argparse.Namespace) -> int:
    from easnet_search.search.find import subnet_cost

    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution)
    params, flops = subnet_cost(arch, resolution)  # analytic: no network is built
    if args.json:
        print(json.dumps({"arch": arch.to_json(), "params": params, "flops": flops, "resolution": list(resolution)}))
        return EXIT_OK
    h, w = resolution
    print_rows(
        [
            ("arch", arch.summary()),
            ("arch id", arch.id),
            ("resolution", f"{h}x{w}"),
            ("params", f"{params / 1e6:.3f} M"),
            ("FLOPs", f"{flops / 1e9:.3f} GFLOPs"),
        ]
    )
    return EXIT_OK


def _export_arguments(parser: argparse.ArgumentParser) -> None:
    add_arch_option(parser)
    add_resolution_option(parser)
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="PATH",
        help="output file (.onnx, .xml for OpenVINO IR, or .safetensors)",
    )
    parser.add_argument(
        "--format",
        default=None,
        choices=list(FORMATS.values()),
        help=f"{' or '.join(FORMATS.values())}; default: from the output suffix ({', '.join(FORMATS)})",
    )
    parser.add_argument(
        "--precision",
        default="float32",
        choices=["float32", "int8"],
        help="int8: an OpenVINO IR quantized with NNCF on the deployment recipe's synthetic scenes (default: float32)",
    )
    parser.add_argument(
        "--run-resolution",
        default=None,
        metavar="HxW",
        help="run at HxW inside a graph that takes and returns --resolution (the pair resized down, the disparity "
        "back up): an easnet-search answer's run_resolution",
    )
    add_recalibrate_option(parser)
    add_supernet_option(parser)


@register("export", "extract a sub-network and write it as ONNX, OpenVINO IR or safetensors", _export_arguments)
def _export(args: argparse.Namespace) -> int:
    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution)
    fmt = resolve_format(args.output, args.format)  # fail fast, before any weights are loaded
    recalibrate = non_negative("--recalibrate", args.recalibrate)
    run = parse_resolution_option(args.run_resolution, "--run-resolution") if args.run_resolution else None
    if args.precision != "float32" and fmt != "openvino":  # before the supernet is loaded
        raise ValueError(f"--precision {args.precision} is an OpenVINO IR precision; {fmt} files are float32")
    sub = load_supernet(args.supernet).extract(arch, recalibrate).eval().running_at(run)
    written = export_subnet(sub, args.output, fmt, resolution, args.verbose > 0, args.precision)
    h, w = resolution
    detail = arch.summary() if fmt == "safetensors" else f"{arch.summary()}, fixed input 1x3x{h}x{w} per image"
    detail += ", int8" if args.precision == "int8" else ""
    detail += f", run at {run[0]}x{run[1]} inside" if run is not None and run != resolution else ""
    print(f"wrote {' and '.join(str(p) for p in written)} ({fmt}, {detail})")
    return EXIT_OK


def _eval_arguments(parser: argparse.ArgumentParser) -> None:
    add_arch_option(parser, default="L")
    add_supernet_option(parser)
    parser.add_argument(
        "--data",
        default=EVAL_DATA,
        help="synthetic (the fixed synthetic validation set; default), synthetic-detail (its Scene Flow-like "
        "twin: thin structures, textureless layers), sceneflow-sample[:<folder>] (the real "
        "Scene Flow pair, found through EASNET_SAMPLE_DIR or ../shared), real-pairs[:<folder>] (the real pairs with "
        "ground truth, found through EASNET_REAL_PAIRS or ../shared/data/real-pairs: per pair and per dataset, and "
        "--arch may also be a .onnx, OpenVINO .xml or .safetensors file) or <name>:<root> (sceneflow, kitti2012, "
        "kitti2015, sintel, folder)",
    )
    add_resolution_option(
        parser, None, "run the network at HxW (scores stay at the ground truth's resolution, disparities rescaled)"
    )
    parser.add_argument("--limit", type=int, default=None, help="evaluate at most N pairs")
    parser.add_argument("--synthetic-pairs", type=int, default=16, help="size of the synthetic validation set")
    parser.add_argument(
        "--baseline",
        action="append",
        default=[],
        metavar="NAME",
        help="with --data real-pairs: also run a classical matcher on each pair: sgbm (OpenCV StereoSGBM with the "
        "real-pairs README's settings; needs the optional extra: pip install 'easnet-search[sgbm]')",
    )
    parser.add_argument(
        "--save-vis",
        default=None,
        metavar="DIR",
        help="with --data real-pairs: write DIR/<pair>.png (left image, ground truth, prediction, error map)",
    )
    add_recalibrate_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _eval_dataset(spec: str, synthetic_pairs: int) -> Any:
    from easnet_search.data import make_dataset
    from easnet_search.evaluate import VALIDATION_SETS

    return VALIDATION_SETS[spec](synthetic_pairs) if spec in VALIDATION_SETS else make_dataset(spec)


def _eval_real_pairs(args: argparse.Namespace, folder: str | None) -> int:
    """``easnet eval --data real-pairs[:DIR]``: per pair and per dataset, beside ``--baseline``s."""
    from easnet_search.real_eval import evaluate_real_pairs
    from easnet_search.real_report import format_report

    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    recalibrate = non_negative("--recalibrate", args.recalibrate)
    if args.limit is not None and args.limit < 1:
        raise ValueError(f"--limit must be >= 1, got {args.limit}")
    report = evaluate_real_pairs(
        args.arch,
        folder or None,
        resolution,
        baselines=args.baseline,
        supernet=lambda: load_supernet(args.supernet),
        recalibrate=recalibrate,
        limit=args.limit,
        vis_dir=args.save_vis,
    )
    if args.json:
        print(json.dumps({**report.to_json(), "data": args.data}))
    else:
        print(format_report(report))
    if args.save_vis:
        print(f"wrote {len({r.pair for r in report.pairs})} pictures to {args.save_vis}", file=sys.stderr)
    return EXIT_OK


#: dataset spec name -> its own evaluation (the others: one pixel-weighted row, ``evaluate``)
EVALUATIONS = {"real-pairs": _eval_real_pairs}


@register("eval", "EPE, D1 and bad-1/2/3 of a sub-network on a dataset", _eval_arguments)
def _eval(args: argparse.Namespace) -> int:
    from easnet_search.evaluate import evaluate

    name, _, rest = args.data.partition(":")
    special = EVALUATIONS.get(name.strip().lower())
    if special is not None:
        return special(args, rest)
    if args.baseline or args.save_vis:
        raise ValueError(f"--baseline and --save-vis are for --data real-pairs, not {args.data!r}")
    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    recalibrate = non_negative("--recalibrate", args.recalibrate)
    dataset = _eval_dataset(args.data, args.synthetic_pairs)
    sub = load_supernet(args.supernet).extract(arch, recalibrate).eval()
    result = evaluate(sub, (dataset[i] for i in range(len(dataset))), resolution, args.limit)
    out = {**result.to_json(), "data": args.data}
    if args.json:
        print(json.dumps(out))
        return EXIT_OK
    m = result.metrics
    print(f"{arch.summary()} on {args.data} ({int(m['pairs'])} pairs, resolution {args.resolution or 'native'})")
    print(
        f"  EPE {m['epe']:.3f} px  D1 {m['d1']:.2f} %  bad-1 {m['bad1']:.2f} %  bad-2 {m['bad2']:.2f} %  "
        f"bad-3 {m['bad3']:.2f} %  {result.seconds_per_pair:.3f} s/pair"
    )
    return EXIT_OK


def _predict_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--left", required=True, help="left image (PNG/JPEG)")
    parser.add_argument("--right", required=True, help="right image, same size")
    add_arch_option(parser, default="L")
    add_supernet_option(parser)
    add_resolution_option(parser, None, "run the network at HxW (output at the image's size)")
    parser.add_argument("-o", "--output", required=True, help="colour-mapped disparity PNG to write")
    parser.add_argument("--pfm", default=None, help="also write the raw disparity as PFM")
    add_recalibrate_option(parser)


@register("predict", "disparity of one stereo pair, as a colour-mapped PNG (and PFM)", _predict_arguments)
def _predict(args: argparse.Namespace) -> int:
    import torch

    from easnet_search import normalize_image
    from easnet_search.data import read_image, write_pfm
    from easnet_search.evaluate import predict_disparity
    from easnet_search.visualize import save_disparity_png

    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    recalibrate = non_negative("--recalibrate", args.recalibrate)
    left = torch.from_numpy(read_image(args.left)).unsqueeze(0)
    right = torch.from_numpy(read_image(args.right)).unsqueeze(0)
    if left.shape != right.shape:
        raise ValueError(
            f"--left is {tuple(left.shape[-2:])} but --right is {tuple(right.shape[-2:])}; sizes must match"
        )
    sub = load_supernet(args.supernet).extract(arch, recalibrate).eval()
    disp = predict_disparity(sub, normalize_image(left), normalize_image(right), resolution)[0].numpy()
    save_disparity_png(args.output, disp)
    print(f"wrote {args.output}")
    if args.pfm:
        write_pfm(args.pfm, disp)
        print(f"wrote {args.pfm}")
    return EXIT_OK
