"""Command-line interface: ``easnet <command>`` (info, export, ...) and ``easnet-search``.

Commands live in the ``COMMANDS`` registry; a new one is added with ``register`` and a pair of functions::

    def _train_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--epochs", type=int, default=10)

    @register("train", "train the supernet", _train_arguments)
    def _train(args: argparse.Namespace) -> int:
        ...
        return 0

Argument parsing stays in this module: ``run`` functions unpack the namespace and call library code with plain values.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from easnet_search import Arch, EASNet, EASNetSubnet, __version__, normalize_image
from easnet_search.export import export_onnx, parse_resolution
from easnet_search.flops import count_flops
from easnet_search.train.stages import STAGE_ORDER

log = logging.getLogger(__name__)

PROG = "easnet"
SEARCH_PROG = "easnet-search"
EXIT_OK = 0
EXIT_USAGE = 2  # what argparse itself exits with on bad arguments
FORMATS: dict[str, str] = {".onnx": "onnx", ".safetensors": "safetensors"}  # output suffix -> export format
RANDOM_WEIGHTS_WARNING = "no trained supernet available; using random weights"

ArgumentsFn = Callable[[argparse.ArgumentParser], None]
RunFn = Callable[[argparse.Namespace], int]


@dataclass(frozen=True)
class Command:
    """One ``easnet`` subcommand: its help text, how to add its arguments, and how to run it."""

    name: str
    help: str
    add_arguments: ArgumentsFn
    run: RunFn


COMMANDS: dict[str, Command] = {}


def _no_arguments(parser: argparse.ArgumentParser) -> None:
    """Add nothing (for commands without options)."""


def register(name: str, help: str, add_arguments: ArgumentsFn = _no_arguments) -> Callable[[RunFn], RunFn]:
    """Decorator registering ``run`` as subcommand ``name``, with options added by ``add_arguments``."""

    def decorator(run: RunFn) -> RunFn:
        if name in COMMANDS:
            raise ValueError(f"easnet command {name!r} is registered twice")
        COMMANDS[name] = Command(name=name, help=help, add_arguments=add_arguments, run=run)
        return run

    return decorator


# shared helpers ------------------------------------------------------------------------------------
def configure_logging(verbosity: int) -> None:
    """Send log records to stderr: warnings by default, INFO with ``-v``, DEBUG with ``-vv``."""
    level = logging.WARNING if verbosity <= 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    logging.getLogger("easnet_search").setLevel(level)


def load_supernet(weights: str | None) -> EASNet:
    """The supernet from ``weights``, else the pretrained one if available, else random weights (with a warning)."""
    if weights is not None:
        return EASNet.load(weights)
    if hasattr(EASNet, "from_pretrained"):
        try:
            return EASNet.from_pretrained()
        except Exception as exc:  # a missing download or cache must not make `easnet export` unusable
            log.warning("could not load the pretrained supernet: %s", exc)
    log.warning(RANDOM_WEIGHTS_WARNING)
    return EASNet().eval()


def parse_arch(text: str) -> Arch:
    """An ``Arch`` from ``--arch`` text; the ``ValueError`` names the option."""
    try:
        return Arch.parse(text)
    except ValueError as exc:
        raise ValueError(f"--arch: {exc}") from exc


def parse_resolution_option(text: str) -> tuple[int, int]:
    """``(H, W)`` from ``--resolution`` text; the ``ValueError`` names the option."""
    try:
        return parse_resolution(text)
    except ValueError as exc:
        raise ValueError(f"--resolution: {exc}") from exc


def resolve_format(output: str, fmt: str | None) -> str:
    """The export format: ``fmt`` if given (checked against a known suffix), else inferred from ``output``."""
    suffix = Path(output).suffix.lower()
    accepted = ", ".join(FORMATS)
    inferred = FORMATS.get(suffix)
    if fmt is None:
        if inferred is None:
            raise ValueError(
                f"cannot infer the export format from {output!r}: the suffix must be one of {accepted} "
                f"(or pass --format {{{','.join(FORMATS.values())}}})"
            )
        return inferred
    if fmt not in FORMATS.values():
        raise ValueError(f"unknown export format {fmt!r}; accepted formats: {sorted(FORMATS.values())}")
    if inferred is not None and inferred != fmt:
        raise ValueError(f"--format {fmt} disagrees with the output suffix {suffix!r} (which means {inferred})")
    if fmt == "safetensors" and suffix == ".json":
        raise ValueError(f"output {output!r} would be overwritten by its own .json sidecar; use a .safetensors name")
    return fmt


def describe(arch: Arch, resolution: tuple[int, int]) -> dict[str, Any]:
    """``{"arch", "params", "flops", "resolution"}`` of ``arch``: unfused parameters, FLOPs at ``resolution``."""
    sub = EASNet().extract(arch)  # structure only: counts do not depend on the weights
    return {
        "arch": arch.to_json(),
        "params": int(sub.num_params()),
        "flops": int(count_flops(sub, resolution)),
        "resolution": [resolution[0], resolution[1]],
    }


def export_subnet(
    sub: EASNetSubnet, output: str, fmt: str, resolution: tuple[int, int], show_warnings: bool = False
) -> list[Path]:
    """Write ``sub`` as ONNX at ``resolution`` or as safetensors (+ .json sidecar); the paths written."""
    path = Path(output)
    if fmt == "onnx":
        with warnings.catch_warnings():
            if not show_warnings:  # the tracer's constant-shape warnings are expected for a fixed-size export
                warnings.simplefilter("ignore")
            export_onnx(sub, path, resolution)
        return [path]
    sub.save(path)
    return [path, path.with_suffix(".json")]


def _add_arch_option(parser: argparse.ArgumentParser, default: str | None = None) -> None:
    """``--arch``: a preset, a JSON object or a JSON file."""
    parser.add_argument(
        "--arch",
        required=default is None,
        default=default,
        help='sub-network: a preset (L, M, S), a JSON object {"ks": [16], "e": [16], "d": [4], "s": int} '
        "or the path of such a JSON file",
    )


def _add_resolution_option(parser: argparse.ArgumentParser) -> None:
    """``--resolution HxW``."""
    parser.add_argument("--resolution", default="540x960", help="input resolution HxW (default: 540x960)")


def _add_weights_option(parser: argparse.ArgumentParser) -> None:
    """``--weights``: a supernet file written by ``EASNet.save``."""
    parser.add_argument(
        "--weights",
        default=None,
        metavar="PATH",
        help="supernet weights (EASNet.save safetensors file); default: the pretrained supernet if available, "
        "else random weights",
    )


def _add_verbose_option(parser: argparse.ArgumentParser, default: Any = 0) -> None:
    """``-v/--verbose`` (repeatable)."""
    parser.add_argument(
        "-v", "--verbose", action="count", default=default, help="log more to stderr (-v: info, -vv: debug)"
    )


# commands ------------------------------------------------------------------------------------------
def _info_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet info``."""
    _add_arch_option(parser)
    _add_resolution_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


@register("info", "parameter and FLOP counts of a sub-network", _info_arguments)
def _info(args: argparse.Namespace) -> int:
    """Run ``easnet info``."""
    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution)
    info = describe(arch, resolution)
    if args.json:
        print(json.dumps(info))
        return EXIT_OK
    h, w = resolution
    rows = [
        ("arch", arch.summary()),
        ("arch id", arch.id),
        ("resolution", f"{h}x{w}"),
        ("params", f"{info['params'] / 1e6:.3f} M"),
        ("FLOPs", f"{info['flops'] / 1e9:.3f} GFLOPs"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return EXIT_OK


def _export_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet export``."""
    _add_arch_option(parser)
    _add_resolution_option(parser)
    parser.add_argument("-o", "--output", required=True, metavar="PATH", help="output file (.onnx or .safetensors)")
    parser.add_argument(
        "--format",
        default=None,
        choices=list(FORMATS.values()),
        help=f"{' or '.join(FORMATS.values())}; default: from the output suffix ({', '.join(FORMATS)})",
    )
    _add_weights_option(parser)


@register("export", "extract a sub-network and write it as ONNX or safetensors", _export_arguments)
def _export(args: argparse.Namespace) -> int:
    """Run ``easnet export``."""
    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution)
    fmt = resolve_format(args.output, args.format)  # fail fast, before any weights are loaded
    sub = load_supernet(args.weights).extract(arch).eval()
    written = export_subnet(sub, args.output, fmt, resolution, show_warnings=args.verbose > 0)
    h, w = resolution
    detail = f"{arch.summary()} at {h}x{w}" if fmt == "onnx" else arch.summary()
    print(f"wrote {' and '.join(str(p) for p in written)} ({fmt}, {detail})")
    return EXIT_OK


# entry points --------------------------------------------------------------------------------------
def _train_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet train``."""
    parser.add_argument("--out", required=True, help="run folder (checkpoints, stage weights, metrics.jsonl)")
    parser.add_argument(
        "--data", default="synthetic", help="synthetic (default) or <name>:<root>, e.g. sceneflow:/d/sf"
    )
    parser.add_argument("--crop", default="144x288", help="training crop HxW, multiples of 48 (default 144x288)")
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument(
        "--recipe",
        choices=("scaled", "paper"),
        default="scaled",
        help="scaled: --large-steps / --stage-steps with the paper's ratios; paper: the paper's epochs "
        "(64 at 1e-3, then 4 x 25 at 5e-4 halved every 10) with --steps-per-epoch",
    )
    parser.add_argument("--large-steps", type=int, default=1000, help="steps of the full-network stage (scaled)")
    parser.add_argument("--stage-steps", type=int, default=250, help="steps of each shrinking stage (scaled)")
    parser.add_argument("--steps-per-epoch", type=int, default=2216, help="paper recipe: steps per epoch")
    parser.add_argument("--lr-large", type=float, default=1e-3)
    parser.add_argument("--lr-stage", type=float, default=5e-4)
    parser.add_argument(
        "--stages", default=",".join(STAGE_ORDER), help="comma-separated subset of the stages, in order"
    )
    parser.add_argument("--synthetic-max-disp", type=float, default=192.0, help="largest generated disparity (px)")
    parser.add_argument(
        "--synthetic-size",
        default=None,
        help="render synthetic scenes at HxW and take random --crop windows of them (default: render at the crop)",
    )
    parser.add_argument(
        "--synthetic-layers", default="4-12", help="foreground layers per synthetic scene, MIN-MAX (default 4-12)"
    )
    parser.add_argument("--workers", type=int, default=1, help="data-loading worker processes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    parser.add_argument("--fp32", action="store_true", help="train in fp32 (default: bf16 autocast)")
    parser.add_argument("--no-channels-last", action="store_true")
    parser.add_argument("--init", default=None, help="start from these supernet weights (EASNet.save file)")
    parser.add_argument("--checkpoint-every", type=int, default=25)
    parser.add_argument("--log-every", type=int, default=10)
    parser.add_argument("--resume", action="store_true", help="continue from <out>/checkpoint.pt")
    parser.add_argument("--no-progress", action="store_true")


def _parse_range(text: str, option: str) -> tuple[int, int]:
    """``"4-12"`` -> (4, 12); a clear error otherwise."""
    parts = text.split("-")
    try:
        lo, hi = (int(parts[0]), int(parts[1])) if len(parts) == 2 else (int(text), int(text))
    except ValueError:
        raise ValueError(f"{option}: {text!r} is not MIN-MAX with integers (e.g. 4-12)") from None
    if not 0 <= lo <= hi <= 250:
        raise ValueError(f"{option}: {text!r} needs 0 <= MIN <= MAX <= 250")
    return lo, hi


@register("train", "train the supernet with progressive shrinking", _train_arguments)
def _train(args: argparse.Namespace) -> int:
    from easnet_search.train import TrainConfig, paper_stages, scaled_stages, train

    crop = parse_resolution_option(args.crop)
    if crop[0] % 48 or crop[1] % 48:
        raise ValueError(f"--crop: {args.crop} must be a multiple of 48 in both dimensions (e.g. 144x288)")
    synthetic_size = parse_resolution_option(args.synthetic_size) if args.synthetic_size else None
    layers = _parse_range(args.synthetic_layers, "--synthetic-layers")
    names = [s.strip() for s in args.stages.split(",") if s.strip()]
    bad = [n for n in names if n not in STAGE_ORDER]
    if bad or not names:
        raise ValueError(f"--stages: unknown stage(s) {bad}; choose from {list(STAGE_ORDER)}")
    if args.recipe == "paper":
        stages = paper_stages(args.steps_per_epoch)
    else:
        stages = scaled_stages(args.large_steps, args.stage_steps, args.lr_large, args.lr_stage)
    stages = [s for s in stages if s.name in names]
    cfg = TrainConfig(
        out_dir=Path(args.out),
        stages=stages,
        data=args.data,
        crop=crop,
        batch_size=args.batch_size,
        synthetic_max_disp=args.synthetic_max_disp,
        synthetic_size=synthetic_size,
        synthetic_layers=layers,
        num_workers=args.workers,
        seed=args.seed,
        device=args.device,
        bf16=not args.fp32,
        channels_last=not args.no_channels_last,
        log_every=args.log_every,
        checkpoint_every=args.checkpoint_every,
        init_weights=args.init,
    )
    result = train(cfg, resume=args.resume, progress=not args.no_progress)
    print(f"wrote {result.weights}")
    return EXIT_OK


def _eval_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet eval``."""
    _add_arch_option(parser, default="L")
    _add_weights_option(parser)
    parser.add_argument(
        "--data",
        default="sceneflow-sample",
        help="sceneflow-sample, synthetic (the fixed validation set) or <name>:<root> (sceneflow, kitti2012, "
        "kitti2015, sintel, folder)",
    )
    parser.add_argument(
        "--resolution",
        default=None,
        help="run the network at HxW (scores stay at the ground truth's resolution, disparities rescaled)",
    )
    parser.add_argument("--limit", type=int, default=None, help="evaluate at most N pairs")
    parser.add_argument("--synthetic-pairs", type=int, default=16, help="size of the synthetic validation set")
    parser.add_argument("--recalibrate", type=int, default=8, help="BN recalibration batches (0: off)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _eval_dataset(spec: str, synthetic_pairs: int) -> Any:
    from easnet_search.data import make_dataset
    from easnet_search.evaluate import synthetic_validation_set

    return synthetic_validation_set(synthetic_pairs) if spec == "synthetic" else make_dataset(spec)


@register("eval", "EPE, D1 and bad-1/2/3 of a sub-network on a dataset", _eval_arguments)
def _eval(args: argparse.Namespace) -> int:
    from easnet_search.evaluate import evaluate, prepare_subnet

    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    if args.recalibrate < 0:
        raise ValueError(f"--recalibrate must be >= 0, got {args.recalibrate}")
    dataset = _eval_dataset(args.data, args.synthetic_pairs)
    sub = prepare_subnet(load_supernet(args.weights), arch, args.recalibrate)
    result = evaluate(sub, (dataset[i] for i in range(len(dataset))), resolution, args.limit)
    out = {**result.to_json(), "data": args.data}
    if args.json:
        print(json.dumps(out))
    else:
        m = result.metrics
        print(f"{arch.summary()} on {args.data} ({int(m['pairs'])} pairs, resolution {args.resolution or 'native'})")
        print(
            f"  EPE {m['epe']:.3f} px  D1 {m['d1']:.2f} %  bad-1 {m['bad1']:.2f} %  bad-2 {m['bad2']:.2f} %  "
            f"bad-3 {m['bad3']:.2f} %  {result.seconds_per_pair:.3f} s/pair"
        )
    return EXIT_OK


def _predict_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet predict``."""
    parser.add_argument("--left", required=True, help="left image (PNG/JPEG)")
    parser.add_argument("--right", required=True, help="right image, same size")
    _add_arch_option(parser, default="L")
    _add_weights_option(parser)
    parser.add_argument("--resolution", default=None, help="run the network at HxW (output at the image's size)")
    parser.add_argument("-o", "--output", required=True, help="colour-mapped disparity PNG to write")
    parser.add_argument("--pfm", default=None, help="also write the raw disparity as PFM")
    parser.add_argument("--recalibrate", type=int, default=8, help="BN recalibration batches (0: off)")


@register("predict", "disparity of one stereo pair, as a colour-mapped PNG (and PFM)", _predict_arguments)
def _predict(args: argparse.Namespace) -> int:
    import torch

    from easnet_search.data import read_image, write_pfm
    from easnet_search.evaluate import predict_disparity, prepare_subnet
    from easnet_search.visualize import save_disparity_png

    arch = parse_arch(args.arch)
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    left = torch.from_numpy(read_image(args.left)).unsqueeze(0)
    right = torch.from_numpy(read_image(args.right)).unsqueeze(0)
    if left.shape != right.shape:
        raise ValueError(
            f"--left is {tuple(left.shape[-2:])} but --right is {tuple(right.shape[-2:])}; sizes must match"
        )
    sub = prepare_subnet(load_supernet(args.weights), arch, args.recalibrate)
    disp = predict_disparity(sub, normalize_image(left), normalize_image(right), resolution)[0].numpy()
    save_disparity_png(args.output, disp)
    print(f"wrote {args.output}")
    if args.pfm:
        write_pfm(args.pfm, disp)
        print(f"wrote {args.pfm}")
    return EXIT_OK


def _accuracy_dataset_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet accuracy-dataset``."""
    _add_weights_option(parser)
    parser.add_argument("--n", type=int, default=400, help="sub-networks in the dataset (default: 400)")
    parser.add_argument("-o", "--output", default="easnet_search/data/accuracy.csv", help="CSV to write (resumed)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random sub-networks (default: 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per worker (default: 1)")
    parser.add_argument("--val-pairs", type=int, default=4, help="validation scenes per sub-network (default: 4)")
    parser.add_argument(
        "--resolution", default="288x576", help="resolution the sub-networks run at (default: 288x576, native)"
    )
    parser.add_argument("--recalibrate", type=int, default=2, help="BN recalibration batches (default: 2)")
    parser.add_argument("--no-progress", action="store_true")


@register(
    "accuracy-dataset",
    "measure the EPE of sampled sub-networks (the accuracy predictor's data)",
    _accuracy_dataset_arguments,
)
def _accuracy_dataset(args: argparse.Namespace) -> int:
    from easnet_search.search.accuracy_dataset import AccuracyConfig, build_accuracy_dataset

    config = AccuracyConfig(
        val_pairs=args.val_pairs,
        resolution=parse_resolution_option(args.resolution),
        recalibrate=args.recalibrate,
        threads=args.threads,
    )
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        def progress(rows, total):  # noqa: ANN001, ANN202 - tqdm adapter
            return tqdm(rows, total=total, desc="accuracy-dataset", unit="subnet")

    rows = build_accuracy_dataset(args.output, args.n, args.weights, args.seed, config, args.workers, progress)
    print(f"{args.output}: {len(rows)} sub-networks")
    return EXIT_OK


def _profile_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet profile``."""
    _add_weights_option(parser)
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: cpu)")
    parser.add_argument("--backend", default="torch", help="torch or onnxruntime (default: torch)")
    parser.add_argument("--dtype", default="float32", help="float32 or bfloat16 (torch only; default: float32)")
    _add_resolution_option(parser)
    parser.add_argument("-o", "--output", required=True, help="table file to write, e.g. latency_tables/NAME.json")
    parser.add_argument("--repetitions", type=int, default=10, help="timed runs per operation (default: 10)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed runs per operation first (default: 2)")
    parser.add_argument("--calibrate", type=int, default=8, help="sub-networks measured to fit the calibration")
    parser.add_argument("--validate", type=int, default=0, help="held-out sub-networks measured to validate")
    parser.add_argument("--e2e-repetitions", type=int, default=3, help="timed runs per whole sub-network")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    parser.add_argument("--no-progress", action="store_true")


def _tqdm_progress() -> Callable[[str, float, float], None]:
    """A ``Progress`` callback drawing one tqdm bar per phase."""
    from tqdm import tqdm

    bars: dict[str, Any] = {}

    def progress(phase: str, done: float, total: float) -> None:
        bar = bars.get(phase)
        if bar is None:
            for other in bars.values():
                other.close()
            bar = bars[phase] = tqdm(total=total, desc=phase, unit="job")
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return progress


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
    net = load_supernet(args.weights)
    table = profile_table(
        net,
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
        progress=None if args.no_progress else _tqdm_progress(),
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
    """Options of ``easnet latency``."""
    _add_arch_option(parser)
    parser.add_argument("--table", default=None, help="a latency table name or path (default: this CPU's)")
    parser.add_argument("--measure", action="store_true", help="also measure the sub-network end to end here")
    parser.add_argument("--repetitions", type=int, default=3, help="timed runs with --measure (default: 3)")
    _add_weights_option(parser)
    parser.add_argument("--json", action="store_true", help="print one JSON object")


@register("latency", "predicted (and optionally measured) latency of a sub-network", _latency_arguments)
def _latency(args: argparse.Namespace) -> int:
    from easnet_search.latency import default_table, make_backend, measure_arch, resolve_table

    arch = parse_arch(args.arch)
    table = resolve_table(args.table) if args.table else default_table()
    out: dict[str, Any] = {
        "arch": arch.to_json(),
        "table": table.name,
        "resolution": "x".join(map(str, table.resolution)),
        "predicted_ms": table.predict(arch),
    }
    if args.measure:
        meta = table.meta
        backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
        timing = measure_arch(load_supernet(args.weights), arch, backend, table.resolution, args.repetitions)
        out["measured_ms"] = timing.median_ms
        out["error_pct"] = 100 * (out["predicted_ms"] - timing.median_ms) / timing.median_ms
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{arch.summary()} on {table.name} ({out['resolution']}): predicted {out['predicted_ms']:.1f} ms")
        if args.measure:
            print(f"measured {out['measured_ms']:.1f} ms here (prediction off by {out['error_pct']:+.1f} %)")
    return EXIT_OK


def _serve_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet serve`` (everything else comes from ``EASNET_*`` variables, see service/README.md)."""
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default: 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (default: 8000)")
    parser.add_argument("--workers", type=int, default=1, help="server processes (default: 1)")


@register("serve", "run the HTTP service (POST /subnet, GET /devices, ...)", _serve_arguments)
def _serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from easnet_search.service import Settings

    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    try:
        Settings()  # fail here, with the variable named, rather than in every worker
    except ValidationError as exc:
        problems = "; ".join(f"EASNET_{'_'.join(map(str, e['loc'])).upper()}: {e['msg']}" for e in exc.errors())
        raise ValueError(f"invalid service settings: {problems}") from None
    uvicorn.run(
        "easnet_search.service.app:create_app",
        factory=True,
        host=args.host,
        port=args.port,
        workers=args.workers,
        log_level="debug" if args.verbose > 1 else "info",
    )
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The ``easnet`` parser, with one subparser per registered command."""
    parser = argparse.ArgumentParser(prog=PROG, description="EASNet stereo-matching supernet tools")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    _add_verbose_option(parser)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS.values():
        sub = subparsers.add_parser(command.name, help=command.help, description=command.help)
        _add_verbose_option(sub, default=argparse.SUPPRESS)  # `easnet info -v` as well as `easnet -v info`
        command.add_arguments(sub)
        sub.set_defaults(_run=command.run)
    return parser


def _exit_code(code: object) -> int:
    """``SystemExit.code`` as an int (None is success, a message is failure)."""
    if code is None:
        return EXIT_OK
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def _parse(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace | int:
    """Parsed arguments, or the exit code argparse wanted (after --help, --version or a usage error)."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:
        return _exit_code(exc.code)


def _run(prog: str, run: RunFn, args: argparse.Namespace) -> int:
    """Call ``run``, turning a ``ValueError`` into a one-line message on stderr and exit code 2."""
    try:
        return int(run(args))
    except ValueError as exc:
        log.debug("%s failed", prog, exc_info=True)
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    """``easnet``: parse ``argv`` (default ``sys.argv[1:]``), run the command, return its exit code."""
    args = _parse(build_parser(), argv)
    if isinstance(args, int):
        return args
    configure_logging(args.verbose)
    return _run(f"{PROG} {args.command}", args._run, args)


# easnet accuracy-predictor / easnet-search ---------------------------------------------------------
def _accuracy_predictor_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``easnet accuracy-predictor fit``."""
    from easnet_search.search.predictor import CANDIDATE_NAMES, DEFAULT_DATA, DEFAULT_PATH

    actions = parser.add_subparsers(dest="predictor_action", metavar="ACTION", required=True)
    fit = actions.add_parser(
        "fit", help="fit the predictor on an accuracy CSV", description="fit the predictor on an accuracy CSV"
    )
    _add_verbose_option(fit, default=argparse.SUPPRESS)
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
    fit.add_argument("--json", action="store_true", help="print the report as one JSON object")


@register("accuracy-predictor", "fit the accuracy predictor the search uses", _accuracy_predictor_arguments)
def _accuracy_predictor(args: argparse.Namespace) -> int:
    """Run ``easnet accuracy-predictor fit``."""
    from easnet_search.search.predictor import fit

    models = [m.strip() for m in args.models.split(",") if m.strip()] if args.models is not None else None
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    predictor, report = fit(args.data, seed=args.seed, models=models)
    predictor.save(args.output)
    if args.json:
        print(json.dumps({**report.to_json(), "output": args.output}))
    else:
        print(report.summary())
        print(f"wrote {args.output}")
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
    _add_verbose_option(parser)
    parser.add_argument(
        "--budget",
        type=_budget_option,
        default=None,
        metavar="LATENCY",
        help="latency budget: 100ms, 12.5ms, 0.1s or 100 (ms)",
    )
    parser.add_argument(
        "--device",
        default=None,
        metavar="NAME|PATH",
        help="latency table: a name from --list-devices (or its name without -HxW) or a table file; "
        "default: the table for this machine's CPU",
    )
    parser.add_argument(
        "--resolution",
        default=None,
        help="input resolution HxW; a table of the device must exist at it (default: the table's)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--export", default=None, metavar="SUB.onnx", help="write the chosen sub-network as ONNX")
    parser.add_argument(
        "--weights", default=None, metavar="SUB.safetensors", help="write the chosen sub-network's weights (+ .json)"
    )
    parser.add_argument("--plot", default=None, metavar="PARETO.png", help="write the Pareto front as a PNG")
    parser.add_argument("--seed", type=int, default=0, help="search seed (default 0)")
    parser.add_argument("--list-devices", action="store_true", help="list the latency tables and exit")
    parser.add_argument(
        "--supernet",
        default=None,
        metavar="PATH",
        help="supernet to extract from for --export/--weights (EASNet.save file); default: the shipped one",
    )
    parser.add_argument(
        "--recalibrate", type=int, default=8, help="BN recalibration batches for --export/--weights (0: off)"
    )
    return parser


_SAME_DEVICE_FIELDS: tuple[str, ...] = ("device", "device_model", "backend", "dtype", "threads")


def _family(table: Any) -> str:
    """A table's name without a trailing ``-HxW``."""
    import re

    return re.sub(r"-\d+x\d+$", "", table.name)


def _search_table(device: str | None, resolution: tuple[int, int] | None) -> Any:
    """The latency table for ``--device`` / ``--resolution``; ``ValueError`` listing what exists otherwise."""
    from easnet_search.latency import TableError, default_table, list_tables, resolve_table

    def res_text(r: tuple[int, int]) -> str:
        return f"{r[0]}x{r[1]}"

    if device is None:
        if resolution is None:
            return default_table()
        try:
            return default_table(resolution=resolution)
        except TableError:
            have = sorted(
                {res_text(t.resolution) for t in list_tables() if str(t.meta.get("device", "")).startswith("cpu")}
            )
            raise ValueError(
                f"--resolution {res_text(resolution)}: no CPU latency table at that resolution; "
                f"available resolutions: {', '.join(have) or 'none'}"
            ) from None
    table = None
    try:
        table = resolve_table(device)
        family = [t for t in list_tables() if all(t.meta.get(k) == table.meta.get(k) for k in _SAME_DEVICE_FIELDS)]
        family = family or [table]
    except TableError:
        family = [t for t in list_tables() if _family(t) == device]
        if not family:
            raise
    if resolution is None:
        if table is not None:
            return table
        if len(family) == 1:
            return family[0]
        from easnet_search.latency.registry import DEFAULT_RESOLUTION

        preferred = [t for t in family if t.resolution == DEFAULT_RESOLUTION]
        if preferred:
            return preferred[0]
        raise ValueError(
            f"--device {device} has tables at {', '.join(sorted(res_text(t.resolution) for t in family))}; "
            "choose one with --resolution"
        )
    if table is not None and table.resolution == resolution:
        return table
    matches = [t for t in family if t.resolution == resolution]
    if matches:
        return matches[0]
    have = sorted({res_text(t.resolution) for t in family})
    raise ValueError(
        f"--resolution {res_text(resolution)}: device {device} has latency tables only at {', '.join(have)}; "
        "choose one of those or profile the device at that resolution (`easnet profile`)"
    )


def _list_devices(as_json: bool) -> int:
    """Print every latency table with its resolution, latency range and validation figures."""
    from easnet_search.latency import list_tables

    tables = [t.describe() for t in list_tables()]
    if as_json:
        print(json.dumps({"devices": tables}))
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
    return EXIT_OK


def _check_suffix(option: str, path: str | None, suffix: str) -> None:
    if path is not None and Path(path).suffix.lower() != suffix:
        raise ValueError(f"{option} writes a {suffix} file; give a path ending in {suffix}, got {path!r}")


def _search(args: argparse.Namespace) -> int:
    """Run ``easnet-search``."""
    from easnet_search.search.find import find_subnet
    from easnet_search.search.predictor import AccuracyPredictor

    if args.list_devices:
        return _list_devices(args.json)
    if args.budget is None:
        raise ValueError("--budget is required (e.g. --budget 100ms), unless --list-devices is given")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.recalibrate < 0:
        raise ValueError(f"--recalibrate must be >= 0, got {args.recalibrate}")
    _check_suffix("--export", args.export, ".onnx")
    _check_suffix("--weights", args.weights, ".safetensors")
    _check_suffix("--plot", args.plot, ".png")
    resolution = parse_resolution_option(args.resolution) if args.resolution else None
    table = _search_table(args.device, resolution)
    predictor = AccuracyPredictor.default()
    choice, result = find_subnet(table, args.budget, predictor, seed=args.seed)
    note = sys.stderr if args.json else sys.stdout  # with --json, stdout holds the JSON object only
    if args.json:
        print(json.dumps(choice.to_json()))
    else:
        h, w = choice.resolution
        rows = [
            ("device", f"{choice.device} ({h}x{w})"),
            ("budget", f"{args.budget:g} ms"),
            ("arch", choice.arch.summary()),
            ("arch JSON", json.dumps(choice.arch.to_json())),
            ("predicted EPE", f"{choice.predicted_epe:.3f} px"),
            ("predicted latency", f"{choice.predicted_latency_ms:.2f} ms"),
            ("params", f"{choice.params / 1e6:.3f} M"),
            ("FLOPs", f"{choice.flops / 1e9:.3f} GFLOPs"),
            ("searched", f"{result.evaluations} sub-networks scored, {len(result.pareto)} on the Pareto front"),
        ]
        width = max(len(k) for k, _ in rows)
        for key, value in rows:
            print(f"{key:<{width}}  {value}")
    if args.export or args.weights:
        from easnet_search.evaluate import prepare_subnet

        sub = prepare_subnet(load_supernet(args.supernet), choice.arch, args.recalibrate)
        for path, fmt in ((args.export, "onnx"), (args.weights, "safetensors")):
            if path:
                written = export_subnet(sub, path, fmt, choice.resolution, show_warnings=args.verbose > 0)
                print(f"wrote {' and '.join(str(p) for p in written)}", file=note)
    if args.plot:
        from easnet_search.search.plot import plot_pareto

        plot_pareto(result, args.plot, table, predictor, title=f"{choice.device}: budget {args.budget:g} ms")
        print(f"wrote {args.plot}", file=note)
    return EXIT_OK


def search_main(argv: Sequence[str] | None = None) -> int:
    """``easnet-search``: parse ``argv``, search, print the chosen sub-network; 2 on bad input or no fit."""
    args = _parse(build_search_parser(), argv)
    if isinstance(args, int):
        return args
    configure_logging(args.verbose)
    return _run(SEARCH_PROG, _search, args)
