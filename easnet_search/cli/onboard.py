"""``easnet onboard``: this machine's latency tables (few-shot transfer, validated), or with ``--quick`` one
table's calibration refitted here; ``--upload`` hands the tables to a running ``easnet serve``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from easnet_search.cli.core import EXIT_FAILURE, EXIT_OK, register
from easnet_search.cli.options import (
    add_device_option,
    add_resolution_option,
    add_supernet_option,
    load_supernet,
    parse_resolution_option,
    tqdm_phases,
)


def _onboard_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o",
        "--output",
        default=None,
        metavar="DIR",
        help="folder for this machine's tables and fronts (then EASNET_TABLES_DIR=DIR makes them the default); "
        "with --quick: the recalibrated table's file",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="refit one table's calibration here instead (--device; L, M, S and the extremes, about a minute)",
    )
    add_device_option(parser)
    add_resolution_option(parser, None, "--quick with --device a family or device: its table at HxW")
    parser.add_argument(
        "--dtype",
        action="append",
        default=None,
        choices=("float32", "bfloat16", "int8"),
        help="precisions to onboard (repeatable; default: bfloat16 where the CPU has bf16 hardware, else float32, "
        "and int8 where it has VNNI or AMX)",
    )
    parser.add_argument(
        "--repetitions",
        type=int,
        default=None,
        help="timed runs per sub-network, one per interleaved round (5; --quick: 3)",
    )
    parser.add_argument(
        "--no-fronts", action="store_true", help="skip the Pareto fronts (searches then run per budget)"
    )
    parser.add_argument("--upload", default=None, metavar="URL", help="send the tables to the easnet serve at URL")
    parser.add_argument("--token", default=None, help="the service's upload token (EASNET_API_TOKEN there)")
    add_supernet_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


@register(
    "onboard",
    "build this machine's latency tables in minutes (few-shot transfer, validated), or refit one (--quick)",
    _onboard_arguments,
)
def _onboard(args: argparse.Namespace) -> int:
    if args.repetitions is not None and args.repetitions < 1:
        raise ValueError(f"--repetitions must be >= 1, got {args.repetitions}")
    if args.upload is not None and not args.token:
        raise ValueError("--upload needs --token (the service's EASNET_API_TOKEN)")
    if args.quick:
        return _quick(args)
    if args.device is not None or args.resolution is not None:
        raise ValueError("--device and --resolution belong to --quick; onboarding builds every run resolution")
    if args.output is None:
        raise ValueError("easnet onboard needs -o DIR (the folder for this machine's tables)")
    from easnet_search.latency import machine
    from easnet_search.latency.onboard import OnboardingFailed, OnboardPlan, onboard, precisions_for

    key = machine.this_machine("openvino")
    dtypes = tuple(dict.fromkeys(args.dtype)) if args.dtype else precisions_for(key)
    plan = OnboardPlan(dtypes=dtypes, **({"repetitions": args.repetitions} if args.repetitions else {}))
    print(f"onboarding {key.describe()}: {', '.join(dtypes)} at 270x480, 360x640, 540x960", file=sys.stderr)
    try:
        result = onboard(args.output, load_supernet(args.supernet), plan, tqdm_phases(), fronts=not args.no_fronts)
    except OnboardingFailed as exc:
        failed = exc.result
        v = failed.validation
        # a sub-network's own runs, or the machine's level between rounds, moving past the bar: the machine is off
        noisy = failed.spread_pct > 10 or failed.drift_pct > 20
        why = (
            "this machine is too noisy now: run again when nothing else runs, after deleting "
            f"{failed.folder / '.onboard-state'} (its measurements are reused otherwise)"
            if noisy
            else "the transfer does not fit this machine: `easnet profile` measures its tables in full (about "
            "15 minutes each)"
        )
        print(
            f"error: the transferred tables do not hold here: {100 * v['within_10pct']:.0f} % of {v['n']} held-out "
            f"sub-networks within +/-10 % (bar 90 %), MAPE {v['mape']:.1f} %, worst {v['max_abs_pct']:.0f} %; "
            f"the runs of one sub-network spread {failed.spread_pct:.0f} % (slowest vs fastest) and the machine's "
            f"level moved {failed.drift_pct:.0f} % between rounds. Nothing was "
            f"written as a table (see {failed.folder / 'rejected'}); {why}",
            file=sys.stderr,
        )
        if args.json:
            print(json.dumps(failed.to_json()))
        return EXIT_FAILURE
    uploaded = _upload(args, result.folder, result.tables) if args.upload else []
    if args.json:
        print(json.dumps({**result.to_json(), "uploaded": uploaded}))
        return EXIT_OK
    v = result.validation
    print(
        f"wrote {len(result.tables)} tables to {result.folder} in {result.seconds:.0f} s ({result.measured} "
        f"sub-networks measured, {result.resumed} of them resumed): {100 * v['within_10pct']:.0f} % of {v['n']} "
        f"held-out sub-networks within +/-10 %, MAPE {v['mape']:.1f} %"
    )
    for name in result.tables:
        t = result.per_table[name]
        print(f"  {name}: {100 * t['within_10pct']:.0f} % of {t['n']} within +/-10 %, MAPE {t['mape']:.1f} %")
    print(f"make them this machine's default: export EASNET_TABLES_DIR={result.folder}")
    for name in uploaded:
        print(f"uploaded {name} to {args.upload}")
    return EXIT_OK


def _upload(args: argparse.Namespace, folder: Path, names: list[str]) -> list[str]:
    """POST each table to the service's table upload (replacing an earlier one of the same name)."""
    import urllib.error
    import urllib.request

    sent = []
    for name in names:
        url = f"{args.upload.rstrip('/')}/devices/{name}/latency-table?replace=true"
        body = (folder / f"{name}.json").read_bytes()
        request = urllib.request.Request(
            url,
            data=body,
            method="POST",
            headers={"Authorization": f"Bearer {args.token}", "Content-Type": "application/json"},
        )
        try:
            with urllib.request.urlopen(request, timeout=60) as response:  # noqa: S310 - the user's own URL
                response.read()
        except urllib.error.HTTPError as exc:
            detail = exc.read().decode(errors="replace")[:300]
            raise ValueError(f"the service at {args.upload} refused {name}: HTTP {exc.code}: {detail}") from None
        except (urllib.error.URLError, OSError) as exc:
            raise OSError(f"cannot reach the service at {args.upload}: {exc}") from None
        sent.append(name)
    return sent


def _quick(args: argparse.Namespace) -> int:
    """Refit one table's calibration on this machine (what ``easnet calibrate`` did)."""
    from easnet_search.latency import TableCatalog
    from easnet_search.latency.calibrate import calibrate_table
    from easnet_search.latency.folders import calibrate_hint, shipped_dir, user_tables_dir

    if args.device is None:
        raise ValueError("--quick needs --device (the table to refit)")
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    entry = TableCatalog().resolve(args.device, resolution)
    packaged = entry.path is None or entry.path.resolve().is_relative_to(shipped_dir().resolve())
    if args.output is not None:
        output = Path(args.output)
    elif not packaged:
        assert entry.path is not None
        output = entry.path
    elif (own := user_tables_dir()) is not None:  # a shipped table: its copy shadows it from the user's folder
        output = own / f"{entry.name}.json"
    else:
        raise ValueError(
            f"{entry.name} is shipped with easnet and is not rewritten; give -o PATH.json, or write the copy "
            f"where it shadows the shipped one: {calibrate_hint(entry.name)}"
        )
    if output.suffix != ".json":
        raise ValueError(f"--output {str(output)!r} must be a .json file (the table's name is its stem)")
    report = calibrate_table(entry.table, load_supernet(args.supernet), repetitions=args.repetitions or 3)
    report.table.save(output)
    figures = report.figures()
    if args.json:
        print(json.dumps({"table": entry.name, "output": str(output), **figures}))
        return EXIT_OK
    before, after = figures["before"], figures["after"]
    print(
        f"calibrated {entry.name} on {len(report.archs)} sub-networks in {figures['seconds']:.0f} s -> {output}\n"
        f"  before: {100 * before['within_10pct']:.0f} % within +/-10 %, MAPE {before['mape']:.1f} %\n"
        f"  after:  {100 * after['within_10pct']:.0f} % within +/-10 %, MAPE {after['mape']:.1f} % (on the same "
        "measurements)"
    )
    return EXIT_OK
