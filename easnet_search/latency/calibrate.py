"""Quick calibration on the machine where a table is used: re-measure a few sub-networks end to end and refit the
table's linear calibration (``easnet onboard --quick``, ``calibrate_table``).

A table's per-operation times hold their ratios from machine to machine far better than their level: the level
moves with the VM's state, the neighbours' load and the clock. A handful of whole-network measurements, spread
over the table's range and every refinement depth, put the level back in about a minute.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from easnet_search.arch import Arch
from easnet_search.latency.backends import Backend, table_backend
from easnet_search.latency.table import Calibration, LatencyTable
from easnet_search.latency.timing import time_archs

if TYPE_CHECKING:
    from easnet_search.supernet import EASNet

log = logging.getLogger(__name__)


#: calibrations kept in a table's history (older ones are dropped)
HISTORY_LIMIT = 20


def calibration_archs(table: LatencyTable) -> list[Arch]:
    """The sub-networks a quick calibration measures: L, M, S, the table's fastest and slowest, and M and L at the
    refinement depths the presets lack (so every ``r`` is measured once)."""
    archs = [Arch.preset(n) for n in ("L", "M", "S")]
    archs += [table.fastest()[0], table.slowest()[0]]
    archs += [Arch.preset("M").with_refinement(1), Arch.preset("L").with_refinement(0)]
    seen: set[str] = set()
    unique = []
    for a in archs:
        if a.id not in seen:
            seen.add(a.id)
            unique.append(a)
    return unique


def fit_calibration(
    raw: Sequence[float], measured: Sequence[float], samples: Sequence[dict[str, Any]] = ()
) -> Calibration:
    """Least-squares ``measured ~= slope * raw + intercept``; falls back to a ratio if the fit is not increasing."""
    from sklearn.linear_model import LinearRegression

    x = np.asarray(raw, dtype=float).reshape(-1, 1)
    y = np.asarray(measured, dtype=float)
    if len(y) == 0:
        return Calibration()
    if len(y) >= 2 and np.ptp(x) > 0:
        fit = LinearRegression().fit(x, y)
        slope, intercept = float(fit.coef_[0]), float(fit.intercept_)
        if slope > 0:
            return Calibration(slope, intercept, len(y), tuple(samples))
    return Calibration(float(np.median(y / x[:, 0])), 0.0, len(y), tuple(samples))


def validation_figures(predicted: Sequence[float], measured: Sequence[float]) -> dict[str, float]:
    """Share within +/-10 %, mean absolute percentage error, Kendall tau and worst error of predictions."""
    from scipy.stats import kendalltau

    p, m = np.asarray(predicted, dtype=float), np.asarray(measured, dtype=float)
    rel = np.abs(p - m) / m
    tau = float(kendalltau(p, m).statistic) if len(p) > 1 else float("nan")
    return {
        "n": len(p),
        "within_10pct": float(np.mean(rel <= 0.10)),
        "mape": float(100 * np.mean(rel)),
        "kendall_tau": tau if np.isfinite(tau) else 0.0,
        "max_abs_pct": float(100 * np.max(rel)),
    }


@dataclass(frozen=True)
class CalibrationReport:
    """A refitted table, and the measurements behind it with the old and the new predictions."""

    table: LatencyTable
    archs: tuple[Arch, ...]
    measured_ms: tuple[float, ...]
    before_ms: tuple[float, ...]  #: the old calibration's predictions
    after_ms: tuple[float, ...]  #: the new one's (fitted on these measurements: in-sample)
    seconds: float

    def figures(self) -> dict[str, Any]:
        """Share within +/-10 %, MAPE and Kendall tau before and after (after is in-sample), and the time taken."""
        return {
            "before": validation_figures(self.before_ms, self.measured_ms),
            "after": validation_figures(self.after_ms, self.measured_ms),
            "seconds": round(self.seconds, 1),
            "slope": self.table.calibration.slope,
            "intercept": self.table.calibration.intercept,
        }


def calibrate_table(
    table: LatencyTable,
    net: EASNet | None = None,
    backend: Backend | None = None,
    repetitions: int = 3,
    archs: Sequence[Arch] | None = None,
    clock: Callable[[], float] = time.perf_counter,
    fingerprint_machine: bool = True,
) -> CalibrationReport:
    """Measure ``archs`` (default: ``calibration_archs``) ``repetitions`` times each, in interleaved rounds, on
    ``backend`` (default: the table's own backend, device and dtype) and refit the calibration.

    The new table keeps everything else; its calibration records ``calibrated_at`` and the previous calibration
    at the head of ``history``, and (CPU tables, ``fingerprint_machine``) its meta the machine fingerprint of now. Nothing is written: save ``report.table`` (``LatencyTable.save`` is atomic).
    """
    if repetitions < 1:
        raise ValueError(f"repetitions must be >= 1, got {repetitions}")
    started = clock()
    table = table.unscaled()  # a level is for one search: the refit replaces the calibration it scaled
    if net is None:
        from easnet_search.supernet import EASNet

        net = EASNet.from_pretrained()
    meta = table.meta
    backend = backend if backend is not None else table_backend(meta)
    archs = list(archs) if archs is not None else calibration_archs(table)
    if not archs:
        raise ValueError("calibrate_table needs at least one sub-network to measure")
    measured = time_archs(net, backend, archs, table.resolution, repetitions, clock)
    fingerprint = None
    if fingerprint_machine and meta.get("device") == "cpu":
        from easnet_search.latency.fingerprint import measure_fingerprint

        fingerprint = measure_fingerprint(table.resolution, str(meta.get("dtype", "float32")))
    raw = [table.predict_raw(a) for a in archs]
    samples = [{"arch": a.to_json(), "raw_ms": r, "measured_ms": m} for a, r, m in zip(archs, raw, measured)]
    fitted = fit_calibration(raw, measured, samples)
    old = table.calibration
    previous = {
        "slope": old.slope,
        "intercept": old.intercept,
        "n": old.n,
        "calibrated_at": old.calibrated_at or meta.get("date"),
        "samples": list(old.samples),
    }
    now = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    new = dataclasses.replace(fitted, calibrated_at=now, history=(previous, *old.history)[:HISTORY_LIMIT])
    refitted = table.with_calibration(new)
    if fingerprint is not None:  # the machine's state these measurements describe
        refitted = refitted.with_meta(fingerprint=fingerprint)
    seconds = clock() - started
    log.info(
        "calibrated %s on %d sub-networks in %.1f s: slope %.4f -> %.4f",
        table.name,
        len(archs),
        seconds,
        old.slope,
        new.slope,
    )
    return CalibrationReport(
        refitted,
        tuple(archs),
        tuple(measured),
        tuple(table.predict(a) for a in archs),
        tuple(refitted.predict(a) for a in archs),
        seconds,
    )
