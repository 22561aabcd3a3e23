"""Measured sub-networks: the training data of the accuracy predictor.

Each row is one sub-network, extracted from the supernet with the deployment recipe (BN-recalibrated on the
synthetic batches of ``easnet_search.deploy.recalibration_batches``) and measured on the *terms* of
``easnet_search.search.accuracy_terms``: the EPE on each of the first ``val_pairs`` scenes of a fixed synthetic
validation set (run at ``resolution``, 288x576 by default, the scale the supernet was trained at) and, when the
target reads it, on the four parts of the real Scene Flow sample pair (``accuracy_terms.HALVES``) run at 270x480
and 540x960.
The row's ``epe`` is its target (``easnet_search.search.accuracy_target``) computed from those terms; the terms
themselves are kept in the ``terms`` column, and the SHA-256 of the supernet file in ``supernet``, so that rows of
another supernet are never mixed in. The CSV is rewritten atomically after every row, so an interrupted run
resumes where it stopped.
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
from easnet_search.io import atomic_write_bytes, sha256_file
from easnet_search.search.accuracy_target import get_target
from easnet_search.search.accuracy_terms import REAL_RESOLUTIONS, real_term, real_terms, scene_terms
from easnet_search.supernet import EASNet, pretrained_path

log = logging.getLogger(__name__)

COLUMNS: tuple[str, ...] = ("arch", "arch_id", "source", "epe", "target", "supernet", "terms", "seconds")
SOURCES: tuple[str, ...] = ("preset", "uniform", "random")
#: the target of the shipped dataset and of ``easnet accuracy-dataset`` without ``--target``
DEFAULT_TARGET = "real-pair"


@dataclass(frozen=True)
class AccuracyConfig:
    """How each sub-network is measured (the defaults are what the shipped dataset used)."""

    #: scenes of the synthetic validation set scored per sub-network (at least the target's; the shipped
    #: target reads none: on the protocol study, synthetic terms lowered the agreement with the real pair)
    val_pairs: int = 0
    #: the resolution the sub-network runs the scenes at (its disparity is rescaled to the scenes' 288x576)
    resolution: tuple[int, int] = (288, 576)
    #: synthetic training batches (4 crops of 144x288 each) for BN recalibration (the deployment default)
    recalibrate: int = 8
    #: torch threads per worker process
    threads: int = 1
    #: which fixed validation set scores the sub-networks (``easnet_search.evaluate.VALIDATION_SETS``)
    val_set: str = "synthetic-detail"
    #: the row's ``epe``: a registered ``easnet_search.search.accuracy_target.Target``
    target: str = DEFAULT_TARGET
    #: the folder of the real pair (``SceneFlowSample``); None: ``$EASNET_SAMPLE_DIR`` or ``../shared`` beside the repo
    real_pair: str | None = None
    #: the run resolutions the real pair is scored at (the target reads the first two; tests use tiny ones)
    real_resolutions: tuple[tuple[int, int], ...] = REAL_RESOLUTIONS

    def __post_init__(self) -> None:
        if self.val_pairs < 0:
            raise ValueError(f"val_pairs must be >= 0, got {self.val_pairs}")
        if self.recalibrate < 0:
            raise ValueError(f"recalibrate must be >= 0, got {self.recalibrate}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        from easnet_search.evaluate import VALIDATION_SETS

        if self.val_set not in VALIDATION_SETS:
            raise ValueError(f"val_set must be one of {sorted(VALIDATION_SETS)}, got {self.val_set!r}")
        target = get_target(self.target)
        if self.val_pairs < target.scenes:
            raise ValueError(f"target {target.name!r} reads {target.scenes} scenes; val_pairs is {self.val_pairs}")
        if target.real and len(self.real_resolutions) != len(REAL_RESOLUTIONS):
            raise ValueError(f"target {target.name!r} reads the real pair at {len(REAL_RESOLUTIONS)} resolutions")

    @property
    def measures_real(self) -> bool:
        """Whether rows run the real pair (the target reads it)."""
        return get_target(self.target).real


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
            raise ValueError(
                f"{path}: not an accuracy dataset of this version: header {reader.fieldnames}, expected "
                f"{list(COLUMNS)} (write the new rows to another file)"
            )
        return list(reader)


def write_rows(path: Path, rows: list[dict[str, str]]) -> None:
    """Write ``rows`` as an accuracy CSV, atomically."""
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

    if config.val_pairs == 0:
        return []
    val = VALIDATION_SETS[config.val_set](config.val_pairs)
    return [val[i] for i in range(config.val_pairs)]


def real_sample(config: AccuracyConfig) -> dict[str, torch.Tensor] | None:
    """The real pair the rows are scored on, or None when the target does not read it (``FileNotFoundError``
    saying where to put it when it is missing)."""
    if not config.measures_real:
        return None
    from easnet_search.data import SceneFlowSample

    return SceneFlowSample(config.real_pair)[0]


def measure_terms(
    net: EASNet,
    arch: Arch,
    samples: list[dict[str, torch.Tensor]],
    config: AccuracyConfig,
    real: dict[str, torch.Tensor] | None = None,
) -> dict[str, float]:
    """The terms of ``arch``: extracted, BN-recalibrated and scored as every dataset row is."""
    sub = net.extract(arch, config.recalibrate).eval().fuse()
    terms = scene_terms(sub, samples, config.resolution)
    if real is not None:
        terms.update(real_terms(sub, real, config.real_resolutions))
    return terms


def target_value(config: AccuracyConfig, terms: dict[str, float]) -> float:
    """The row's ``epe`` from its terms; tiny test resolutions stand in for ``REAL_RESOLUTIONS`` in order."""
    rename = {f"real{r[0]}_": f"real{s[0]}_" for r, s in zip(config.real_resolutions, REAL_RESOLUTIONS)}
    named = dict(terms)
    for key, v in terms.items():
        for old, new in rename.items():
            if key.startswith(old):
                named[new + key[len(old) :]] = v
    return get_target(config.target).value(named)


def supernet_sha256(weights: str | os.PathLike[str] | None) -> str:
    """SHA-256 of the supernet file the rows are measured on (None: the shipped one)."""
    return sha256_file(Path(weights) if weights is not None else pretrained_path())


def _init_worker(weights: str | None, config: AccuracyConfig) -> None:
    torch.set_num_threads(config.threads)
    net = EASNet.load(weights) if weights else EASNet.from_pretrained()
    _WORKER.update(net=net.eval(), val=validation_samples(config), real=real_sample(config), config=config)


def _measure_extra(item: tuple[str, dict, tuple[int, int]]) -> tuple[str, dict[str, float], float]:
    arch_id, arch_json, resolution = item
    t0 = time.perf_counter()
    config: AccuracyConfig = _WORKER["config"]  # type: ignore[assignment]
    sub = _WORKER["net"].extract(Arch.from_json(arch_json), config.recalibrate).eval().fuse()  # type: ignore[attr-defined]
    terms = real_terms(sub, _WORKER["real"], [resolution])  # type: ignore[arg-type]
    return arch_id, terms, time.perf_counter() - t0


def add_run_resolution(
    out: str | os.PathLike[str],
    resolution: tuple[int, int],
    n: int,
    weights: str | None = None,
    config: AccuracyConfig | None = None,
    workers: int = 1,
    progress: Callable[[Iterator[tuple[str, dict[str, float], float]], int], Iterator] | None = None,
) -> list[dict[str, str]]:
    """Add the real pair's terms at run ``resolution`` to the first ``n`` rows of the CSV ``out`` (in the
    dataset's order; a conditioned predictor then also learns that run resolution), skipping rows that have them;
    the rows' own ``epe`` is unchanged. Resumable: the CSV is rewritten atomically after every row."""
    config = config or AccuracyConfig()
    if workers < 1 or n < 1:
        raise ValueError(f"workers and n must be >= 1, got workers={workers}, n={n}")
    if not config.measures_real:
        raise ValueError(f"target {config.target!r} does not read the real pair: no run resolution to add")
    path = Path(out)
    rows = read_rows(path)
    if not rows:
        raise ValueError(f"{path}: no rows to add a run resolution to (build the dataset first)")
    supernet = supernet_sha256(weights)
    if any(r["supernet"] != supernet for r in rows):
        raise ValueError(f"{path} holds rows of another supernet than {supernet[:12]}; give its --supernet")
    term = real_term(resolution, "a")
    by_id = {r["arch_id"]: r for r in rows}
    order = [a.id for _, a in dataset_archs(len(rows))]  # the shipped seed's order; other rows after
    ranked = [i for i in order if i in by_id] + sorted(set(by_id) - set(order))
    todo = [(i, json.loads(by_id[i]["arch"]), tuple(resolution)) for i in ranked[:n]]
    todo = [t for t in todo if term not in json.loads(by_id[t[0]]["terms"] or "{}")]
    log.info("adding %dx%d to %d rows of %s", resolution[0], resolution[1], len(todo), path)
    if not todo:
        return rows
    ctx = mp.get_context("spawn")
    with ctx.Pool(workers, initializer=_init_worker, initargs=(weights, config)) as pool:
        results: Iterator = pool.imap_unordered(_measure_extra, todo)
        if progress is not None:
            results = progress(results, len(todo))
        for arch_id, terms, seconds in results:
            row = by_id[arch_id]
            merged = {**json.loads(row["terms"] or "{}"), **{k: round(v, 5) for k, v in terms.items()}}
            row["terms"] = json.dumps(merged, separators=(",", ":"))
            row["seconds"] = f"{float(row['seconds'] or 0) + seconds:.3f}"
            write_rows(path, rows)
    return rows


def dataset_row(
    arch: Arch, source: str, epe: float, target: str, supernet: str, terms: dict[str, float], seconds: float
) -> dict[str, str]:
    """One CSV row (``COLUMNS``) of ``arch`` measured as ``terms``, its target's value ``epe``."""
    return {
        "arch": json.dumps(arch.canonical().to_json()),
        "arch_id": arch.id,
        "source": source,
        "epe": f"{epe:.5f}",
        "target": target,
        "supernet": supernet,
        "terms": json.dumps(terms, separators=(",", ":")),
        "seconds": f"{seconds:.3f}",
    }


def _measure(item: tuple[str, dict, str]) -> dict[str, str]:
    source, arch_json, supernet = item
    arch = Arch.from_json(arch_json)
    config: AccuracyConfig = _WORKER["config"]  # type: ignore[assignment]
    t0 = time.perf_counter()
    terms = measure_terms(_WORKER["net"], arch, _WORKER["val"], config, _WORKER["real"])  # type: ignore[arg-type]
    rounded = {k: round(v, 5) for k, v in terms.items()}
    return dataset_row(
        arch, source, target_value(config, terms), config.target, supernet, rounded, time.perf_counter() - t0
    )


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
    supernet = supernet_sha256(weights)
    for r in rows:
        if (r["supernet"], r["target"]) != (supernet, config.target):
            raise ValueError(
                f"{path} holds rows of another supernet or target (supernet {r['supernet'][:12]}, target "
                f"{r['target']!r}; this run: {supernet[:12]}, {config.target!r}); write to another file"
            )
    real_sample(config)  # a missing real pair fails here, not in every worker
    done = {r["arch_id"] for r in rows}
    todo = [(src, a.to_json(), supernet) for src, a in dataset_archs(n, seed) if a.id not in done]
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
            write_rows(path, rows)
    return rows
