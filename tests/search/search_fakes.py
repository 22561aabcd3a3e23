"""Small stand-ins for latency tables and accuracy models, and synthetic accuracy CSVs, for the search tests."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from easnet_search.arch import Arch

#: per-unit cost weight of one block (k^2 + 8) * e, and a per-scale-count term (ms)
UNIT_WEIGHT = (0.004, 0.003, 0.002, 0.001)
SCALE_MS = {2: 1.0, 3: 1.5, 4: 2.5}


#: cost of one refinement stage
REFINE_MS = 0.02


def fake_latency_ms(arch: Arch) -> float:
    """A latency-like function of the arch: a fixed per-S cost, per-block costs growing with k and e, and a cost per
    refinement stage."""
    total = SCALE_MS[arch.s] + REFINE_MS * arch.r
    for i in arch.active_blocks():
        total += UNIT_WEIGHT[i // 4] * (arch.ks[i] ** 2 + 8) * arch.e[i]
    return total


class FakeTable:
    """A latency model with the ``LatencyTable`` surface the search uses (exact fastest / slowest)."""

    def __init__(self, name: str = "fake-cpu-96x192", resolution: tuple[int, int] = (96, 192), scale: float = 1.0):
        self.name = name
        self.resolution = resolution
        self.scale = scale
        self.calls = 0
        self.meta = {"device": "fake", "backend": "torch", "dtype": "fp32", "resolution": list(resolution)}
        self.validation = {"n": 20, "within_10pct": 0.95, "mape": 3.2, "kendall_tau": 0.91}

    def predict(self, arch: Arch) -> float:
        """Predicted latency (ms)."""
        self.calls += 1
        return self.scale * fake_latency_ms(arch)

    __call__ = predict

    def fastest(self) -> tuple[Arch, float]:
        """The smallest sub-network (all costs grow with every choice)."""
        arch = Arch.uniform(3, 2, 2, 2, r=0)
        return arch, self.predict(arch)

    def slowest(self) -> tuple[Arch, float]:
        """The largest sub-network."""
        arch = Arch.largest()
        return arch, self.predict(arch)


class PlainLatency:
    """A latency model without ``fastest``: only ``__call__``."""

    def __call__(self, arch: Arch) -> float:
        """Predicted latency (ms)."""
        return fake_latency_ms(arch)


def synthetic_epe(arch: Arch) -> float:
    """An EPE-like function: lower with more scales, depth, refinement stages and wider / larger blocks, with
    diminishing returns."""
    cap = 0.0
    for i in arch.active_blocks():
        unit = i // 4
        cap += (1.0 + 0.5 * unit) * (0.6 + 0.1 * arch.ks[i]) * np.sqrt(arch.e[i])
    return float(2.0 + 6.0 * np.exp(-cap / 12.0) + 0.4 * (4 - arch.s) + 0.3 * (2 - arch.r) + 0.05 * (arch.ks[0] == 5))


class FakeAccuracy:
    """An accuracy model computing ``synthetic_epe`` exactly; counts archs scored."""

    def __init__(self) -> None:
        self.scored = 0
        self.batches = 0

    def predict(self, archs: Sequence[Arch]) -> np.ndarray:
        """``[N]`` EPE."""
        self.scored += len(archs)
        self.batches += 1
        return np.array([synthetic_epe(a) for a in archs])


def write_accuracy_csv(path: Path, n: int, seed: int = 0, noise: float = 0.05) -> Path:
    """An accuracy CSV in the ``easnet accuracy-dataset`` format with ``synthetic_epe`` + noise."""
    rng = np.random.default_rng(seed)
    archs = [Arch.preset(p) for p in ("L", "M", "S")]
    while len(archs) < n:
        a = Arch.sample(rng).canonical()
        if a not in archs:
            archs.append(a)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["arch", "arch_id", "source", "epe", "d1", "bad3", "seconds"])
        for i, a in enumerate(archs):
            epe = synthetic_epe(a) + noise * rng.standard_normal()
            src = "preset" if i < 3 else "random"
            w.writerow([json.dumps(a.canonical().to_json()), a.id, src, f"{epe:.5f}", "1.0", "2.0", "0.5"])
    return path


def linear_predictor(n: int = 300, seed: int = 0):  # -> AccuracyPredictor
    """A least-squares linear ``AccuracyPredictor`` of ``synthetic_epe`` (fast: no scikit-learn, no FLOP counts)."""
    from easnet_search.search.encoding import features
    from easnet_search.search.predictor import AccuracyPredictor

    rng = np.random.default_rng(seed)
    archs = [Arch.sample(rng) for _ in range(n)]
    x = features(archs)
    y = np.array([synthetic_epe(a) for a in archs])
    mean, scale = x.mean(0), x.std(0)
    scale = np.where(scale > 0, scale, 1.0)
    xs = (x - mean) / scale
    coef = np.linalg.lstsq(np.column_stack([xs, np.ones(n)]), (y - y.mean()) / y.std(), rcond=None)[0]
    model = {"kind": "linear", "coef": coef[:-1], "intercept": float(coef[-1])}
    return AccuracyPredictor(model, mean, scale, float(y.mean()), float(y.std()), "0" * 64)


def _table_ms(key: str) -> float:
    """Per-operation latency of a fake table, by entry name (``easnet_search.latency.keys``)."""
    parts = key.split("/")
    if parts[0] == "block":
        unit, k, e = int(parts[1][1:]), int(parts[3][1:]), int(parts[4][1:])
        return UNIT_WEIGHT[unit] * (k * k + 8) * e * (1.2 if parts[2] == "first" else 1.0)
    if parts[0] in ("cost", "regress"):
        return 0.05
    if parts[0] == "aggregation":
        return 0.3 * int(parts[1][1:])
    return 0.2  # refinement


def write_table(
    folder: Path, name: str, resolution: tuple[int, int], device: str = "cpu", model: str = "Fake CPU"
) -> Path:
    """Write a valid latency table ``folder/name.json`` whose entries follow ``_table_ms``."""
    from easnet_search.latency import LatencyTable
    from easnet_search.latency.keys import all_keys

    entries = {k: {"mean_ms": _table_ms(k), "std_ms": 0.01, "median_ms": _table_ms(k), "count": 3} for k in all_keys()}
    doc = {
        "schema": "easnet-latency-table",
        "version": 1,
        "meta": {
            "device": device,
            "device_model": model,
            "backend": "torch",
            "dtype": "float32",
            "resolution": list(resolution),
            "threads": 2,
            "torch": "2.x",
            "onnxruntime": "1.x",
            "date": "2026-12-14T00:00:00+00:00",
            "warmup": 1,
            "repetitions": 3,
        },
        "statistic": "median_ms",
        "entries": entries,
        "calibration": {"method": "linear", "slope": 1.0, "intercept": 0.5, "n": 3, "samples": []},
        "validation": {"n": 12, "within_10pct": 0.92, "mape": 4.5, "kendall_tau": 0.88},
    }
    path = folder / f"{name}.json"
    LatencyTable.from_json(doc, str(path), name=name).save(path)
    return path
