"""``easnet train``: the supernet with progressive shrinking."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from easnet_search.cli.core import EXIT_OK, register
from easnet_search.cli.options import parse_resolution_option
from easnet_search.stereo import PAD_MULTIPLE
from easnet_search.train.stages import STAGE_ORDER


def _train_arguments(parser: argparse.ArgumentParser) -> None:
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
    parser.add_argument(
        "--synthetic-thin",
        type=float,
        default=0.0,
        help="share of foreground layers that are thin structures: poles, wires, fences (default 0)",
    )
    parser.add_argument(
        "--synthetic-plain", type=float, default=0.0, help="share of layers with a textureless surface (default 0)"
    )
    parser.add_argument(
        "--synthetic-scales",
        default="1",
        help="zoom factors of the synthetic world, comma-separated: scenes alternate between them, rendered at "
        "--synthetic-size and --synthetic-max-disp times the factor (default 1; 1,1.875 adds full Scene Flow scale)",
    )
    parser.add_argument(
        "--synthetic-objects",
        type=float,
        default=0.0,
        help="share of synthetic scenes from the object world: slanted, curved and folded objects, thin, textureless "
        "and repetitive surfaces, two cameras' differences (default 0: the layered world only)",
    )
    adapt = parser.add_argument_group("adaptation to real images without ground truth")
    adapt.add_argument(
        "--real-unlabeled",
        nargs="?",
        const="",
        default=None,
        metavar="DIR",
        help="also learn real unlabeled pairs every step, self-supervised (default folder: $EASNET_REAL_UNLABELED "
        "or ../shared/data/real-unlabeled); SGBM pseudo-labels are cached in <out>/pseudo-labels",
    )
    adapt.add_argument("--real-batch-size", type=int, default=2, help="real crops per step (default 2)")
    adapt.add_argument("--real-scales", default="0.6-1.4", help="rescaling of real pairs before the crop, MIN-MAX")
    for term, default, what in (
        ("supervised", 1.0, "the synthetic multi-scale loss"),
        ("photometric", 2.0, "SSIM + L1 of the other view warped by the predicted disparity"),
        ("lr", 0.05, "left-right consistency (px)"),
        ("smooth", 0.1, "edge-aware smoothness"),
        ("pseudo", 0.5, "SGBM pseudo-labels kept by its left-right check"),
    ):
        adapt.add_argument(f"--loss-{term}", type=float, default=default, help=f"weight of {what} (default {default})")
    judge = parser.add_argument_group("checkpoint evaluation")
    judge.add_argument(
        "--eval-every",
        type=int,
        default=0,
        help="evaluate EASNet-L, M (540x960) and S (270x480) on the real pairs and the synthetic held-out set every N "
        "steps, first before training; keep <out>/best.safetensors (default 0: off)",
    )
    judge.add_argument("--real-pairs", default=None, help="labelled real pairs (default: $EASNET_REAL_PAIRS or "
                       "../shared/data/real-pairs); for measuring and choosing only")  # fmt: skip
    judge.add_argument("--eval-synthetic", type=int, default=16, help="synthetic held-out scenes (default 16)")
    parser.add_argument(
        "--sandwich",
        action="store_true",
        help="shrinking stages also train the largest sub-network every step (keeps EASNet-L from dropping)",
    )
    parser.add_argument(
        "--sandwich-smallest",
        action="store_true",
        help="shrinking stages also train the stage's smallest sub-network every step (with --sandwich: BigNAS's "
        "full sandwich rule, largest + smallest + sampled)",
    )
    parser.add_argument(
        "--distill",
        type=float,
        nargs="?",
        const=1.0,
        default=0.0,
        metavar="WEIGHT",
        help="in-place distillation in the shrinking stages: every sub-network of a step also learns the largest "
        "one's detached outputs of that step (smooth-L1 at every supervised scale), times WEIGHT (default 1 when "
        "given); turns --sandwich on, since the largest sub-network is the teacher",
    )
    parser.add_argument(
        "--subnets-per-step",
        type=int,
        default=None,
        help="sub-networks per step in every shrinking stage, the sandwich's included "
        "(default: the reference's 1, 2, 4, 6 for kernel, depth, width, scale)",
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
    parser.add_argument("--log-file", default=None, help="also log progress (info, with times) to this file, appended")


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


def _scales(text: str) -> tuple[float, ...]:
    """``"1,1.875"`` -> (1.0, 1.875); a clear error otherwise."""
    try:
        scales = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise ValueError(f"--synthetic-scales: {text!r} is not comma-separated numbers (e.g. 1,1.875)") from None
    if any(not 1.0 <= z <= 8.0 for z in scales):
        raise ValueError(f"--synthetic-scales: {text!r} needs every factor in [1, 8]")
    return scales


def _share(value: float, option: str) -> float:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{option}: {value} is not a share; give a number in [0, 1]")
    return value


def _log_to(path: str) -> None:
    """Append the package's info log, with times, to ``path``."""
    import logging

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    handler.setLevel(logging.INFO)
    pkg = logging.getLogger("easnet_search")
    pkg.addHandler(handler)
    pkg.setLevel(min(pkg.getEffectiveLevel(), logging.INFO))


def _scale_range(text: str) -> tuple[float, float]:
    """``"0.6-1.4"`` -> (0.6, 1.4); a clear error otherwise."""
    try:
        lo, hi = (float(p) for p in text.split("-"))
    except ValueError:
        raise ValueError(f"--real-scales: {text!r} is not MIN-MAX (e.g. 0.6-1.4)") from None
    if not 0 < lo <= hi <= 4:
        raise ValueError(f"--real-scales: {text!r} needs 0 < MIN <= MAX <= 4")
    return lo, hi


def _extras(args: argparse.Namespace) -> dict[str, object]:
    """The adaptation and evaluation parts of the training config."""
    from easnet_search.train.adapt import AdaptConfig
    from easnet_search.train.checkpoint_eval import EvalConfig

    adapt = None
    if args.real_unlabeled is not None:
        adapt = AdaptConfig(
            root=args.real_unlabeled or None,
            batch_size=args.real_batch_size,
            scales=_scale_range(args.real_scales),
            supervised=args.loss_supervised,
            photometric=args.loss_photometric,
            lr=args.loss_lr,
            smooth=args.loss_smooth,
            pseudo=args.loss_pseudo,
        )
    evaluation = None
    if args.eval_every > 0:
        evaluation = EvalConfig(every=args.eval_every, real_pairs=args.real_pairs, synthetic=args.eval_synthetic)
    return {"synthetic_objects": _share(args.synthetic_objects, "--synthetic-objects"), "adapt": adapt,
            "evaluation": evaluation}  # fmt: skip


@register("train", "train the supernet with progressive shrinking", _train_arguments)
def _train(args: argparse.Namespace) -> int:
    from easnet_search.train import TrainConfig, paper_stages, scaled_stages, train

    crop = parse_resolution_option(args.crop, "--crop")
    if crop[0] % PAD_MULTIPLE or crop[1] % PAD_MULTIPLE:
        raise ValueError(
            f"--crop: {args.crop} must be a multiple of {PAD_MULTIPLE} in both dimensions (e.g. 144x288): training "
            "runs the network unpadded"
        )
    synthetic_size = parse_resolution_option(args.synthetic_size, "--synthetic-size") if args.synthetic_size else None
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
    if args.subnets_per_step is not None:
        if args.subnets_per_step < 1:
            raise ValueError(f"--subnets-per-step: {args.subnets_per_step} is not a count; give 1 or more")
        stages = [s if s.name == "large" else replace(s, subnets_per_step=args.subnets_per_step) for s in stages]
    if args.distill < 0:
        raise ValueError(f"--distill: {args.distill} is not a weight; give a number >= 0 (e.g. 1)")
    cfg = TrainConfig(
        out_dir=Path(args.out),
        stages=stages,
        data=args.data,
        crop=crop,
        batch_size=args.batch_size,
        synthetic_max_disp=args.synthetic_max_disp,
        synthetic_size=synthetic_size,
        synthetic_layers=layers,
        synthetic_thin=_share(args.synthetic_thin, "--synthetic-thin"),
        synthetic_plain=_share(args.synthetic_plain, "--synthetic-plain"),
        synthetic_scales=_scales(args.synthetic_scales),
        sandwich=args.sandwich or args.distill > 0,
        distill=args.distill,
        sandwich_smallest=args.sandwich_smallest,
        num_workers=args.workers,
        seed=args.seed,
        device=args.device,
        bf16=not args.fp32,
        channels_last=not args.no_channels_last,
        log_every=args.log_every,
        checkpoint_every=args.checkpoint_every,
        init_weights=args.init,
        **_extras(args),  # type: ignore[arg-type]
    )
    if args.log_file:
        _log_to(args.log_file)
    result = train(cfg, resume=args.resume, progress=not args.no_progress)
    print(f"wrote {result.weights}")
    return EXIT_OK


# easnet import-reference ---------------------------------------------------------------------------
def _import_reference_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="the authors' checkpoint (their torch.save .pth/.tar, or safetensors)")
    parser.add_argument("-o", "--output", required=True, help="supernet file to write (.safetensors, + .json)")


@register(
    "import-reference",
    "convert the authors' EASNet checkpoint into a supernet file (--supernet for every other command)",
    _import_reference_arguments,
)
def _import_reference(args: argparse.Namespace) -> int:
    from easnet_search.cli.core import CommandError
    from easnet_search.io import sha256_file
    from easnet_search.supernet import EASNet

    if Path(args.output).suffix.lower() != ".safetensors":
        raise ValueError(f"-o/--output writes a .safetensors file, got {args.output!r}")
    try:
        net = EASNet.from_reference_checkpoint(args.checkpoint)
    except FileNotFoundError:
        raise CommandError(f"no such checkpoint {args.checkpoint!r}") from None
    net.save(args.output)
    print(
        f"wrote {args.output} (sha256 {sha256_file(args.output)[:12]}); next: easnet accuracy-dataset --supernet "
        f"{args.output} -o rows.csv, then easnet accuracy-predictor fit --data rows.csv -o predictor.json"
    )
    return EXIT_OK
