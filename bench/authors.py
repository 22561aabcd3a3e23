"""CPU inference benchmark of our extracted EASNet-S/L side by side with the authors' OFAAANet (HKBU-HPML/EASNet).

    python bench/authors.py --extract-to /tmp/easnet-authors --mirror MIRROR --resolution 270x480 --rounds 7 \\
        --warmup 2 --json bench/results/authors/presets_270x480.json

``--extract-to DIR`` writes the authors' network code (``ofa/``, their benchmark script, LICENSE, README) from the
bare git mirror of HKBU-HPML/EASNet (``--mirror DIR``, default ``$EASNET_AUTHORS_MIRROR``) into ``DIR`` and benchmarks it;
the same by hand (the mirror lacks one data-list blob, so archive only these paths, not the whole tree)::

    mkdir -p /tmp/easnet-authors && git --git-dir=MIRROR archive HEAD \\
        ofa benchmark_ofa_stereo.py LICENSE README.md | tar -x -C /tmp/easnet-authors
    python bench/authors.py --authors-repo /tmp/easnet-authors

None of their code is copied into this repository: ``--authors-repo`` goes on ``sys.path`` at run time.

What is replaced or stubbed on their side, for CPU inference only:

- Their deformable convolution is a CUDA-only extension (``ofa/stereo_matching/networks/deform_conv``). A stand-in
  package is put in ``sys.modules`` before their code is imported: its ``ModulatedDeformConv`` / ``DeformConv`` are
  ``nn.Conv2d`` with the same weight shape (so their sub-network builds, loads weights and counts parameters as the
  real one), ignoring offsets and mask. For timing, every one of their ``DeformConv2d`` layers (offset/mask conv +
  deformable conv, ``deform.py``) is then swapped for ONE plain ``nn.Conv2d`` with the same in/out channels, kernel,
  stride, padding, dilation and weight: their timed network has no deformable sampling and no offset branch.
- ``ofa.utils.my_dataloader`` (data loading only; it needs ``torch._six``, gone from PyTorch 2, and torchvision) is
  replaced by an empty module. Nothing else of theirs is changed.

Their side: ``OFAAANet(ks_list=[3,5,7], expand_ratio_list=[2,4,6,8], depth_list=[2,3,4], scale_list=[2,3,4])`` (as in
their ``benchmark_ofa_stereo.py``), ``set_active_subnet(ks=, e=, d=, s=)`` with our preset's per-block lists (the
encodings are the same, see ``shared/design/ARCHITECTURE.md``), ``get_active_subnet(preserve_weight=True)``, ``eval()``.
Its weights are the authors'-format reference state dict (``shared/reference/reference-random-weights.safetensors``,
seeded random weights with realistic BN statistics) when present, else their default initialisation; latency does not
depend on weights. Their network is run unfused (BN as separate layers), as their code runs it.

Our side: ``EASNet.from_pretrained().extract(Arch.preset(name)).eval().fuse()`` (BN folded) with our deformable conv
(``ModulatedDeformConv2d``, offset branch included), the same network with every ``ModulatedDeformConv2d`` swapped for
the same plain conv as theirs (apples to apples), and OpenVINO bf16 of the exported graph (compiled once).

Both sides get the same input size: ``--resolution`` padded up to a multiple of 48, as their benchmark does
(540x960 -> 576x960; 270x480 -> 288x480). Torch modes run channels_last, bf16 ones under
``torch.autocast("cpu", dtype=torch.bfloat16)``, all under ``torch.no_grad()``. Everything is prepared first; each mode
is warmed up ``--warmup`` times; then ``--rounds`` rounds each run every mode once in turn (``harness.alternate``), so a drifting machine biases
none of them; figures are medians (``time.perf_counter``). Before timing, ``--check`` (default on, with the reference
weights) runs our plain-conv sub-network built from the same reference weights and compares its disparity with theirs.
"""

from __future__ import annotations

import argparse
import math
import statistics
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import harness
import torch
from authors_code import (
    authors_subnet,
    authors_unused_params,
    build_authors_supernet,
    default_mirror,
    extract_authors,
    import_authors,
    mirror_head,
    num_params,
    ours_plain,
    plain_like_theirs,
    swap_modules,
)
from torch import nn

from easnet_search import Arch, EASNet

REFERENCE_WEIGHTS = harness.REPO.parent / "shared" / "reference" / "reference-random-weights.safetensors"
PAD_MULTIPLE = 48

MODES = (
    "theirs_fp32",
    "theirs_bf16",
    "ours_fp32",
    "ours_bf16",
    "ours_plain_fp32",
    "ours_plain_bf16",
    "ours_openvino_bf16",
)
#: (name, numerator mode, denominator mode)
RATIOS = (
    ("ours_bf16 / theirs_bf16", "ours_bf16", "theirs_bf16"),
    ("ours_fp32 / theirs_fp32", "ours_fp32", "theirs_fp32"),
    ("ours_plain_fp32 / theirs_fp32", "ours_plain_fp32", "theirs_fp32"),
    ("ours_plain_bf16 / theirs_bf16", "ours_plain_bf16", "theirs_bf16"),
    ("ours_openvino_bf16 / theirs_bf16", "ours_openvino_bf16", "theirs_bf16"),
)


def padded(resolution: tuple[int, int]) -> tuple[int, int]:
    """``resolution`` rounded up to a multiple of 48 in both dimensions, as the authors' benchmark pads inputs."""
    return tuple(math.ceil(v / PAD_MULTIPLE) * PAD_MULTIPLE for v in resolution)  # type: ignore[return-value]


def torch_mode(model: nn.Module, left: torch.Tensor, right: torch.Tensor, bf16: bool) -> Callable[[], object]:
    """One inference of ``model`` under ``no_grad`` (and bf16 autocast when ``bf16``)."""

    def run() -> object:
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            return model(left, right)

    return run


def disparity(out: Any) -> torch.Tensor:
    """The final disparity ``[B, H, W]``: ours returns it, theirs returns every output with it last."""
    return (out[-1] if isinstance(out, (list, tuple)) else out).float()


def correspondence_check(
    theirs_plain: nn.Module, arch: Arch, weights: Path, left: torch.Tensor, right: torch.Tensor
) -> dict[str, float]:
    """Our plain-conv sub-network built from the same reference weights as theirs vs theirs, fp32, one pair."""
    ref = EASNet.from_reference_checkpoint(weights).extract(arch, recalibrate=None).eval()
    ref_plain, _ = ours_plain(ref)
    with torch.no_grad():
        a = disparity(ref_plain(left, right))
        b = disparity(theirs_plain(left, right))
    return {
        "max_abs_px": float((a - b).abs().max()),
        "rel_l2": float(torch.linalg.norm(a - b) / torch.linalg.norm(b).clamp_min(1e-12)),
    }


def prepare_preset(
    name: str,
    supernet: nn.Module,
    deform_cls: type,
    ours_net: EASNet,
    size: tuple[int, int],
    threads: int,
    weights: Path | None,
    check: bool,
) -> tuple[dict[str, Callable[[], object]], dict[str, Any]]:
    """The ready-to-run callable of every mode for one preset, and what describes the two sub-networks."""
    from easnet_search.openvino_ir import OpenVinoSubnet

    arch = Arch.preset(name)
    h, w = size
    g = torch.Generator().manual_seed(0)
    left, right = torch.randn(1, 3, h, w, generator=g), torch.randn(1, 3, h, w, generator=g)
    cl = [t.contiguous(memory_format=torch.channels_last) for t in (left, right)]

    theirs = authors_subnet(supernet, arch)
    info: dict[str, Any] = {
        "arch": arch.to_json(),
        "params_theirs": num_params(theirs),
        "params_theirs_unused_final_conv": authors_unused_params(theirs, arch.s),
    }
    info["dcn_layers_theirs"] = swap_modules(theirs, deform_cls, plain_like_theirs)
    info["params_theirs_timed_plain"] = num_params(theirs)
    theirs = theirs.eval().to(memory_format=torch.channels_last)

    extracted = ours_net.extract(arch, recalibrate=None).eval()
    info["params_ours"] = extracted.num_params()
    info["params_diff_theirs_minus_ours"] = info["params_theirs"] - info["params_ours"]
    info["params_ours_timed_plain"] = num_params(ours_plain(extracted)[0])
    fused = extracted.fuse()
    plain, info["dcn_layers_ours"] = ours_plain(fused)
    fused = fused.to(memory_format=torch.channels_last)
    plain = plain.to(memory_format=torch.channels_last)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the ONNX exporter's tracer warnings
        runner = OpenVinoSubnet.from_subnet(extracted, (h, w), "bfloat16", threads)

    if check and weights is not None:
        info["check_plain_vs_theirs_plain_fp32"] = correspondence_check(theirs, arch, weights, left, right)

    modes: dict[str, Callable[[], object]] = {
        "theirs_fp32": torch_mode(theirs, *cl, bf16=False),
        "theirs_bf16": torch_mode(theirs, *cl, bf16=True),
        "ours_fp32": torch_mode(fused, *cl, bf16=False),
        "ours_bf16": torch_mode(fused, *cl, bf16=True),
        "ours_plain_fp32": torch_mode(plain, *cl, bf16=False),
        "ours_plain_bf16": torch_mode(plain, *cl, bf16=True),
        "ours_openvino_bf16": lambda: runner(left, right),
    }
    assert tuple(modes) == MODES
    return modes, info


def print_tables(report: dict[str, Any]) -> None:
    """The latency and ratio tables (markdown)."""
    m = report["setup"]
    print(
        f"\n{m['cpu']}, {m['threads']} torch threads, torch {m['torch']}, openvino {m['openvino']}; "
        f"input {m['resolution'][0]}x{m['resolution'][1]} (requested {m['requested_resolution'][0]}x"
        f"{m['requested_resolution'][1]}, padded to a multiple of 48); median of {m['rounds']} alternating rounds "
        f"after {m['warmup']} warm-up(s). theirs_*: the authors' network with every DCN layer as a plain conv "
        "(their CUDA op does not run on CPU); ours_plain_*: ours with the same replacement."
    )
    presets = report["presets"]
    print("\n| preset | params ours | params theirs | " + " | ".join(MODES) + " |")
    print("|---|---|---|" + "---|" * len(MODES))
    for name, r in presets.items():
        cells = " | ".join(f"{1000 * r['median_s'][k]:.0f} ms" for k in MODES)
        print(f"| {name} | {r['params_ours']:,} | {r['params_theirs']:,} | {cells} |")
    print("\n| preset | " + " | ".join(label for label, _, _ in RATIOS) + " |")
    print("|---|" + "---|" * len(RATIOS))
    for name, r in presets.items():
        print(f"| {name} | " + " | ".join(f"{r['ratios'][label]:.2f}" for label, _, _ in RATIOS) + " |")
    for name, r in presets.items():
        unused = r["params_theirs_unused_final_conv"]
        line = (
            f"\n{name}: params ours {r['params_ours']:,}, theirs {r['params_theirs']:,} "
            f"(difference {r['params_diff_theirs_minus_ours']:+,}; their sub-network keeps {unused:,} parameters of "
            f"final 1x1 convs for skipped scales); DCN layers swapped: ours {r['dcn_layers_ours']}, "
            f"theirs {r['dcn_layers_theirs']}; timed plain-conv networks (offset branches dropped, unfused): ours "
            f"{r['params_ours_timed_plain']:,}, theirs {r['params_theirs_timed_plain']:,}"
        )
        check = r.get("check_plain_vs_theirs_plain_fp32")
        if check is not None:
            line += (
                f"; same reference weights, plain conv both sides, fp32: max |ours - theirs| = "
                f"{check['max_abs_px']:.2e} px, rel L2 {check['rel_l2']:.2e}"
            )
        print(line)


def main() -> None:
    """Prepare both sides, time every mode in alternating rounds, print and optionally write the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--authors-repo", type=Path, default=None, help="directory with the authors' extracted files")
    parser.add_argument("--extract-to", type=Path, default=None, help="extract the authors' code here and use it")
    parser.add_argument(
        "--mirror",
        type=Path,
        default=default_mirror(),
        help="bare git mirror of HKBU-HPML/EASNet (default: $EASNET_AUTHORS_MIRROR)",
    )
    harness.add_resolutions(parser, "270x480", "--resolution")
    harness.add_presets(parser, "S,L")
    harness.add_rounds(parser, 7, 2)
    parser.add_argument("--threads", type=int, default=0, help="torch and OpenVINO threads (0: their defaults)")
    parser.add_argument(
        "--authors-weights",
        default=str(REFERENCE_WEIGHTS),
        help="state dict in their key naming for their network ('' for their random initialisation)",
    )
    parser.add_argument(
        "--check",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="compare plain-conv disparities of both sides on the same reference weights before timing",
    )
    harness.add_json(parser)
    args = parser.parse_args()

    if args.extract_to is not None:
        if args.authors_repo is not None and args.authors_repo.resolve() != args.extract_to.resolve():
            parser.error("--extract-to and --authors-repo name different directories")
        extract_authors(args.mirror, args.extract_to)
        args.authors_repo = args.extract_to
    if args.authors_repo is None:
        parser.error("give --authors-repo DIR (the authors' extracted files) or --extract-to DIR")
    if args.rounds < 1 or args.warmup < 0:
        parser.error("--rounds must be >= 1 and --warmup >= 0")
    requested = args.resolution[0]
    size = padded(requested)
    names = args.presets
    weights = Path(args.authors_weights) if args.authors_weights else None
    if weights is not None and not weights.is_file():
        print(f"note: {weights} not found; their network keeps its random initialisation")
        weights = None
    if args.threads:
        torch.set_num_threads(args.threads)

    import openvino as ov

    # their warp calls grid_sample without align_corners (the default, False, is what they trained with)
    warnings.filterwarnings("ignore", message="Default grid_sample and affine_grid behavior")

    ofa_cls, deform_cls = import_authors(args.authors_repo)
    print(
        "note: the authors' deformable conv is a CUDA-only extension: on CPU each of their DeformConv2d layers runs "
        "as a plain nn.Conv2d (same channels, kernel, padding, dilation); ofa.utils.my_dataloader is stubbed out"
    )
    print(f"preparing {', '.join(names)} at {size[0]}x{size[1]} (requested {requested[0]}x{requested[1]}) ...")
    supernet = build_authors_supernet(ofa_cls, weights)
    ours_net = EASNet.from_pretrained()
    modes: dict[str, Callable[[], object]] = {}
    presets: dict[str, dict[str, Any]] = {}
    for name in names:
        preset_modes, presets[name] = prepare_preset(
            name, supernet, deform_cls, ours_net, size, args.threads, weights, args.check
        )
        modes.update({f"{name}/{k}": fn for k, fn in preset_modes.items()})
    del supernet

    print(f"timing {len(modes)} modes: {args.warmup} warm-up(s), {args.rounds} alternating round(s) ...")
    times = harness.alternate(modes, args.rounds, args.warmup)
    for name, r in presets.items():
        r["times_s"] = {k: times[f"{name}/{k}"] for k in MODES}
        r["median_s"] = {k: statistics.median(t) for k, t in r["times_s"].items()}
        r["ratios"] = {label: r["median_s"][a] / r["median_s"][b] for label, a, b in RATIOS}

    report = {
        "setup": {
            "cpu": harness.cpu_model(),
            "torch": torch.__version__,
            "openvino": ov.__version__,
            "threads": torch.get_num_threads(),
            "openvino_threads": args.threads or "default",
            "requested_resolution": list(requested),
            "resolution": list(size),
            "rounds": args.rounds,
            "warmup": args.warmup,
            "authors_repo": str(args.authors_repo),
            "authors_mirror_head": mirror_head(args.mirror),
            "authors_weights": str(weights) if weights is not None else "random initialisation",
            "authors_replacements": [
                "ofa.stereo_matching.networks.deform_conv (CUDA extension): nn.Conv2d stand-in with the same weight; "
                "every DeformConv2d layer (offset conv + deformable conv) timed as one plain nn.Conv2d "
                "with the same in/out channels, kernel, stride, padding, dilation",
                "ofa.utils.my_dataloader (torch._six, torchvision; data loading only): empty module",
            ],
            "ours": "EASNet.from_pretrained().extract(preset).eval().fuse(); ours_plain: every "
            "ModulatedDeformConv2d swapped for the same plain nn.Conv2d",
            "torch_layout": "channels_last; bf16 = torch.autocast('cpu', dtype=torch.bfloat16); torch.no_grad()",
        },
        "presets": presets,
    }
    print_tables(report)
    if args.json:
        harness.write_report(args.json, report)
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
