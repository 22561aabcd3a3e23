"""The real-pairs accuracy dataset: the true error of a designed sample of sub-networks on real scenes.

Each row is one sub-network of ``accuracy_dataset.dataset_archs`` (the presets L/M/S at every refinement depth,
the ten uniform settings, then random archs over K, W, D, S and r: the same archs, in the same order, as the
Scene Flow dataset's first rows), extracted with the deployment recipe and run on every pair of the real-pairs
folder (``easnet_search.data.real_pairs``) at each run resolution of ``RESOLUTIONS``; the disparity is resized
back and every ground-truth pixel of the pair's own size is scored, as ``easnet eval --data real-pairs`` does.
Its terms are ``pair_term(resolution, pair, metric)`` for every pair and metric of ``METRICS``; the row's target
(``real-pairs``, ``real-pairs-bad3``, ``real-pairs-d1`` of ``accuracy_target``) is their mean over pairs.
The rows are in the accuracy CSV format (``accuracy_dataset.COLUMNS``), so ``easnet accuracy-predictor fit``
reads them; the CSV is rewritten atomically after every row, so an interrupted run resumes where it stopped.

The pairs measure and fit the predictor; they never train weights (their README says why).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from easnet_search.arch import Arch
from easnet_search.search.accuracy_dataset import dataset_archs, dataset_row, read_rows, supernet_sha256, write_rows
from easnet_search.search.accuracy_terms import pair_term

log = logging.getLogger(__name__)

#: the run resolutions every row is measured at: those of the shipped latency tables
RESOLUTIONS: tuple[tuple[int, int], ...] = ((270, 480), (360, 640), (540, 960))
#: the metrics kept per pair (``easnet_search.metrics.METRICS``: EPE in px, the rest in percent)
METRICS: tuple[str, ...] = ("epe", "bad1", "bad2", "bad3", "d1")
#: the target the rows are written with (``easnet_search.search.accuracy_target``)
TARGET = "real-pairs"


@dataclass(frozen=True)
class RealPairsConfig:
    """How each sub-network is measured on the real pairs."""

    #: synthetic batches of BN recalibration (the deployment default)
    recalibrate: int = 8
    #: torch threads per worker process
    threads: int = 1
    #: the real-pairs folder (None: ``$EASNET_REAL_PAIRS`` or ``../shared/data/real-pairs``)
    pairs_dir: str | None = None
    resolutions: tuple[tuple[int, int], ...] = RESOLUTIONS
    #: at most this many pairs (None: all; tests use one or two)
    limit: int | None = None
    metrics: tuple[str, ...] = field(default=METRICS)

    def __post_init__(self) -> None:
        if self.recalibrate < 0:
            raise ValueError(f"recalibrate must be >= 0, got {self.recalibrate}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if not self.resolutions:
            raise ValueError("at least one run resolution is needed")
        from easnet_search.metrics import METRICS as KNOWN

        unknown = [m for m in self.metrics if m not in KNOWN]
        if unknown:
            raise ValueError(f"unknown metric(s) {unknown}; known: {list(KNOWN)}")


def pair_terms(sub: Any, pairs: Sequence[Any], config: RealPairsConfig) -> dict[str, float]:
    """The terms of extracted sub-network ``sub`` on ``pairs`` (``RealPair``) at each of the config's resolutions."""
    import torch

    from easnet_search.evaluate import predict_disparity
    from easnet_search.real_eval import score_pair
    from easnet_search.stereo import normalize_image

    out: dict[str, float] = {}
    with torch.inference_mode():
        for res in config.resolutions:
            for pair in pairs:
                left, right = normalize_image(pair.left[None]), normalize_image(pair.right[None])
                pred = predict_disparity(sub, left, right, (int(res[0]), int(res[1])))[0]
                whole, _nonocc, _pixels = score_pair(pred, pair)
                for metric in config.metrics:
                    out[pair_term(res, pair.name, metric)] = round(float(whole[metric]), 5)
    return out


def target_of(terms: Mapping[str, float], resolutions: Sequence[tuple[int, int]] = RESOLUTIONS) -> float:
    """The row's ``epe`` column: the ``real-pairs`` target, the mean EPE over pairs and run resolutions."""
    from easnet_search.search.accuracy_target import pairs_mean

    return sum(pairs_mean(terms, res, "epe") for res in resolutions) / len(resolutions)


# one supernet and one copy of the pairs per worker process, loaded by the pool initializer
_WORKER: dict[str, Any] = {}


def _init_worker(weights: str | None, config: RealPairsConfig) -> None:
    import torch

    from easnet_search.data.real_pairs import load_real_pairs
    from easnet_search.supernet import EASNet

    torch.set_num_threads(config.threads)
    net = EASNet.load(weights) if weights else EASNet.from_pretrained()
    _WORKER.update(net=net.eval(), pairs=load_real_pairs(config.pairs_dir, config.limit), config=config)


def _measure(item: tuple[str, dict, str]) -> dict[str, str]:
    source, arch_json, supernet = item
    arch = Arch.from_json(arch_json)
    config: RealPairsConfig = _WORKER["config"]
    t0 = time.perf_counter()
    sub = _WORKER["net"].extract(arch, config.recalibrate).eval().fuse()
    terms = pair_terms(sub, _WORKER["pairs"], config)
    return dataset_row(
        arch, source, target_of(terms, config.resolutions), TARGET, supernet, terms, time.perf_counter() - t0
    )


def build_real_pairs_dataset(
    out: str | os.PathLike[str],
    n: int,
    weights: str | None = None,
    seed: int = 0,
    config: RealPairsConfig | None = None,
    workers: int = 1,
    progress: Callable[[Iterator[dict[str, str]], int], Iterator[dict[str, str]]] | None = None,
    archs: Sequence[tuple[str, Arch]] | None = None,
) -> list[dict[str, str]]:
    """Measure the first ``n`` designed sub-networks (or ``archs``: ``(source, arch)`` pairs) on the real pairs
    into the CSV ``out``, skipping those already there; returns all rows."""
    config = config or RealPairsConfig()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    from easnet_search.data.real_pairs import pair_folders

    pair_folders(config.pairs_dir)  # a missing or empty folder fails here with its own message, not in a worker
    path = Path(out)
    rows = read_rows(path)
    supernet = supernet_sha256(weights)
    for r in rows:
        if (r["supernet"], r["target"]) != (supernet, TARGET):
            raise ValueError(
                f"{path} holds rows of another supernet or target (supernet {r['supernet'][:12]}, target "
                f"{r['target']!r}; this run: {supernet[:12]}, {TARGET!r}); write to another file"
            )
    done = {r["arch_id"] for r in rows}
    design = list(archs) if archs is not None else dataset_archs(n, seed)
    todo = [(src, a.to_json(), supernet) for src, a in design if a.id not in done]
    log.info("%d sub-networks already measured on the real pairs, %d to go", len(done), len(todo))
    if not todo:
        return rows
    ctx = mp.get_context("spawn")  # fresh interpreters: no forked torch thread pools
    with ctx.Pool(workers, initializer=_init_worker, initargs=(weights, config)) as pool:
        results: Iterator[dict[str, str]] = pool.imap(_measure, todo)  # in design order: a prefix is a design
        if progress is not None:
            results = progress(results, len(todo))
        for row in results:
            rows.append(row)
            write_rows(path, rows)
            log.info("%d rows: %s %s px in %s s", len(rows), row["arch_id"], row["epe"], row["seconds"])
    return rows
