"""Measured sub-network errors: the training data of the accuracy predictor.

Each row is one sub-network: extracted from the supernet, BN-recalibrated on synthetic training batches
(``easnet_search.deploy.calibration_batches``), and scored on the fixed synthetic validation set
(``easnet_search.evaluate.synthetic_validation_set``: seed 1000003, 288x576, disparities up to 96 px), run at
its native 288x576 in fp32, the scale the shipped supernet was trained at (an earlier protocol ran it at 144x288,
which shows the network a world at half the scale it learned and ranked EASNet-L below EASNet-M).
The CSV is rewritten atomically after every row, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from easnet_search.arch import UNIFORM_SETTINGS, Arch
from easnet_search.io import atomic_write_bytes
from easnet_search.supernet import EASNet

log = logging.getLogger(__name__)

COLUMNS: tuple[str, ...] = ("arch", "arch_id", "source", "epe", "d1", "bad3", "seconds")
SOURCES: tuple[str, ...] = ("preset", "uniform", "random")


@dataclass(frozen=True)
class AccuracyConfig:
    """How each sub-network is measured (the defaults are what the shipped dataset used)."""

    #: scenes of the synthetic validation set scored per sub-network
    val_pairs: int = 4
    #: the resolution the sub-network runs at (its disparity is rescaled to the scenes' 288x576)
    resolution: tuple[int, int] = (288, 576)
    #: synthetic training batches (4 crops of 144x288 each) for BN recalibration (the deployment default)
    recalibrate: int = 8
    #: torch threads per worker process
    threads: int = 1
    #: which fixed validation set scores the sub-networks (``easnet_search.evaluate.VALIDATION_SETS``)
    val_set: str = "synthetic-detail"

    def __post_init__(self) -> None:
        if self.val_pairs < 1:
            raise ValueError(f"val_pairs must be >= 1, got {self.val_pairs}")
        if self.recalibrate < 0:
            raise ValueError(f"recalibrate must be >= 0, got {self.recalibrate}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        from easnet_search.evaluate import VALIDATION_SETS

        if self.val_set not in VALIDATION_SETS:
            raise ValueError(f"val_set must be one of {sorted(VALIDATION_SETS)}, got {self.val_set!r}")


def dataset_archs(n: int, seed: int = 0) -> list[tuple[str, Arch]]:
    """``n`` distinct ``(source, arch)``: the presets L/M/S, the ten uniform settings, the presets with 0 and 1
    refinement stages, then uniform random samples (every dimension, r included)."""
    if n < 1:
        raise ValueError(f"the dataset needs at least one sub-network, got n={n}")
    rows: list[tuple[str, Arch]] = [("preset", Arch.preset(p)) for p in ("L", "M", "S")]
    rows += [("uniform", Arch.uniform(*s)) for s in UNIFORM_SETTINGS]
    rows += [("preset", Arch.preset(p).with_refinement(r)) for r in (0, 1) for p in ("L", "M", "S")]
    seen = {a.id for _, a in rows}
    rng = np.random.default_rng(seed)
    # the space holds ~10^13 archs, so a bounded number of draws always fills n
    for _ in range(100 * n):
        if len(rows) >= n:
            break
        arch = Arch.sample(rng).canonical()
        if arch.id not in seen:
            seen.add(arch.id)
            rows.append(("random", arch))
    return rows[:n]


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of an accuracy CSV (``[]`` if it does not exist); a wrong header is a ``ValueError``."""
    if not path.exists():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise ValueError(f"{path}: not an accuracy dataset: header {reader.fieldnames}, expected {list(COLUMNS)}")
        return list(reader)


def _write_rows(path: Path, rows: list[dict[str, str]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


# one supernet and validation set per worker process, loaded by the pool initializer
_WORKER: dict[str, object] = {}


def validation_samples(config: AccuracyConfig) -> list[dict[str, torch.Tensor]]:
    """The first ``config.val_pairs`` scenes of the configured fixed validation set."""
    from easnet_search.evaluate import VALIDATION_SETS

    val = VALIDATION_SETS[config.val_set](config.val_pairs)
    return [val[i] for i in range(config.val_pairs)]


def measure_epe(
    net: EASNet, arch: Arch, samples: list[dict[str, torch.Tensor]], config: AccuracyConfig
) -> dict[str, float]:
    """EPE, D1 and bad-k of ``arch``: extracted, BN-recalibrated and scored as every dataset row is."""
    from easnet_search.evaluate import evaluate

    sub = net.extract(arch, config.recalibrate).eval()
    return evaluate(sub.fuse(), samples, resolution=config.resolution).metrics


def _init_worker(weights: str | None, config: AccuracyConfig) -> None:
    torch.set_num_threads(config.threads)
    net = EASNet.load(weights) if weights else EASNet.from_pretrained()
    _WORKER.update(net=net.eval(), val=validation_samples(config), config=config)


def _measure(item: tuple[str, dict]) -> dict[str, str]:
    source, arch_json = item
    arch = Arch.from_json(arch_json)
    t0 = time.perf_counter()
    metrics = measure_epe(_WORKER["net"], arch, _WORKER["val"], _WORKER["config"])  # type: ignore[arg-type]
    return {
        "arch": json.dumps(arch.canonical().to_json()),
        "arch_id": arch.id,
        "source": source,
        "epe": f"{metrics['epe']:.5f}",
        "d1": f"{metrics['d1']:.5f}",
        "bad3": f"{metrics['bad3']:.5f}",
        "seconds": f"{time.perf_counter() - t0:.3f}",
    }


def build_accuracy_dataset(
    out: str | os.PathLike[str],
    n: int,
    weights: str | None = None,
    seed: int = 0,
    config: AccuracyConfig | None = None,
    workers: int = 1,
    progress: Callable[[Iterator[dict[str, str]], int], Iterator[dict[str, str]]] | None = None,
) -> list[dict[str, str]]:
    """Measure ``n`` sub-networks into the CSV ``out``, skipping those already there; returns all rows."""
    config = config or AccuracyConfig()
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    path = Path(out)
    rows = read_rows(path)
    done = {r["arch_id"] for r in rows}
    todo = [(src, a.to_json()) for src, a in dataset_archs(n, seed) if a.id not in done]
    log.info("%d sub-networks already measured, %d to go", len(done), len(todo))
    if not todo:
        return rows
    ctx = mp.get_context("spawn")  # fresh interpreters: no forked torch thread pools
    with ctx.Pool(workers, initializer=_init_worker, initargs=(weights, config)) as pool:
        results: Iterator[dict[str, str]] = pool.imap_unordered(_measure, todo)
        if progress is not None:
            results = progress(results, len(todo))
        for row in results:
            rows.append(row)
            _write_rows(path, rows)
    return rows
