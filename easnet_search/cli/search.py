"""The search side: ``easnet-search`` (its own program) and ``easnet front``."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from easnet_search import __version__
from easnet_search.cli.core import EXIT_OK, add_verbose_option, register, run_program
from easnet_search.cli.options import (
    add_device_option,
    add_objective_option,
    add_predictor_option,
    add_recalibrate_option,
    add_supernet_option,
    check_suffix,
    export_subnet,
    load_predictor,
    load_supernet,
    non_negative,
    parse_resolution_option,
    print_rows,
)

if TYPE_CHECKING:
    from easnet_search.latency.entry import Table
    from easnet_search.latency.fingerprint import MachineCheck

SEARCH_PROG = "easnet-search"


# easnet-search -------------------------------------------------------------------------------------
def _front_arguments(parser: argparse.ArgumentParser) -> None:
    add_device_option(parser)
    parser.add_argument("--resolution", default=None, help="with --device a family or device: its table at HxW")
    parser.add_argument(
        "--method",
        default="union",
        choices=("union", "evolution-sweep", "nsga2"),
        help="union (default: the evolution swept over 48 budgets with 3 seeds, and NSGA-II when pymoo is "
        "installed; about a minute), evolution-sweep (one seed, 24 budgets) or nsga2 (pymoo alone)",
    )
    parser.add_argument(
        "--budgets", type=int, default=None, help="union and evolution-sweep: budgets swept over (default 48 and 24)"
    )
    parser.add_argument("-o", "--output-dir", default=None, help="fronts folder (default: the user's front cache)")
    add_predictor_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


@register(
    "front", "build and store a table's Pareto front, so easnet-search answers budgets by lookup", _front_arguments
)
def _front(args: argparse.Namespace) -> int:
    from pathlib import Path

    from easnet_search.latency import TableCatalog
    from easnet_search.search.front import FRONT_METHODS
    from easnet_search.search.front_store import save_front
    from easnet_search.search.predictor import AccuracyPredictor

    if args.budgets is not None and (args.budgets < 1 or args.method == "nsga2"):
        raise ValueError(
            f"--budgets takes a count >= 1 and applies to --method evolution-sweep and union, got {args.budgets}"
        )
    options = {"budgets": args.budgets} if args.budgets is not None else {}
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    table = TableCatalog().resolve(args.device, resolution).table
    # a front belongs to a (table, predictor) pair: no supernet to check it against here
    front = FRONT_METHODS[args.method](table, AccuracyPredictor.open(args.predictor), **options)
    path = save_front(front, Path(args.output_dir) if args.output_dir else None)
    out = {"table": table.name, "points": len(front.points), "seconds": round(front.seconds, 1), "path": str(path)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"wrote {path}: {len(front.points)} sub-networks on the front of {table.name} ({front.seconds:.1f} s)")
    return EXIT_OK


def _budget_option(text: str) -> float:
    """``--budget`` in ms; a bad value is an argparse usage error naming the accepted forms."""
    from easnet_search.search.budget import parse_budget

    try:
        return parse_budget(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_search_parser() -> argparse.ArgumentParser:
    """The ``easnet-search`` parser."""
    parser = argparse.ArgumentParser(
        prog=SEARCH_PROG,
        description="the EASNet sub-network of lowest predicted error whose predicted latency on a device fits a budget",
    )
    parser.add_argument("--version", action="version", version=f"{SEARCH_PROG} {__version__}")
    add_verbose_option(parser)
    parser.add_argument(
        "--budget",
        type=_budget_option,
        default=None,
        metavar="LATENCY",
        help="latency budget: 100ms, 12.5ms, 0.1s or 100 (ms)",
    )
    add_device_option(parser)
    parser.add_argument(
        "--resolution",
        default=None,
        metavar="HxW",
        help="the camera's resolution: of the pair you run on and of the disparity you get back (default "
        "540x960); the search chooses the run resolution among the device's tables at or below it, and the "
        "exported network resizes inside",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--export", default=None, metavar="SUB.onnx", help="write the chosen sub-network as ONNX")
    parser.add_argument(
        "--export-openvino",
        default=None,
        metavar="SUB.xml",
        help="write the chosen sub-network as OpenVINO IR (SUB.xml + SUB.bin)",
    )
    parser.add_argument(
        "--save-weights",
        default=None,
        metavar="SUB.safetensors",
        help="write the chosen sub-network's weights (+ .json)",
    )
    parser.add_argument("--plot", default=None, metavar="PARETO.png", help="write the Pareto front as a PNG")
    parser.add_argument("--seed", type=int, default=0, help="search seed (default 0)")
    parser.add_argument(
        "--min-refinement",
        type=int,
        default=0,
        choices=(0, 1, 2),
        help="run at least this many refinement stages (2: always the full-resolution refinement; default 0)",
    )
    parser.add_argument(
        "--max-disparity",
        type=float,
        default=None,
        metavar="PX",
        help="the camera's largest disparity (px at --resolution): warn when the answer cannot resolve it (192 px "
        "at its run resolution, scaled to the camera's width)",
    )
    parser.add_argument(
        "--refine",
        action="store_true",
        help="search this budget (an evolutionary search, ~0.5 s) instead of looking it up on the stored Pareto front",
    )
    parser.add_argument(
        "--no-machine-check",
        action="store_true",
        help="skip the sub-second check of how far this machine is from the table's measurements",
    )
    parser.add_argument(
        "--adjust-to-machine",
        action="store_true",
        help="time EASNet-M and -S end to end here first (4-40 s) and scale the table's predictions by how "
        "much faster or slower this machine runs them now",
    )
    parser.add_argument("--list-devices", action="store_true", help="list the latency tables and exit")
    add_supernet_option(parser)
    add_predictor_option(parser)
    add_objective_option(parser)
    add_recalibrate_option(parser)
    parser.set_defaults(_run=_search)
    return parser


def _machine_check(table: Table) -> MachineCheck | None:
    """The machine check of a CPU table profiled on this CPU model (None for other devices and machines)."""
    from easnet_search.latency.fingerprint import check_machine
    from easnet_search.latency.machine import measurable_here

    return check_machine(table) if measurable_here(table.meta) else None


def _list_devices(as_json: bool) -> int:
    """Print every latency table with its resolution, latency range and validation figures."""
    from easnet_search.latency import TableCatalog
    from easnet_search.latency.family import camera_offers

    catalog = TableCatalog()
    tables = [t.describe() for t in catalog.tables()]
    offers = camera_offers(catalog.entries())
    if as_json:
        print(json.dumps({"devices": tables, "families": offers}))
        return EXIT_OK
    if not tables:
        print("no latency tables found (profile one with `easnet profile`)")
        return EXIT_OK
    for d in tables:
        lo, hi = d["latency_range_ms"]
        v = d["validation"]
        valid = (
            "not validated"
            if v is None
            else f"validation n={v['n']:g}: {100 * v['within_10pct']:.0f}% within 10%, MAPE {v['mape']:.1f}%, "
            f"Kendall tau {v['kendall_tau']:.2f}"
        )
        print(f"{d['name']}  {d['device_model']} {d['backend']} {d['dtype']} {d['resolution']}  ")
        print(f"    latency {lo:.2f} .. {hi:.2f} ms; {valid}")
    print("\nbudgets answered per family (--device) and camera (--resolution), over the run resolutions:")
    for o in offers:
        runs = ", ".join(
            r["run_resolution"] + (f" (+{r['resize_ms']:.1f} ms resize)" if r["resize_ms"] else "") for r in o["runs"]
        )
        print(f"  {o['family']} --resolution {o['camera']}: from {o['fastest_ms']:.1f} ms; runs at {runs}")
    return EXIT_OK


#: objective -> (its name, its unit) as the answer prints them
_ERRORS = {"epe": ("EPE", "px"), "bad3": ("bad-3", "%"), "d1": ("D1", "%")}


def _search(args: argparse.Namespace) -> int:
    """Run ``easnet-search``."""
    from easnet_search.latency.family import TableFamily
    from easnet_search.latency.level import measure_level
    from easnet_search.search.find import subnet_for
    from easnet_search.stereo import format_resolution

    if args.list_devices:
        return _list_devices(args.json)
    if args.max_disparity is not None and not args.max_disparity > 0:
        raise ValueError(f"--max-disparity takes the camera's largest disparity in px (> 0), got {args.max_disparity}")
    if args.budget is None:
        raise ValueError("--budget is required (e.g. --budget 100ms), unless --list-devices is given")
    non_negative("--seed", args.seed)
    non_negative("--recalibrate", args.recalibrate)
    check_suffix("--export", args.export, ".onnx")
    check_suffix("--export-openvino", args.export_openvino, ".xml")
    check_suffix("--save-weights", args.save_weights, ".safetensors")
    check_suffix("--plot", args.plot, ".png")
    camera = parse_resolution_option(args.resolution) if args.resolution else None
    # before anything slow: a mismatch is an input error
    predictor = load_predictor(args.predictor, args.supernet, args.objective)
    writes = ((args.export, "onnx"), (args.export_openvino, "openvino"), (args.save_weights, "safetensors"))
    needs_net = args.adjust_to_machine or any(path for path, _ in writes)
    net = load_supernet(args.supernet) if needs_net else None  # fail before searching
    level = None

    def adjust(family: TableFamily) -> TableFamily:
        nonlocal level
        if args.adjust_to_machine:  # the stored front still answers: a level scales the calibration, not the entries
            level = measure_level(family.top.table, net)  # one backend: one level for every run resolution
            # said before the search, so that a budget nothing fits is read against the adjusted predictions
            print(f"predictions scaled by {level.ratio:.2f}: {level.message()}", file=sys.stderr)
            family = family.mapped(level.apply)
        return family

    # the stored front answers in microseconds; a restriction, a plot or --refine needs the per-budget search
    choice, result, family = subnet_for(
        args.device, args.budget, camera, adjust=adjust, predictor=predictor, objective=args.objective, seed=args.seed,
        min_refinement=args.min_refinement, refine=args.refine or bool(args.plot),
    )  # fmt: skip
    table = next(e.table for e in family.entries if e.name == choice.table_name)
    if result is None:
        how = "looked up on the stored Pareto fronts (--refine searches this budget)"
    else:
        how = f"{result.evaluations} sub-networks scored, {len(result.pareto)} on the Pareto front"
    note = sys.stderr if args.json else sys.stdout  # with --json, stdout holds the JSON object only
    from easnet_search.latency.machine import mismatch_warning

    elsewhere = mismatch_warning(table.name, table.meta)  # whose latency it is, said before anything else
    if elsewhere is not None:
        print(elsewhere, file=sys.stderr)
    if args.max_disparity is not None and args.max_disparity > choice.max_disparity_px:
        print(
            f"warning: the camera's disparities up to {args.max_disparity:g} px are beyond what this answer resolves "
            f"({choice.max_disparity_px:g} px at {format_resolution(choice.resolution)}: 192 px at its run resolution "
            f"{format_resolution(choice.run)}); nearer objects come back wrong. A camera resolution whose width is "
            "closer to the run resolution's, or a smaller run resolution (a smaller --budget), resolves more",
            file=sys.stderr,
        )
    machine = level if level is not None else None if args.no_machine_check else _machine_check(table)
    if level is None and machine is not None and machine.off:
        print(f"warning: {machine.message()}", file=sys.stderr)
    if args.json:
        print(json.dumps({**choice.to_json(), **({"level": level.to_json()} if level is not None else {})}))
    else:
        camera, run = format_resolution(choice.resolution), format_resolution(choice.run)
        lowered = "" if run == camera else f" (resized inside from and back to {camera}: {choice.resize_ms:.2f} ms)"
        print_rows(
            [
                ("device", choice.table_name),
                ("camera", camera),
                ("run resolution", run + lowered),
                ("budget", f"{args.budget:g} ms"),
                ("arch", choice.arch.summary()),
                ("arch JSON", json.dumps(choice.arch.to_json())),
                (
                    f"predicted {_ERRORS[choice.objective][0]}",
                    f"{choice.predicted_epe:.3f} {_ERRORS[choice.objective][1]}",
                ),
                ("error scale", choice.epe_unit),
                ("predicted latency", f"{choice.predicted_latency_ms:.2f} ms"),
                ("latency source", choice.latency_source),
                ("params", f"{choice.params / 1e6:.3f} M"),
                ("FLOPs", f"{choice.flops / 1e9:.3f} GFLOPs"),
                ("searched", how),
                # a table without a fingerprint has nothing to say about this machine: no row for it
                *([("machine", machine.message())] if machine is not None and machine.ratio is not None else []),
            ]
        )
    if net is not None and any(path for path, _ in writes):
        from easnet_search.artifacts import table_ir_variant

        variant = table_ir_variant(table.meta)  # the graph the latency was promised for (an int8 table's: int8)
        sub = net.extract(choice.arch, args.recalibrate).eval()
        sub = sub.running_at(choice.run if choice.run != choice.resolution else None)  # camera in, camera out
        for path, fmt in writes:
            if path:
                written = export_subnet(
                    sub, path, fmt, choice.resolution, show_warnings=args.verbose > 0, ir_variant=variant
                )
                fixed = "" if fmt == "safetensors" else " (fixed input 1x3x{}x{} per image)".format(*choice.resolution)
                print(f"wrote {' and '.join(str(p) for p in written)}{fixed}", file=note)
    if args.plot:
        from easnet_search.search.plot import plot_pareto

        title = f"{choice.table_name}: budget {args.budget:g} ms, camera {format_resolution(choice.resolution)}"
        plot_pareto(result, args.plot, table, predictor, title=title)
        print(f"wrote {args.plot}", file=note)
    return EXIT_OK


def search_main(argv: Sequence[str] | None = None) -> int:
    """``easnet-search``: parse ``argv``, search, print the chosen sub-network; 2 on bad input or no fit."""
    return run_program(build_search_parser(), argv)
