"""Per-preset evaluation on the real Scene Flow pair (and the fixed synthetic sets), varying one thing at a time.

    python bench/evaluate.py --vary backend --resolutions 270x480 --json bench/results/evaluate/backends_270x480.json
    python bench/evaluate.py --vary deform --resolutions 270x480 --json bench/results/evaluate/deform_paths.json
    python bench/evaluate.py --vary refinement --resolutions 270x480,540x960 --synthetic 8 --detail 8 \\
        --json bench/results/evaluate/refinement_shipped.json
    python bench/evaluate.py --vary recalibration --batches 8 --seeds 5 --sampled 2 --sample-seed 100 --synthetic 8 \\
        --resolutions 270x480 --json bench/results/evaluate/bn_noise_shipped.json
    python bench/evaluate.py --supernet large=runs/shipped/7-zoom/supernet.safetensors \\
        --supernet final=easnet_search/assets/supernet.safetensors --resolutions 270x480,360x640,540x960 \\
        --json bench/results/evaluate/resolutions_shipped.json
    python bench/evaluate.py --supernet run10=runs/shipped/10-sandwich/supernet.safetensors --thin 0.3 --plain 0.1 \\
        --presets '' --sampled 16 --resolutions 270x480 --json bench/results/evaluate/population_run10.json

Sub-networks: ``--presets`` (L, M, S by default), ``--uniform`` (the ten uniform settings of the progressive-
shrinking ablation), ``--sampled N`` (``Arch.sample`` with seeds ``--sample-seed``, +1, ...). Supernets:
``--supernet NAME=PATH`` (repeatable; default the shipped one), compared on the same sub-networks, the first as
the baseline. Each sub-network is extracted with the deployment recipe (BN recalibrated on ``--recalibrate``
deployment batches, rendered with ``--thin`` / ``--plain``: a candidate's training world), run on the real pair
at each of ``--resolutions`` (scored at the ground truth's 540x960; ``--resolutions ''``: none) and on the first
``--synthetic`` / ``--detail`` scenes of the fixed synthetic sets at their native 288x576. ``--vary`` adds one
axis: ``backend`` (torch fp32/bf16, onnxruntime, OpenVINO f32/bf16 of the exported graph; real pair only),
``deform`` (the deformable conv's gather and grid_sample paths, fp32 and bf16 autocast), ``refinement`` (r = 0, 1,
2), ``recalibration`` (``--batches`` counts x ``--seeds`` seeds: the recalibration's noise). Deterministic
measurements, not timings; the report is rewritten after each row, and a rerun keeps the rows already there.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
from collections.abc import Callable, Iterator
from typing import Any

import harness
import numpy as np
import torch

import easnet_search.deploy as deploy
from easnet_search import Arch, EASNet
from easnet_search.arch import UNIFORM_SETTINGS
from easnet_search.evaluate import detail_validation_set, evaluate, synthetic_validation_set
from easnet_search.stereo import format_resolution

VARY = ("supernet", "backend", "deform", "refinement", "recalibration")
Context = Callable[[], contextlib.AbstractContextManager]
#: a variant: (supernet, arch, run resolution) -> (the model to score, a factory of the context to score it in)
Prepare = Callable[[EASNet, Arch, "tuple[int, int] | None"], "tuple[Any, Context]"]


@contextlib.contextmanager
def autocast(bf16: bool) -> Iterator[None]:
    """``no_grad``, and CPU bf16 autocast when ``bf16``."""
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        yield


def fp32() -> contextlib.AbstractContextManager:
    """``no_grad`` in fp32."""
    return autocast(False)


def bf16() -> contextlib.AbstractContextManager:
    """``no_grad`` under CPU bf16 autocast."""
    return autocast(True)


class OrtSubnet:
    """An onnxruntime session of the exported graph, called like a sub-network."""

    def __init__(self, sub: Any, resolution: tuple[int, int]) -> None:
        import onnxruntime as ort

        from easnet_search.export import subnet_onnx

        self.arch = sub.arch
        self.sess = ort.InferenceSession(subnet_onnx(sub, resolution), providers=["CPUExecutionProvider"])

    def eval(self) -> OrtSubnet:
        """Itself (``evaluate`` calls it)."""
        return self

    def __call__(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """The disparity of one pair."""
        return torch.from_numpy(self.sess.run(None, {"left": left.numpy(), "right": right.numpy()})[0])


def _fused(net: EASNet, arch: Arch, batches: Any) -> Any:
    return net.extract(arch, batches).eval().fuse()


@contextlib.contextmanager
def _deform_path(path: str, bf16: bool) -> Iterator[None]:
    from easnet_search.ops import deform_conv

    eager = deform_conv._columns_gather
    deform_conv._columns_gather = {"gather": eager, "grid_sample": deform_conv._columns_grid_sample}[path]
    try:
        with autocast(bf16):
            yield
    finally:
        deform_conv._columns_gather = eager


def variants(args: argparse.Namespace) -> dict[str, Prepare]:
    """The variants ``--vary`` names, by label."""
    n = args.recalibrate
    if args.vary == "supernet":
        return {"": lambda net, a, res: (net.extract(a, n).eval(), fp32)}
    if args.vary == "refinement":
        return {f"r{r}": (lambda net, a, res, r=r: (_fused(net, a.with_refinement(r), n), fp32)) for r in (0, 1, 2)}
    if args.vary == "recalibration":
        out: dict[str, Prepare] = {}
        for count in args.batches:
            for seed in range(args.seeds):

                def seeded(net: EASNet, a: Arch, res: Any, count: int = count, seed: int = seed) -> tuple[Any, Context]:
                    return net.extract(a, deploy.recalibration_batches(count, seed=1000 + seed)).eval(), fp32

                out[f"batches{count}/seed{seed}"] = seeded
        return out
    if args.vary == "deform":
        return {
            f"{d} {p}": (
                lambda net, a, res, d=d, p=p: (
                    _fused(net, a, n).to(memory_format=torch.channels_last),
                    lambda: _deform_path(p, d == "bf16"),
                )
            )
            for d in ("fp32", "bf16")
            for p in ("gather", "grid_sample")
        }
    from easnet_search.openvino_ir import OpenVinoSubnet

    def torch_run(ctx: Context) -> Prepare:
        return lambda net, a, res: (_fused(net, a, n).to(memory_format=torch.channels_last), ctx)

    def openvino(dtype: str) -> Prepare:
        return lambda net, a, res: (OpenVinoSubnet.from_subnet(_fused(net, a, n), res, dtype), fp32)

    return {
        "torch_fp32": torch_run(fp32),
        "torch_bf16": torch_run(bf16),
        "onnxruntime_fp32": lambda net, a, res: (OrtSubnet(_fused(net, a, n), res), fp32),
        "openvino_fp32": openvino("float32"),
        "openvino_bf16": openvino("bfloat16"),
    }


def sub_networks(args: argparse.Namespace) -> dict[str, Arch]:
    """The sub-networks to score, by display name."""
    out = {name: Arch.preset(name) for name in args.presets}
    if args.uniform:
        out.update({f"K{k} W{w} D{d} S{s}": Arch.uniform(k, w, d, s) for k, w, d, s in UNIFORM_SETTINGS})
    out.update({f"sampled{i}": Arch.sample(np.random.default_rng(args.sample_seed + i)) for i in range(args.sampled)})
    return out


def score(
    prepare: Prepare, net: EASNet, arch: Arch, data: dict[str, tuple[list, Any]], per_resolution: bool
) -> dict[str, dict]:
    """Metrics of one variant of one sub-network on every data set (prepared once, or per run resolution)."""
    out: dict[str, dict] = {}
    built: dict[Any, tuple[Any, Context]] = {}
    for key, (samples, res) in data.items():
        at = res if per_resolution else None  # graphs (onnxruntime, OpenVINO) have the run resolution built in
        if at not in built:
            built[at] = prepare(net, arch, res)
        model, ctx = built[at]
        with ctx():
            out[key] = evaluate(model, samples, res).metrics
    return out


def summary(rows: dict[str, dict], args: argparse.Namespace, supernets: list[str]) -> dict[str, Any]:
    """Recalibration: mean, std and range of EPE over seeds; several supernets: how often each beats the first."""
    out: dict[str, Any] = {}
    if args.vary == "recalibration":
        groups: dict[str, list[dict]] = {}
        for r in rows.values():
            groups.setdefault(f"{r['arch']} | {r['supernet']} | {r['variant'].split('/')[0]}", []).append(r)
        for g, rs in groups.items():
            out[g] = {}
            for key in rs[0]["metrics"]:
                v = [r["metrics"][key]["epe"] for r in rs]
                sd = statistics.stdev(v) if len(v) > 1 else 0.0
                out[g][key] = {"mean": statistics.fmean(v), "std": sd, "range": max(v) - min(v), "n": len(v)}
    elif len(supernets) > 1:
        base = supernets[0]
        by = {(r["arch"], r["variant"], r["supernet"]): r["metrics"] for r in rows.values()}
        for cand in supernets[1:]:
            out[cand] = {}
            pairs = [(m, by.get((a, v, cand))) for (a, v, s), m in by.items() if s == base]
            for key in next(iter(by.values()), {}):
                d = [c[key]["epe"] - b[key]["epe"] for b, c in pairs if c is not None and key in c]
                if d:
                    out[cand][key] = {"better": sum(x < 0 for x in d), "of": len(d), "mean_change": statistics.fmean(d)}
    return out


def print_table(rows: dict[str, dict]) -> None:
    """One line per row: EPE (and bad-3) on every data set."""
    keys = list(next(iter(rows.values()))["metrics"]) if rows else []
    print("| sub-network | supernet | variant | " + " | ".join(f"{k} EPE / bad-3" for k in keys) + " |")
    print("|---|---|---|" + "---|" * len(keys))
    for r in rows.values():
        cells = [f"{r['metrics'][k]['epe']:.3f} / {r['metrics'][k]['bad3']:.1f} %" for k in keys]
        print(f"| {r['arch']} | {r['supernet']} | {r['variant']} | " + " | ".join(cells) + " |")


def main() -> None:
    """Score every (sub-network, supernet, variant) and print (and optionally write) the metrics."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vary", default="supernet", choices=VARY, help="the axis besides supernets and data")
    parser.add_argument("--supernet", action="append", default=None, help="NAME=PATH (repeatable; default shipped)")
    harness.add_presets(parser)
    parser.add_argument("--uniform", action="store_true", help="also the ten uniform settings")
    parser.add_argument("--sampled", type=int, default=0, help="also this many sampled sub-networks")
    parser.add_argument("--sample-seed", type=int, default=500, help="seed of the first sampled one")
    harness.add_resolutions(parser, "270x480")
    parser.add_argument("--synthetic", type=int, default=0, help="scenes of the synthetic validation set")
    parser.add_argument("--detail", type=int, default=0, help="scenes of the synthetic-detail validation set")
    parser.add_argument("--recalibrate", type=int, default=8, help="deployment batches for BN recalibration")
    parser.add_argument("--thin", type=float, default=deploy.RECALIBRATION_THIN, help="the batches' thin share")
    parser.add_argument("--plain", type=float, default=deploy.RECALIBRATION_PLAIN, help="their textureless share")
    parser.add_argument("--batches", type=lambda s: [int(c) for c in s.split(",")], default=[2, 8],
                        help="--vary recalibration: batch counts")  # fmt: skip
    parser.add_argument("--seeds", type=int, default=5, help="--vary recalibration: seeds per count")
    harness.add_sample_dir(parser)
    harness.add_json(parser)
    args = parser.parse_args()
    if args.vary == "backend" and (args.synthetic or args.detail):
        parser.error("--vary backend scores the real pair only (its graphs are built at each run resolution)")
    deploy.RECALIBRATION_THIN, deploy.RECALIBRATION_PLAIN = args.thin, args.plain  # read when the batches are rendered
    nets: dict[str, EASNet] = {}
    for spec in args.supernet or ["shipped="]:
        name, _, path = spec.partition("=")
        if not name or (not path and spec != "shipped="):
            parser.error(f"--supernet {spec!r} is not NAME=PATH")
        nets[name] = EASNet.load(path) if path else EASNet.from_pretrained()
    data: dict[str, tuple[list, Any]] = {}
    if args.resolutions:
        pair = harness.real_pair(args.sample_dir)
        data.update({f"real{format_resolution(r)}": (pair, r) for r in args.resolutions})
    for key, n, make in (("synthetic", args.synthetic, synthetic_validation_set), ("detail", args.detail, detail_validation_set)):  # fmt: skip
        if n:
            scenes = make(n)
            data[key] = ([scenes[i] for i in range(n)], None)
    if not data:
        parser.error("nothing to score on: give --resolutions, --synthetic or --detail")
    done = harness.read_figures(args.json) if args.json else None
    rows: dict[str, dict] = dict(done["rows"]) if done else {}
    for arch_name, arch in sub_networks(args).items():
        for net_name, net in nets.items():
            for label, prepare in variants(args).items():
                key = f"{arch_name} | {net_name} | {label}"
                if key in rows:
                    continue
                metrics = score(prepare, net, arch, data, args.vary == "backend")
                rows[key] = {"arch": arch_name, "summary": arch.summary(), "supernet": net_name, "variant": label,
                             "metrics": metrics}  # fmt: skip
                print(key + ": " + ", ".join(f"{k} {m['epe']:.3f}" for k, m in metrics.items()), flush=True)
                if args.json:
                    figures = {"rows": rows, "summary": summary(rows, args, list(nets))}
                    harness.write_report(args.json, figures)
    print_table(rows)
    for name, s in summary(rows, args, list(nets)).items():
        print(name, {k: {m: round(v, 3) for m, v in d.items()} for k, d in s.items()})


if __name__ == "__main__":
    main()
