"""How a latency is timed: untimed warm-up calls, timed calls with the garbage collector paused, the median;
whole sub-networks timed in interleaved rounds (so a drifting machine biases none of them against another)."""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from easnet_search.arch import Arch
from easnet_search.latency.backends import Backend, RunOnce

if TYPE_CHECKING:
    from easnet_search.supernet import EASNet

#: untimed rounds before the timed ones: an OpenVINO network runs its first three calls after compiling 25-60 %
#: slow (torch only its first), and one warm-up round left calibrations and level checks biased slow
#: (BENCHMARKS.md, "The level check")
WARMUP_ROUNDS = 3


@dataclass(frozen=True)
class Timing:
    """Repeated wall-clock timings of one callable, in ms."""

    mean_ms: float
    std_ms: float
    median_ms: float
    count: int

    def to_json(self) -> dict[str, float]:
        """The table entry."""
        return {"mean_ms": self.mean_ms, "std_ms": self.std_ms, "median_ms": self.median_ms, "count": self.count}


def time_runs(run: RunOnce, n: int) -> list[float]:
    """Wall times (ms) of ``n`` calls of ``run`` (which synchronises itself), with the garbage collector paused."""
    times = []
    gc_was_enabled = gc.isenabled()
    gc.disable()  # a collection inside one timed run would be charged to that operation
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            run()
            times.append((time.perf_counter() - t0) * 1e3)
    finally:
        if gc_was_enabled:
            gc.enable()
    return times


def summarize(times: Sequence[float]) -> Timing:
    """Mean, standard deviation, median and count of ``times`` (ms)."""
    if not times:
        raise ValueError("no timings to summarize")
    std = statistics.stdev(times) if len(times) > 1 else 0.0
    return Timing(statistics.fmean(times), std, statistics.median(times), len(times))


def time_callable(run: RunOnce, repetitions: int, warmup: int) -> Timing:
    """Call ``run`` ``warmup`` times untimed, then ``repetitions`` times timed."""
    if repetitions < 1 or warmup < 0:
        raise ValueError(f"need repetitions >= 1 and warmup >= 0, got {repetitions} and {warmup}")
    for _ in range(warmup):
        run()
    return summarize(time_runs(run, repetitions))


def measure_arch(
    net: EASNet,
    arch: Arch,
    backend: Backend,
    resolution: tuple[int, int],
    repetitions: int = 3,
    warmup: int = 1,
    seed: int = 0,
) -> Timing:
    """End-to-end latency of ``arch`` extracted from ``net`` and run on ``backend`` at ``resolution`` (ms)."""
    sub = net.extract(arch, recalibrate=None).fuse().eval()  # timing: statistics do not matter
    return time_callable(backend.prepare(sub, image_pair(resolution, seed)), repetitions, warmup)


def image_pair(resolution: tuple[int, int], seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A random normalised-image pair ``[1, 3, H, W]`` (latency does not depend on the content)."""
    gen = torch.Generator().manual_seed(seed)
    h, w = resolution
    return torch.randn(1, 3, h, w, generator=gen), torch.randn(1, 3, h, w, generator=gen)


def time_archs(
    net: EASNet,
    backend: Backend,
    archs: Sequence[Arch],
    resolution: tuple[int, int],
    repetitions: int = 3,
    clock: Callable[[], float] = time.perf_counter,
    warmup: int = WARMUP_ROUNDS,
) -> list[float]:
    """Median end-to-end milliseconds of each of ``archs`` (extracted, fused) on ``backend``, after ``warmup``
    interleaved untimed rounds, timed in ``repetitions`` interleaved rounds."""
    images = image_pair(resolution, 0)
    runs = [backend.prepare(net.extract(arch, recalibrate=None).fuse().eval(), images) for arch in archs]
    for _ in range(max(warmup, 1)):  # a new network's first calls pay one-off setup
        for run in runs:
            run()
    times: list[list[float]] = [[] for _ in archs]
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repetitions):  # rounds: a drifting machine biases no sub-network against another
            for i, run in enumerate(runs):
                t0 = clock()
                run()
                times[i].append((clock() - t0) * 1e3)
    finally:
        if gc_was_enabled:
            gc.enable()
    return [statistics.median(t) for t in times]
