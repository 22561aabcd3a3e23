"""A sub-network (or exported graph) measured on the real pairs: per pair and per benchmark, beside baselines.

The metrics are the benchmarks' own, at each pair's own size (``../shared/data/real-pairs/README.md``): EPE,
bad-1/2/3 and KITTI's D1-all over every ground-truth pixel, and over the non-occluded ones where a pair has a
mask; the summaries are means over pairs (each pair weighs the same), per dataset, over the real pairs and over
all of them. ``evaluate_real_pairs`` is the one entry point: ``easnet eval --data real-pairs`` prints its report,
and other jobs (the accuracy dataset, checkpoint selection) call it with pairs they loaded once.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch

from easnet_search.data.real_pairs import DATASET_NAMES, RealPair, load_real_pairs
from easnet_search.metrics import METRICS, StereoMetrics, mean_over_pairs
from easnet_search.runners import StereoRunner, load_runner
from easnet_search.stereo import PAD_MULTIPLE, normalize_image

__all__ = [
    "PairResult",
    "RealEvalReport",
    "SummaryRow",
    "evaluate_real_pairs",
    "score_pair",
    "summarize",
]

log = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]
#: the groups a summary reports beside the datasets: the real scenes only, and every pair
REAL, ALL = "real", "all"
#: the datasets in the order the README lists them; others follow in name order
DATASET_ORDER = tuple(dict.fromkeys(name for _, name in DATASET_NAMES))


@dataclass
class PairResult:
    """One method on one pair: the metrics over all ground-truth pixels and (where a mask exists) non-occluded."""

    method: str
    pair: str
    dataset: str
    real: bool
    size: list[int]
    gt_pixels: int
    all: dict[str, float]
    nonocc: dict[str, float] | None
    seconds: float
    #: what the method ran as (a baseline's range, the network's run resolution)
    detail: str = ""


@dataclass
class SummaryRow:
    """One method's means over the pairs of one group (a dataset, ``real`` or ``all``)."""

    method: str
    group: str
    pairs: int
    all: dict[str, float]
    #: means over the group's pairs with a mask (``nonocc_pairs`` of them); None when none has one
    nonocc: dict[str, float] | None
    nonocc_pairs: int
    seconds: float


@dataclass
class RealEvalReport:
    """Everything one evaluation measured, as plain data (``to_json`` for machines)."""

    model: str
    kind: str
    arch: dict[str, Any] | None
    #: the size the network ran at (None: each pair's own size)
    resolution: list[int] | None
    folder: str
    methods: list[str]
    pairs: list[PairResult] = field(default_factory=list)
    summary: list[SummaryRow] = field(default_factory=list)

    def row(self, method: str | None = None, group: str = ALL) -> SummaryRow:
        """The summary of ``method`` (default: the network) over ``group``; ``KeyError`` if there is none."""
        method = method or self.model
        for r in self.summary:
            if r.method == method and r.group == group:
                return r
        raise KeyError(f"no summary row for method {method!r} and group {group!r}")

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (the ``--json`` output)."""
        return asdict(self)


def score_pair(pred: torch.Tensor, pair: RealPair) -> tuple[dict[str, float], dict[str, float] | None, int]:
    """The metrics of ``pred`` (``[H, W]`` or ``[1, H, W]``) on ``pair``: over all GT pixels, over the non-occluded
    ones (None without a mask), and the number of GT pixels."""
    pred = pred.reshape(1, *pair.size)
    gt = pair.disp.unsqueeze(0)
    # every ground-truth pixel counts, however large its disparity: the benchmarks score them all
    whole = StereoMetrics()
    whole.update(pred, gt, max_disp=math.inf)
    summary = whole.summary()
    nonocc = None
    if pair.nonocc is not None:
        part = StereoMetrics()
        part.update(pred, gt, pair.nonocc.unsqueeze(0), max_disp=math.inf)
        nonocc = {k: part.summary()[k] for k in METRICS}
    return {k: summary[k] for k in METRICS}, nonocc, int(summary["pixels"])


def _groups(results: Sequence[PairResult]) -> list[tuple[str, list[PairResult]]]:
    """(group, its pairs): each dataset in README order, then the real pairs (when some are not), then all."""
    datasets = sorted({r.dataset for r in results}, key=lambda d: (d not in DATASET_ORDER, _order(d), d))
    groups = [(d, [r for r in results if r.dataset == d]) for d in datasets]
    real = [r for r in results if r.real]
    if real and len(real) < len(results):
        groups.append((REAL, real))
    groups.append((ALL, list(results)))
    return groups


def _order(dataset: str) -> int:
    return DATASET_ORDER.index(dataset) if dataset in DATASET_ORDER else len(DATASET_ORDER)


def summarize(results: Sequence[PairResult]) -> list[SummaryRow]:
    """Per method, the mean over pairs of each group (datasets, ``real``, ``all``)."""
    rows: list[SummaryRow] = []
    methods = list(dict.fromkeys(r.method for r in results))
    for method in methods:
        mine = [r for r in results if r.method == method]
        for group, members in _groups(mine):
            masked = [m.nonocc for m in members if m.nonocc is not None]
            whole = mean_over_pairs(m.all for m in members)
            part = mean_over_pairs(masked)
            rows.append(
                SummaryRow(
                    method=method,
                    group=group,
                    pairs=len(members),
                    all={k: whole[k] for k in METRICS},
                    nonocc={k: part[k] for k in METRICS} if masked else None,
                    nonocc_pairs=len(masked),
                    seconds=sum(m.seconds for m in members) / len(members),
                )
            )
    return rows


def _pairs(pairs: Sequence[RealPair] | PathLike | None, limit: int | None) -> list[RealPair]:
    if pairs is None or isinstance(pairs, (str, os.PathLike)):
        return load_real_pairs(pairs, limit)
    chosen = list(pairs)[:limit] if limit is not None else list(pairs)
    if not chosen:
        raise ValueError("no real pairs to evaluate")
    return chosen


def _baselines(names: Iterable[str]) -> list[tuple[str, Callable]]:
    from easnet_search.baselines import baseline

    unique = dict.fromkeys(name.strip().lower() for name in names)  # --baseline sgbm twice runs it once
    return [(name.upper(), baseline(name)) for name in unique]


def evaluate_real_pairs(
    model: StereoRunner | Any,
    pairs: Sequence[RealPair] | PathLike | None = None,
    resolution: tuple[int, int] | None = None,
    *,
    baselines: Iterable[str] = (),
    supernet: Any = None,
    recalibrate: int | None = 8,
    dtype: str = "float32",
    limit: int | None = None,
    vis_dir: PathLike | None = None,
    warmup: bool = True,
) -> RealEvalReport:
    """Measure ``model`` on the real pairs and return the report.

    ``model``: anything ``runners.load_runner`` takes (an ``Arch``, a preset or JSON text, ``sub.json``, a
    ``.safetensors``/``.onnx``/``.xml`` file, an extracted sub-network, a runner). ``pairs``: pairs already loaded
    (``load_real_pairs``; pass them to evaluate many models without re-reading), or their folder (None: the
    default one). ``resolution``: the size the network runs at (None: each pair's own; an exported graph runs at
    its fixed size). ``baselines``: names in ``baselines.BASELINES`` (``sgbm``) computed beside it.
    ``vis_dir``: one PNG per pair (left image, ground truth, prediction, error map). ``warmup``: one untimed pass
    first, so the first pair's time is not the graph's start-up.
    """
    if resolution is not None:
        resolution = (int(resolution[0]), int(resolution[1]))
        if min(resolution) < PAD_MULTIPLE:
            raise ValueError(f"resolution must be at least {PAD_MULTIPLE}x{PAD_MULTIPLE}, got {resolution}")
    chosen = _pairs(pairs, limit)
    others = _baselines(baselines)  # unknown names fail before the network is built
    runner = load_runner(model, supernet, recalibrate, dtype)
    if runner.fixed is not None and resolution is not None and resolution != runner.fixed:
        raise ValueError(
            f"{runner.name} is an exported graph of fixed input {runner.fixed[0]}x{runner.fixed[1]}; it runs at "
            f"that size, not at the --resolution {resolution[0]}x{resolution[1]} asked for (omit it or re-export)"
        )
    run = runner.fixed or resolution
    if warmup:
        first = chosen[0]
        runner.predict(normalize_image(first.left[None]), normalize_image(first.right[None]), resolution)
    results: list[PairResult] = []
    for pair in chosen:
        left, right = normalize_image(pair.left[None]), normalize_image(pair.right[None])
        t0 = time.perf_counter()
        pred = runner.predict(left, right, resolution)[0]
        seconds = time.perf_counter() - t0
        size = runner.run_size(resolution, pair.size)
        results.append(_result(runner.name, pair, pred, seconds, f"run at {size[0]}x{size[1]}"))
        log.info("%s on %s: EPE %.3f px in %.3f s", runner.name, pair.name, results[-1].all["epe"], seconds)
        extra: list[tuple[str, torch.Tensor]] = []
        for name, fn in others:
            t0 = time.perf_counter()
            other, label = fn(pair.left, pair.right)
            seconds = time.perf_counter() - t0
            results.append(_result(name, pair, other, seconds, label))
            extra.append((label, other))
        if vis_dir is not None:
            _save_vis(Path(vis_dir), pair, runner.name, pred, extra)
    return RealEvalReport(
        model=runner.name,
        kind=runner.kind,
        arch=runner.arch.to_json() if runner.arch is not None else None,
        resolution=list(run) if run is not None else None,
        folder=str(chosen[0].folder.parent),
        methods=[runner.name, *(name for name, _ in others)],
        pairs=results,
        summary=summarize(results),
    )


def _result(method: str, pair: RealPair, pred: torch.Tensor, seconds: float, detail: str) -> PairResult:
    whole, nonocc, pixels = score_pair(pred, pair)
    return PairResult(
        method=method,
        pair=pair.name,
        dataset=pair.dataset,
        real=pair.real,
        size=list(pair.size),
        gt_pixels=pixels,
        all=whole,
        nonocc=nonocc,
        seconds=seconds,
        detail=detail,
    )


def _save_vis(
    folder: Path, pair: RealPair, name: str, pred: torch.Tensor, extra: list[tuple[str, torch.Tensor]]
) -> None:
    from easnet_search.visualize import save_comparison_png

    folder.mkdir(parents=True, exist_ok=True)
    preds = [(name, pred.numpy()), *((label, p.numpy()) for label, p in extra)]
    save_comparison_png(folder / f"{pair.name}.png", pair.left.numpy(), pair.disp.numpy(), preds)
