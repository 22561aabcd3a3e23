"""Profile a latency table: time every operation, then calibrate and validate on whole sub-networks."""

from __future__ import annotations

import dataclasses
import datetime as dt
import gc
import importlib
import logging
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from easnet_search.arch import Arch
from easnet_search.latency.backends import RunOnce, make_backend
from easnet_search.latency.calibrate import fit_calibration, validation_figures
from easnet_search.latency.machine import device_kind, device_model, this_machine
from easnet_search.latency.pieces import iter_pieces, num_pieces
from easnet_search.latency.table import LatencyTable
from easnet_search.latency.timing import image_pair, summarize, time_runs
from easnet_search.stereo import padded_size
from easnet_search.supernet import EASNet

log = logging.getLogger(__name__)

#: ``progress(phase, done, total)``: called as work proceeds (``phase`` is "preparing" or "timing")
Progress = Callable[[str, float, float], None]


def _version(package: str) -> str:
    try:
        return str(importlib.import_module(package).__version__)
    except ImportError:
        return "not installed"


def _distinct_archs(rng: np.random.Generator, n: int, exclude: set[str]) -> list[Arch]:
    archs: list[Arch] = []
    for _ in range(100 * n + 100):  # bounded: the space is ~10^13, collisions are rare
        if len(archs) >= n:
            break
        a = Arch.sample(rng).canonical()
        if a.id not in exclude:
            exclude.add(a.id)
            archs.append(a)
    return archs


def _released() -> object:
    raise RuntimeError("this job's compiled graph was released after its chunk was timed")


@dataclass
class _Job:
    """One thing to time: a table entry or a whole sub-network."""

    role: str  # "entry", "calibration" or "validation"
    key: str
    arch: Arch | None
    run: RunOnce
    times: list[float]


def _prepare_chunk(
    runner: Any,
    net: EASNet,
    resolution: tuple[int, int],
    seed: int,
    images: tuple[torch.Tensor, torch.Tensor],
    e2e: list[tuple[str, Arch]],
    chunk: int,
    chunks: int,
    warmup: int,
    tick: Callable[[], None],
) -> list[_Job]:
    """Chunk ``chunk`` of ``chunks``, prepared and warmed: every ``chunks``-th piece and sub-network from it, so
    that the machine's drift over a run touches operations and whole networks alike."""
    batch: list[_Job] = []
    for i, piece in enumerate(iter_pieces(net, resolution, seed)):
        if i % chunks == chunk:
            run = runner.prepare(piece.module, piece.inputs)
            for _ in range(warmup):
                run()
            batch.append(_Job("entry", piece.key, None, run, []))
            tick()
    for role, arch in e2e[chunk::chunks]:
        run = runner.prepare(net.extract(arch, recalibrate=None).fuse().eval(), images)
        run()  # the first call of a new network pays one-off setup
        batch.append(_Job(role, arch.id, arch, run, []))
        tick()
    return batch


def profile_table(
    net: EASNet,
    resolution: tuple[int, int],
    backend: str = "torch",
    device: str = "cpu",
    dtype: str = "float32",
    repetitions: int = 10,
    warmup: int = 2,
    calibrate: int = 8,
    validate: int = 0,
    e2e_repetitions: int = 3,
    seed: int = 0,
    progress: Progress | None = None,
    backend_options: dict[str, Any] | None = None,
    chunks: int = 1,
) -> LatencyTable:
    """Time every operation at ``resolution`` on ``backend`` (``backend_options``: its other fields, e.g. the
    OpenVINO backend's ``deform``); fit the calibration on the presets plus random sub-networks (``calibrate`` in
    all), and measure ``validate`` other random ones end to end.

    Timing runs in ``e2e_repetitions`` rounds; each round times every operation ``repetitions / rounds`` times
    and every sub-network once. Interleaving spreads both kinds of measurement over the same stretch of time,
    so a machine whose speed drifts (a shared VM, a GPU changing clocks) biases neither against the other.
    ``chunks`` > 1 prepares, times and frees the work in that many interleaved parts, each with its share of
    operations and sub-networks, so only a part's compiled graphs are held at once (an INT8 540x960 profile
    held 23 GiB in one part).
    """
    if calibrate < 0 or validate < 0:
        raise ValueError(f"calibrate and validate must be >= 0, got {calibrate} and {validate}")
    if chunks < 1:
        raise ValueError(f"chunks must be >= 1, got {chunks}")
    if repetitions < 1 or warmup < 0 or e2e_repetitions < 1:
        raise ValueError(
            f"need repetitions >= 1, warmup >= 0 and e2e_repetitions >= 1, got {repetitions}, {warmup}, {e2e_repetitions}"
        )
    runner = make_backend(backend, device, dtype, **(backend_options or {}))
    t_start = time.perf_counter()
    net = net.eval()

    seen: set[str] = set()
    presets = [Arch.preset(p) for p in ("L", "M", "S")][:calibrate]
    seen.update(a.id for a in presets)
    cal_archs = presets + _distinct_archs(np.random.default_rng([seed, 0]), calibrate - len(presets), seen)
    val_archs = _distinct_archs(np.random.default_rng([seed, 1]), validate, seen)
    images = image_pair(resolution, seed)

    e2e = [("calibration", a) for a in cal_archs] + [("validation", a) for a in val_archs]
    total = num_pieces() + len(e2e)
    per_round = -(-repetitions // e2e_repetitions)
    jobs: list[_Job] = []
    fingerprint: dict[str, Any] | None = None
    prepared = timed = 0

    def tick() -> None:
        nonlocal prepared
        prepared += 1
        if progress:
            progress("preparing", prepared, total)

    for chunk in range(chunks):
        batch = _prepare_chunk(runner, net, resolution, seed, images, e2e, chunk, chunks, warmup, tick)
        if fingerprint is None and device == "cpu":
            from easnet_search.latency.fingerprint import measure_fingerprint

            fingerprint = measure_fingerprint(resolution, dtype)  # the machine, now
        for _ in range(e2e_repetitions):
            for job in batch:
                job.times += time_runs(job.run, per_round if job.role == "entry" else 1)
                timed += 1
                if progress:
                    progress("timing", timed, e2e_repetitions * total)
        for job in batch:
            job.run = _released  # the compiled graph is freed before the next chunk is prepared
        jobs += batch
        del batch
        gc.collect()

    entries = {j.key: summarize(j.times).to_json() for j in jobs if j.role == "entry"}
    meta = {
        "device": device,
        "device_model": device_model(device),
        "machine_key": this_machine(backend, device_kind(device)).to_json(),
        "backend": backend,
        "dtype": dtype,
        "resolution": list(resolution),
        "padded_resolution": list(padded_size(resolution)),
        "threads": runner.threads(),
        "backend_options": dataclasses.asdict(runner) if dataclasses.is_dataclass(runner) else {},
        "torch": torch.__version__,
        "onnxruntime": _version("onnxruntime"),
        "openvino": _version("openvino"),
        "python": platform.python_version(),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "warmup": warmup,
        "repetitions": per_round * e2e_repetitions,
        "rounds": e2e_repetitions,
        "seed": seed,
        **({"chunks": chunks} if chunks > 1 else {}),
        **({"fingerprint": fingerprint} if fingerprint is not None else {}),
    }
    table = LatencyTable(meta, entries)
    measured = {
        role: [(j.arch, table.predict_raw(j.arch), statistics.median(j.times)) for j in jobs if j.role == role]
        for role in ("calibration", "validation")
    }
    cal = measured["calibration"]
    samples = [{"arch": a.to_json(), "raw_ms": r, "measured_ms": m} for a, r, m in cal]
    table = table.with_calibration(fit_calibration([r for _, r, _ in cal], [m for _, _, m in cal], samples))
    validation = None
    if measured["validation"]:
        val = measured["validation"]
        raw, meas = [r for _, r, _ in val], [m for _, _, m in val]
        validation = validation_figures([table.calibration.apply(r) for r in raw], meas)
        validation["uncalibrated"] = validation_figures(raw, meas)
        validation["samples"] = [
            {"arch": a.to_json(), "predicted_ms": table.calibration.apply(r), "measured_ms": m} for a, r, m in val
        ]
    table = table.with_validation(validation)
    meta["profile_seconds"] = round(time.perf_counter() - t_start, 1)
    return table
