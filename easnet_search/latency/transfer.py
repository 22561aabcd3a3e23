"""Few-shot transfer of latency tables to a new machine: a shipped table's per-operation times, adapted by a
handful of whole sub-networks measured here (``easnet onboard``).

What moves between machines is not one level but the balance between kinds of operation: AMX makes the
convolutions of the full-resolution units cheap and leaves the cost volumes and the deformable refinement as
they were; AVX2 does the opposite. So the model (after HELP, NeurIPS 2021, and LitePred, NSDI 2024: a source
predictor adapted with tens of measurements, not a new profile) gives each group of operations (``group_of``)
its own factor, shared by every run resolution, and each resolution its own level and overhead:

    measured(arch, R) ~= level_R * sum_g factor_g * source_g(arch, R) + overhead_R

fitted in relative error by alternating ridge least squares that pulls the factors towards one common ratio, the
ridge strength chosen by leave-one-out. The adapted table is the source's entries scaled by their group's
factor and level, with the overhead as its calibration's intercept: a plain table every other part reads.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from easnet_search.arch import Arch
from easnet_search.latency.keys import arch_keys
from easnet_search.latency.table import STATISTIC, Calibration, LatencyTable
from easnet_search.stereo import format_resolution

log = logging.getLogger(__name__)

#: the groups of operations that get their own factor
GROUPS: tuple[str, ...] = (
    "block/u0",
    "block/u1",
    "block/u2",
    "block/u3",
    "volume",
    "aggregation",
    "refine/half",
    "refine/full",
)
#: ridge strengths tried (relative to the data's scale); leave-one-out picks one
RIDGES: tuple[float, ...] = (0.003, 0.03, 0.3, 3.0)
ALS_ROUNDS = 6


def group_of(key: str) -> str:
    """The group of a table entry: its feature unit, the cost volumes and regressions, the aggregation, or one
    refinement stage."""
    parts = key.split("/")
    if parts[0] == "block":
        return f"block/{parts[1]}"
    if parts[0] in ("cost", "regress"):
        return "volume"
    if parts[0] == "aggregation":
        return "aggregation"
    return key  # refine/half, refine/full


def group_sums(table: LatencyTable, arch: Arch) -> np.ndarray:
    """``arch``'s raw milliseconds on ``table`` per group (``GROUPS`` order)."""
    out = np.zeros(len(GROUPS))
    index = {g: i for i, g in enumerate(GROUPS)}
    for key in arch_keys(arch):
        out[index[group_of(key)]] += table.entries[key][STATISTIC]
    return out


@dataclass(frozen=True)
class Sample:
    """One sub-network measured end to end here at one run resolution."""

    arch: Arch
    resolution: tuple[int, int]
    measured_ms: float


@dataclass(frozen=True)
class TransferModel:
    """Per-group factors, per-resolution levels and overheads fitted on ``n`` samples."""

    factors: tuple[float, ...]
    levels: Mapping[str, float]
    overheads: Mapping[str, float]
    ridge: float
    n: int
    loo_mape: float  #: leave-one-out mean absolute percentage error of the fit (%)

    def predict(self, source: LatencyTable, arch: Arch, resolution: tuple[int, int]) -> float:
        """Predicted milliseconds of ``arch`` at ``resolution`` from ``source`` (a table at that resolution)."""
        res = format_resolution(resolution)
        return float(self.levels[res] * group_sums(source, arch) @ np.asarray(self.factors) + self.overheads[res])

    def adapt(self, source: LatencyTable, samples: Sequence[Sample] = ()) -> LatencyTable:
        """``source`` (at a resolution this model was fitted at) with its entries scaled to this machine and the
        overhead as its calibration: ``adapted.predict(arch) == self.predict(source, arch, R)``."""
        res = format_resolution(source.resolution)
        level = self.levels[res]
        scale = {g: level * f for g, f in zip(GROUPS, self.factors)}
        entries = {}
        for key, entry in source.entries.items():
            k = scale[group_of(key)]
            entries[key] = {name: (value * k if name.endswith("_ms") else value) for name, value in entry.items()}
        used = [
            {"arch": s.arch.to_json(), "measured_ms": s.measured_ms}
            for s in samples
            if format_resolution(s.resolution) == res
        ]
        calibration = Calibration(1.0, float(self.overheads[res]), len(used), tuple(used))
        return LatencyTable(dict(source.meta), entries, calibration, None, source.name)

    def to_json(self) -> dict:
        """What a table records of the model it was adapted with."""
        return {
            "groups": dict(zip(GROUPS, (round(f, 5) for f in self.factors))),
            "levels": {k: round(v, 5) for k, v in self.levels.items()},
            "overheads_ms": {k: round(v, 3) for k, v in self.overheads.items()},
            "ridge": self.ridge,
            "n": self.n,
            "loo_mape": round(self.loo_mape, 2),
        }


def _design(sources: Mapping[str, LatencyTable], samples: Sequence[Sample]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    x = np.array([group_sums(sources[format_resolution(s.resolution)], s.arch) for s in samples])
    y = np.array([s.measured_ms for s in samples], dtype=float)
    return x, y, [format_resolution(s.resolution) for s in samples]


def _fit(x: np.ndarray, y: np.ndarray, res: list[str], ridge: float) -> tuple[np.ndarray, dict, dict]:
    """Alternating least squares in relative error: the factors with the levels fixed (ridge towards their
    common ratio), then each resolution's level and overhead with the factors fixed."""
    names = sorted(set(res))
    w = 1.0 / y  # relative error: a 10 ms miss on a 100 ms network weighs as 100 ms on a 1 s one
    rho = float(np.median(y / x.sum(axis=1)))
    factors = np.full(x.shape[1], rho)
    levels = dict.fromkeys(names, 1.0)
    overheads = dict.fromkeys(names, 0.0)
    active = x.sum(axis=0) > 0  # a group no sample runs keeps the common ratio
    for _ in range(ALS_ROUNDS):
        lv = np.array([levels[r] for r in res])
        oh = np.array([overheads[r] for r in res])
        a = (x * lv[:, None] * w[:, None])[:, active]
        b = (y - oh) * w
        scale = math.sqrt(ridge * float(np.mean(a**2)) * len(y))
        a_aug = np.vstack([a, scale * np.eye(a.shape[1])])
        b_aug = np.concatenate([b, scale * np.full(a.shape[1], rho)])
        solved, *_ = np.linalg.lstsq(a_aug, b_aug, rcond=None)
        factors[active] = np.maximum(solved, 0.05 * rho)
        base = x @ factors
        for r in names:
            m = np.array([q == r for q in res])
            wm = w[m] ** 2
            if r == names[0]:  # its level stays 1 (one scale overall): its overhead only
                overheads[r] = float(np.sum((y[m] - base[m]) * wm) / np.sum(wm)) if m.sum() >= 3 else 0.0
            elif m.sum() >= 5:  # enough points for a level and an overhead of its own
                design = np.stack([base[m], np.ones(m.sum())], axis=1) * w[m, None]
                (lvl, off), *_ = np.linalg.lstsq(design, y[m] * w[m], rcond=None)
                levels[r], overheads[r] = (float(lvl), float(off)) if lvl > 0 else (levels[r], 0.0)
            else:  # a few points: a level alone, through the origin
                levels[r] = float(np.sum(y[m] * base[m] * wm) / np.sum(base[m] ** 2 * wm))
                overheads[r] = 0.0
    return factors, levels, overheads


def _predict(x: np.ndarray, res: list[str], factors: np.ndarray, levels: dict, overheads: dict) -> np.ndarray:
    return np.array([levels[r] for r in res]) * (x @ factors) + np.array([overheads[r] for r in res])


def fit_transfer(sources: Mapping[str, LatencyTable], samples: Sequence[Sample]) -> TransferModel:
    """The ``TransferModel`` of ``samples`` over ``sources`` (``"HxW"`` -> the source table at that resolution),
    its ridge strength chosen by leave-one-out relative error."""
    if len(samples) < 3:
        raise ValueError(f"a transfer needs at least 3 measured sub-networks, got {len(samples)}")
    missing = {format_resolution(s.resolution) for s in samples} - set(sources)
    if missing:
        raise ValueError(f"no source table at {sorted(missing)} (have {sorted(sources)})")
    x, y, res = _design(sources, samples)
    best: tuple[float, float] | None = None
    for ridge in RIDGES:
        errors = []
        for i in range(len(y)):
            keep = np.arange(len(y)) != i
            if res[i] not in {r for r, k in zip(res, keep) if k}:
                continue  # the only sample of its resolution: nothing to predict it from
            f, lv, oh = _fit(x[keep], y[keep], [r for r, k in zip(res, keep) if k], ridge)
            errors.append(abs(_predict(x[i : i + 1], [res[i]], f, lv, oh)[0] / y[i] - 1))
        score = 100 * float(np.mean(errors)) if errors else math.inf
        log.debug("transfer ridge %g: leave-one-out MAPE %.2f %%", ridge, score)
        if best is None or score < best[1]:
            best = (ridge, score)
    assert best is not None
    factors, levels, overheads = _fit(x, y, res, best[0])
    return TransferModel(tuple(float(f) for f in factors), levels, overheads, best[0], len(y), best[1])
