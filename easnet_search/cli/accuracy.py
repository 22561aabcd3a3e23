"""The accuracy predictor's commands: ``easnet accuracy-dataset`` (its measured rows) and ``accuracy-predictor``."""

from __future__ import annotations

import argparse
import json

from easnet_search.cli.core import EXIT_OK, add_verbose_option, register
from easnet_search.cli.options import (
    add_recalibrate_option,
    add_supernet_option,
    non_negative,
    parse_resolution_option,
)


# easnet accuracy-dataset ---------------------------------------------------------------------------
def _accuracy_dataset_arguments(parser: argparse.ArgumentParser) -> None:
    add_supernet_option(parser)
    # the defaults reproduce the shipped dataset: AccuracyConfig's (a test keeps them equal; literals here, since
    # building the parser must not import torch)
    parser.add_argument("--n", type=int, default=400, help="sub-networks in the dataset (default: 400, as shipped)")
    parser.add_argument(
        "-o",
        "--output",
        default=None,
        help="CSV to write (resumed; default: easnet_search/data/accuracy.csv, or accuracy_real_pairs.csv for a "
        "real-pairs target)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random sub-networks (default: 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per worker (default: 1)")
    parser.add_argument(
        "--val-pairs", type=int, default=0, help="synthetic validation scenes per sub-network (default: 0)"
    )
    parser.add_argument(
        "--resolution", default="288x576", help="resolution the sub-networks run at (default: 288x576, native)"
    )
    add_recalibrate_option(parser, default=8)
    parser.add_argument(
        "--val-set",
        default="synthetic-detail",
        choices=("synthetic", "synthetic-detail"),
        help="the fixed validation set that scores each sub-network (default: synthetic-detail)",
    )
    parser.add_argument(
        "--target",
        default="real-pair",
        help="what a row's epe is (easnet_search.search.accuracy_target.TARGETS): real-pair (default, needs the "
        "Scene Flow sample pair), synthetic-detail-4 (synthetic scenes only) or real-pairs (every pair of the "
        "real-pairs folder at 270x480, 360x640 and 540x960; also gives real-pairs-bad3 and real-pairs-d1)",
    )
    parser.add_argument(
        "--real-pairs",
        default=None,
        metavar="DIR",
        help="the real-pairs folder of a real-pairs target (default: $EASNET_REAL_PAIRS or ../shared/data/real-pairs)",
    )
    parser.add_argument(
        "--real-pair",
        default=None,
        metavar="DIR",
        help="folder of the real pair (left.png, right.png, disp.pfm); default: $EASNET_SAMPLE_DIR or "
        "../shared/data/sceneflow-sample beside the repository",
    )
    parser.add_argument(
        "--add-resolution",
        default=None,
        metavar="HxW",
        help="instead of new rows: add the real pair's terms at this run resolution to the first --n rows of "
        "--output (e.g. 360x640), so that the predictor also learns it",
    )
    parser.add_argument("--no-progress", action="store_true")


@register(
    "accuracy-dataset",
    "measure the EPE of sampled sub-networks (the accuracy predictor's data)",
    _accuracy_dataset_arguments,
)
def _accuracy_dataset(args: argparse.Namespace) -> int:
    from easnet_search.search.accuracy_dataset import AccuracyConfig, build_accuracy_dataset
    from easnet_search.search.accuracy_target import get_target

    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        def progress(rows, total):  # noqa: ANN001, ANN202 - tqdm adapter
            return tqdm(rows, total=total, desc="accuracy-dataset", unit="subnet")

    if get_target(args.target).part == "pairs":
        return _real_pairs_dataset(args, progress)
    args.output = args.output or "easnet_search/data/accuracy.csv"

    config = AccuracyConfig(
        val_pairs=args.val_pairs,
        resolution=parse_resolution_option(args.resolution),
        recalibrate=args.recalibrate,
        threads=args.threads,
        val_set=args.val_set,
        target=args.target,
        real_pair=args.real_pair,
    )
    if args.add_resolution is not None:
        from easnet_search.search.accuracy_dataset import add_run_resolution

        res = parse_resolution_option(args.add_resolution)
        rows = add_run_resolution(args.output, res, args.n, args.supernet, config, args.workers, progress)
        print(
            f"{args.output}: {len(rows)} sub-networks, the first {min(args.n, len(rows))} also run at {args.add_resolution}"
        )
        return EXIT_OK
    rows = build_accuracy_dataset(args.output, args.n, args.supernet, args.seed, config, args.workers, progress)
    print(f"{args.output}: {len(rows)} sub-networks")
    return EXIT_OK


def _real_pairs_dataset(args: argparse.Namespace, progress) -> int:  # noqa: ANN001 - the tqdm adapter above
    """``easnet accuracy-dataset --target real-pairs``: the designed sample measured on the real pairs."""
    from easnet_search.search.real_dataset import RealPairsConfig, build_real_pairs_dataset

    if args.add_resolution is not None:
        raise ValueError("--add-resolution is for the Scene Flow sample's rows; real-pairs rows hold every resolution")
    config = RealPairsConfig(recalibrate=args.recalibrate, threads=args.threads, pairs_dir=args.real_pairs)
    output = args.output or "easnet_search/data/accuracy_real_pairs.csv"
    rows = build_real_pairs_dataset(output, args.n, args.supernet, args.seed, config, args.workers, progress)
    print(f"{output}: {len(rows)} sub-networks measured on the real pairs")
    return EXIT_OK


# easnet accuracy-predictor fit ---------------------------------------------------------------------
def _accuracy_predictor_arguments(parser: argparse.ArgumentParser) -> None:
    from easnet_search.search.predictor import CANDIDATE_NAMES, DEFAULT_DATA, DEFAULT_PATH

    actions = parser.add_subparsers(dest="predictor_action", metavar="ACTION", required=True)
    fit = actions.add_parser(
        "fit", help="fit the predictor on an accuracy CSV", description="fit the predictor on an accuracy CSV"
    )
    add_verbose_option(fit, default=argparse.SUPPRESS)
    fit.add_argument("--data", default=str(DEFAULT_DATA), help=f"accuracy CSV (default: {DEFAULT_DATA})")
    fit.add_argument(
        "-o", "--output", default=str(DEFAULT_PATH), help=f"predictor JSON to write (default: {DEFAULT_PATH})"
    )
    fit.add_argument("--seed", type=int, default=0, help="held-out split, CV folds and model seeds (default 0)")
    fit.add_argument(
        "--models",
        default=None,
        help=f"comma-separated candidates to compare (default: all of {','.join(CANDIDATE_NAMES)})",
    )
    fit.add_argument(
        "--target",
        default=None,
        help="recompute each row's target from its terms (easnet_search.search.accuracy_target.TARGETS); "
        "default: the CSV's own",
    )
    fit.add_argument(
        "--correct",
        default=None,
        metavar="PREDICTOR",
        help="instead of fitting a model: correct PREDICTOR (a file, or 'shipped') to the CSV's target by its "
        "run-resolution and refinement levels (search.predictor.corrected; for the few real-pairs rows)",
    )
    fit.add_argument("--json", action="store_true", help="print the report as one JSON object")
    loso = actions.add_parser(
        "loso",
        help="leave-one-scene-out validation on the real-pairs dataset",
        description="for each real pair: fit on the other pairs' mean error, rank the sub-networks on it (Kendall "
        "tau per run resolution), beside FLOPs and the --predictor file",
    )
    add_verbose_option(loso, default=argparse.SUPPRESS)
    loso.add_argument(
        "--data",
        default="easnet_search/data/accuracy_real_pairs.csv",
        help="real-pairs accuracy CSV (default: shipped)",
    )
    loso.add_argument(
        "--objective", choices=("epe", "bad3", "d1"), default="epe", help="the error ranked (default epe)"
    )
    loso.add_argument(
        "--model",
        default="kernel_ridge",
        choices=(*CANDIDATE_NAMES, "corrected"),
        help="the model kind fitted (corrected: the --predictor with its run-resolution and refinement terms refitted)",
    )
    loso.add_argument("--folds", type=int, default=5, help="folds over the sub-networks (default 5)")
    loso.add_argument("--predictor", default=None, help="a predictor file to rank with too (default: the shipped one)")
    loso.add_argument("--json", action="store_true", help="print the report as one JSON object")


def _loso(args: argparse.Namespace) -> int:
    from easnet_search.search.predictor import AccuracyPredictor, read_accuracy_csv
    from easnet_search.search.predictor.loso import leave_one_scene_out

    predictor = AccuracyPredictor.open(args.predictor)

    def fixed(archs, res):  # noqa: ANN001, ANN202 - the predictor at the run resolution
        return predictor.at(res).predict(archs) if predictor.conditioned else predictor.predict(archs)

    report = leave_one_scene_out(
        read_accuracy_csv(args.data),
        args.objective,
        args.model,
        non_negative("--folds", args.folds),
        fixed=fixed,
        base=predictor,
    )
    if args.json:
        print(json.dumps({**report.to_json(), "data": args.data, "predictor": args.predictor or "shipped"}))
        return EXIT_OK
    print(f"leave-one-scene-out, {report.rows} sub-networks, {report.folds} folds, {args.objective}, {args.model}")
    print("Kendall tau on the held-out pair (mean over run resolutions): model | FLOPs | predictor | others' mean")
    for p in report.pairs:
        row = [sum(d.values()) / len(d) for d in (p.tau, p.flops_tau, p.fixed_tau, p.others_tau)]
        print(f"  {p.pair:40s} " + " | ".join(f"{v:+.2f}" for v in row))
    means = [report.mean(k) for k in ("tau", "flops_tau", "fixed_tau", "others_tau")]
    print(f"  {'mean':40s} " + " | ".join(f"{v:+.2f}" for v in means))
    return EXIT_OK


@register("accuracy-predictor", "fit the accuracy predictor the search uses", _accuracy_predictor_arguments)
def _accuracy_predictor(args: argparse.Namespace) -> int:
    from easnet_search.search.predictor import fit

    if args.predictor_action == "loso":
        return _loso(args)

    if args.correct is not None:
        return _correct(args)
    models = [m.strip() for m in args.models.split(",") if m.strip()] if args.models is not None else None
    predictor, report = fit(args.data, seed=non_negative("--seed", args.seed), models=models, target=args.target)
    predictor.save(args.output)
    if args.json:
        print(json.dumps({**report.to_json(), "output": args.output}))
    else:
        print(report.summary())
        print(f"wrote {args.output}")
    return EXIT_OK


def _correct(args: argparse.Namespace) -> int:
    from easnet_search.search.predictor import AccuracyPredictor, fit_correction, read_accuracy_csv
    from easnet_search.search.predictor.fitting import retarget

    data = read_accuracy_csv(args.data)
    if args.target is not None and args.target != data.target:
        data = retarget(data, args.target)
    base = AccuracyPredictor.open(None if args.correct == "shipped" else args.correct)
    predictor = fit_correction(base, data)
    predictor.save(args.output)
    out = {"output": args.output, "base": args.correct, "target": data.target, "rows": len(data.archs),
           "coef": predictor.model.to_json()["coef"]}  # fmt: skip
    print(json.dumps(out) if args.json else f"wrote {args.output}: {args.correct} corrected to {data.target} "
          f"on {len(data.archs)} rows")  # fmt: skip
    return EXIT_OK
