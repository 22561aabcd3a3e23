"""Measure what running below a camera's resolution costs on a table's backend (``easnet profile-resize``).

The resizes are timed as the difference of two small graphs run alternately on the table's own backend: the
camera-size pair resized down to the run resolution, a stand-in for the network, and the disparity resized back
up, against the same stand-in on a run-size pair. Whole sub-networks then validate the sum: each is timed as the
deployed camera-size graph (``EASNetSubnet.running_at``) and as the run-size graph, alternately, and the camera
graph is compared with the table's prediction plus the resize cost, and with the run graph measured plus it.
"""

from __future__ import annotations

import datetime as dt
import logging
import statistics
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from easnet_search.arch import Arch
from easnet_search.latency.backends import Backend, table_backend
from easnet_search.latency.calibrate import validation_figures
from easnet_search.latency.machine import device_model
from easnet_search.latency.table import LatencyTable
from easnet_search.latency.timing import WARMUP_ROUNDS, image_pair, time_runs
from easnet_search.ops.disparity import resize, upsample_disparity
from easnet_search.stereo import format_resolution

if TYPE_CHECKING:
    from easnet_search.supernet import EASNet

log = logging.getLogger(__name__)

#: the camera resolutions measured by default (those above the table's run resolution)
DEFAULT_CAMERAS: tuple[tuple[int, int], ...] = ((360, 640), (540, 960), (720, 1280), (1080, 1920))


class _Resized(nn.Module):
    """The resizes of a deployed graph around a stand-in for the network (a channel mean of the difference)."""

    def __init__(self, run: tuple[int, int] | None) -> None:
        super().__init__()
        self.run = run

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        size = (int(left.size(-2)), int(left.size(-1)))
        if self.run is not None:
            left, right = resize(left, self.run), resize(right, self.run)
        disp = (left - right).mean(1, keepdim=True)
        return upsample_disparity(disp, size)[:, 0]  # as the sub-network's graph: no ONNX If


def _alternate(runs: Sequence[Any], repetitions: int) -> list[float]:
    """Median ms of each run, timed in ``repetitions`` alternating rounds after warm-up rounds."""
    for _ in range(WARMUP_ROUNDS):
        for run in runs:
            run()
    times: list[list[float]] = [[] for _ in runs]
    for _ in range(repetitions):
        for i, run in enumerate(runs):
            times[i] += time_runs(run, 1)
    return [statistics.median(t) for t in times]


def measure_resize(
    backend: Backend, run: tuple[int, int], camera: tuple[int, int], repetitions: int = 60
) -> dict[str, float]:
    """Milliseconds the resizes add for a ``camera`` pair run at ``run`` on ``backend`` (and the two timings)."""
    with_resize = backend.prepare(_Resized(run), image_pair(camera, 0))
    without = backend.prepare(_Resized(None), image_pair(run, 0))
    camera_ms, run_ms = _alternate([with_resize, without], repetitions)
    return {"ms": max(camera_ms - run_ms, 0.0), "camera_graph_ms": camera_ms, "run_graph_ms": run_ms}


def validation_archs(table: LatencyTable, n: int, seed: int = 0) -> list[Arch]:
    """L, M, S, the table's fastest, then random sub-networks: ``n`` in all."""
    archs = [Arch.preset(p) for p in ("L", "M", "S")] + [table.fastest()[0]]
    rng = np.random.default_rng(seed)
    while len(archs) < n:
        archs.append(Arch.sample(rng).canonical())
    return archs[:n]


def profile_resize(
    table: LatencyTable,
    net: EASNet,
    cameras: Sequence[tuple[int, int]] | None = None,
    validate: int = 6,
    validate_camera: tuple[int, int] | None = None,
    repetitions: int = 60,
    e2e_repetitions: int = 5,
    dtype: str | None = None,
) -> LatencyTable:
    """``table`` with the resize cost measured here for each of ``cameras`` (default: ``DEFAULT_CAMERAS`` above
    its resolution) and, for ``validate`` sub-networks at ``validate_camera`` (default: the smallest camera),
    the camera-size graphs validated end to end; on the table's backend, in ``dtype`` (default: the table's; a
    CPU without bf16 can time the resizes in float32) — the table records which."""
    meta = table.meta
    dtype = dtype or meta["dtype"]
    backend = table_backend(meta, dtype)
    source = {
        "device_model": device_model(meta["device"]),
        "backend": meta["backend"],
        "dtype": dtype,
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    }
    run = table.resolution
    cams = [tuple(c) for c in (cameras if cameras is not None else DEFAULT_CAMERAS)]
    cams = [c for c in cams if c != run and c[0] >= run[0] and c[1] >= run[1]]
    if not cams:
        raise ValueError(f"no camera resolution above {format_resolution(run)} to measure (got {cameras})")
    measured: dict[str, float] = {}
    for cam in cams:
        m = measure_resize(backend, run, cam, repetitions)  # type: ignore[arg-type]
        measured[format_resolution(cam)] = round(m["ms"], 4)
        log.info("%s: resize for %s: %.3f ms (%s)", table.name, format_resolution(cam), m["ms"], m)
    updated = table.with_resize(table.resize.with_measured(measured, None, source))
    validation = None
    if validate > 0:
        cam = tuple(validate_camera) if validate_camera is not None else cams[0]
        validation = validate_camera_graphs(updated, net, cam, validate, e2e_repetitions, backend)  # type: ignore[arg-type]
    return updated.with_resize(updated.resize.with_measured({}, validation))


def validate_camera_graphs(
    table: LatencyTable, net: EASNet, camera: tuple[int, int], n: int, repetitions: int, backend: Backend
) -> dict[str, Any]:
    """Each of ``n`` sub-networks timed as its camera-size graph and its run-size graph, alternately; figures of
    ``predict + resize`` and of ``run graph + resize`` against the camera graph."""
    run = table.resolution
    resize_ms = table.resize_ms(camera)
    samples = []
    for arch in validation_archs(table, n):
        sub = net.extract(arch, recalibrate=None).fuse().eval()
        at_camera = backend.prepare(sub.running_at(run), image_pair(camera, 0))
        at_run = backend.prepare(sub, image_pair(run, 0))
        camera_ms, run_ms = _alternate([at_camera, at_run], repetitions)
        samples.append(
            {
                "arch": arch.to_json(),
                "predicted_ms": table.predict(arch) + resize_ms,
                "measured_ms": camera_ms,
                "run_measured_ms": run_ms,
            }
        )
        log.info("%s at %s: %s", arch.summary(), format_resolution(camera), samples[-1])
    measured = [s["measured_ms"] for s in samples]
    return {
        **validation_figures([s["predicted_ms"] for s in samples], measured),
        "camera": format_resolution(camera),
        "resize_ms": resize_ms,
        "run_graph_plus_resize": validation_figures([s["run_measured_ms"] + resize_ms for s in samples], measured),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "samples": samples,
    }
