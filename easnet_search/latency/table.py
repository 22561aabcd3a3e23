"""Latency lookup tables: a versioned JSON file of timed operations that predicts any sub-network's latency.

A table holds, for one (device, backend, dtype, resolution), the time of every operation the search space
can produce (``keys.all_keys``). A sub-network's raw prediction is the sum of its operations' median times;
a linear calibration fitted on end-to-end measurements (``slope * raw + intercept``) covers what a plain sum
misses (framework overhead between operations, cache effects). Validation figures measured on held-out
sub-networks ride along in the file.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from easnet_search.arch import (
    DEPTH_CHOICES,
    EXPAND_CHOICES,
    KERNEL_CHOICES,
    NUM_BLOCKS,
    NUM_UNITS,
    REFINE_CHOICES,
    SCALE_CHOICES,
    Arch,
)
from easnet_search.io import atomic_write_bytes
from easnet_search.latency.keys import (
    aggregation_key,
    all_keys,
    arch_keys,
    block_key,
    cost_key,
    refine_keys,
    regress_key,
)
from easnet_search.latency.resize import ResizeCost
from easnet_search.latency.table_bounds import (
    MAX_SIDE,
    TableError,
    check_bounds,
    check_text,
)
from easnet_search.stereo import MIN_SIZE, format_resolution

SCHEMA = "easnet-latency-table"
VERSION = 1
#: the per-entry statistic a prediction sums (robust to the odd slow run on a shared machine)
STATISTIC = "median_ms"
ENTRY_FIELDS: tuple[str, ...] = ("mean_ms", "std_ms", "median_ms", "count")
META_FIELDS: dict[str, type | tuple[type, ...]] = {
    "device": str,
    "device_model": str,
    "backend": str,
    "dtype": str,
    "resolution": list,
    "threads": int,
    "torch": str,
    "onnxruntime": str,
    "date": str,
    "warmup": int,
    "repetitions": int,
}


def _number(source: str, where: str, value: Any, minimum: float | None = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise TableError(f"{source}: {where} must be a finite number, got {value!r}")
    if minimum is not None and value < minimum:
        raise TableError(f"{source}: {where} must be >= {minimum}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Calibration:
    """``measured ~= slope * raw + intercept``, fitted on ``n`` end-to-end measurements."""

    slope: float = 1.0
    intercept: float = 0.0
    n: int = 0
    samples: tuple[dict[str, Any], ...] = ()
    #: when ``easnet onboard --quick`` refitted it on this machine (ISO 8601 UTC; None: fitted while profiling)
    calibrated_at: str | None = None
    #: the calibrations it replaced, newest first (slope, intercept, n, calibrated_at, measurements)
    history: tuple[dict[str, Any], ...] = ()

    def apply(self, raw_ms: float) -> float:
        """The calibrated prediction for a raw sum."""
        return self.slope * raw_ms + self.intercept

    def scaled(self, ratio: float) -> Calibration:
        """This calibration with every prediction ``ratio`` times the original (slope and intercept scaled)."""
        if not (isinstance(ratio, int | float) and math.isfinite(ratio) and ratio > 0):
            raise ValueError(f"a level is a finite factor > 0, got {ratio!r}")
        return replace(self, slope=self.slope * ratio, intercept=self.intercept * ratio)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "method": "linear",
            "slope": self.slope,
            "intercept": self.intercept,
            "n": self.n,
            "samples": list(self.samples),
            **({"calibrated_at": self.calibrated_at} if self.calibrated_at else {}),
            **({"history": list(self.history)} if self.history else {}),
        }

    @classmethod
    def from_json(cls, data: Any, source: str) -> Calibration:
        """Validated ``Calibration`` from its JSON form."""
        if not isinstance(data, dict):
            raise TableError(f"{source}: 'calibration' must be an object or null, got {type(data).__name__}")
        if data.get("method") != "linear":
            raise TableError(f"{source}: calibration method must be 'linear', got {data.get('method')!r}")
        slope = _number(source, "calibration.slope", data.get("slope"), minimum=None)
        if slope <= 0:
            raise TableError(f"{source}: calibration.slope must be positive, got {slope}")
        intercept = _number(source, "calibration.intercept", data.get("intercept"), minimum=None)
        n = data.get("n", 0)
        if not isinstance(n, int) or n < 0:
            raise TableError(f"{source}: calibration.n must be a non-negative int, got {n!r}")
        samples = data.get("samples", [])
        if not isinstance(samples, list):
            raise TableError(f"{source}: calibration.samples must be a list")
        calibrated_at = data.get("calibrated_at")
        if calibrated_at is not None and not isinstance(calibrated_at, str):
            raise TableError(f"{source}: calibration.calibrated_at must be a date string, got {calibrated_at!r}")
        history = data.get("history", [])
        if not isinstance(history, list) or not all(isinstance(h, dict) for h in history):
            raise TableError(f"{source}: calibration.history must be a list of objects")
        return cls(slope, intercept, n, tuple(samples), calibrated_at, tuple(history))


@dataclass(frozen=True)
class LatencyTable:
    """Per-operation latencies of one (device, backend, dtype, resolution); ``table(arch)`` -> predicted ms."""

    meta: dict[str, Any]
    entries: dict[str, dict[str, float]]
    calibration: Calibration = field(default_factory=Calibration)
    validation: dict[str, Any] | None = None
    name: str = "table"
    path: Path | None = None
    #: what running below a camera's resolution adds (``easnet_search.latency.resize``; empty: not measured)
    resize: ResizeCost = field(default_factory=ResizeCost)

    # prediction ----------------------------------------------------------------------------------
    def _ms(self, key: str) -> float:
        return self.entries[key][STATISTIC]

    def predict_raw(self, arch: Arch) -> float:
        """The plain sum of ``arch``'s operations (ms)."""
        return sum(self._ms(k) for k in arch_keys(arch))

    def predict(self, arch: Arch) -> float:
        """Predicted end-to-end latency of ``arch`` in ms (calibrated sum)."""
        return self.calibration.apply(self.predict_raw(arch))

    def __call__(self, arch: Arch) -> float:
        return self.predict(arch)

    def resize_ms(self, camera: tuple[int, int]) -> float:
        """Milliseconds the in-graph resizes add for a ``camera`` pair (0 at the table's own resolution), scaled
        like the predictions by a machine level; ``ResizeNotMeasured`` when the table has no resize figures."""
        level = self.meta.get("level")
        ratio = float(level["ratio"]) if isinstance(level, dict) else 1.0
        return self.resize.ms(camera, self.resolution) * ratio

    def _extreme(self, pick: Any) -> tuple[Arch, float]:
        # the sum separates per unit, and calibration is increasing, so the extreme arch is built greedily
        best: tuple[Arch, float] | None = None
        for s in SCALE_CHOICES:
            ks, es, ds = [min(KERNEL_CHOICES)] * NUM_BLOCKS, [min(EXPAND_CHOICES)] * NUM_BLOCKS, []
            raw = self._ms(aggregation_key(s))
            raw += sum(self._ms(cost_key(i)) + self._ms(regress_key(i)) for i in range(s))
            picks = []  # per unit: the (ms, kernel, expand) of its first block and of the others
            for u in range(s):
                first = pick((self._ms(block_key(u, 0, k, e)), k, e) for k in KERNEL_CHOICES for e in EXPAND_CHOICES)
                rest = pick((self._ms(block_key(u, 1, k, e)), k, e) for k in KERNEL_CHOICES for e in EXPAND_CHOICES)
                d = pick((first[0] + (d - 1) * rest[0], d) for d in DEPTH_CHOICES)[1]
                ds.append(d)
                picks.append((first, rest))
                raw += first[0] + (d - 1) * rest[0]
            ds += [min(DEPTH_CHOICES)] * (NUM_UNITS - s)
            layout = Arch(ks=tuple(ks), e=tuple(es), d=tuple(ds), s=s)  # the depths chosen, blocks still to fill
            for u, p, i in layout.blocks():
                ks[i], es[i] = picks[u][0 if p == 0 else 1][1:]
            for r in REFINE_CHOICES:
                refined = raw + sum(self._ms(k) for k in refine_keys(r))
                candidate = (Arch(ks=tuple(ks), e=tuple(es), d=tuple(ds), s=s, r=r), refined)
                best = candidate if best is None else pick((best, candidate), key=lambda c: c[1])
        assert best is not None
        return best[0], self.calibration.apply(best[1])

    def fastest(self) -> tuple[Arch, float]:
        """The sub-network with the lowest predicted latency over the whole space, and that latency."""
        return self._extreme(min)

    def slowest(self) -> tuple[Arch, float]:
        """The sub-network with the highest predicted latency over the whole space, and that latency."""
        return self._extreme(max)

    @property
    def resolution(self) -> tuple[int, int]:
        """The input resolution ``(H, W)`` the table was profiled at."""
        h, w = self.meta["resolution"]
        return int(h), int(w)

    # persistence ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The file's JSON object."""
        return {
            "schema": SCHEMA,
            "version": VERSION,
            "meta": self.meta,
            "statistic": STATISTIC,
            "entries": self.entries,
            "calibration": self.calibration.to_json(),
            "validation": self.validation,
            **({"resize": self.resize.to_json()} if self.resize else {}),
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the table as JSON, atomically."""
        atomic_write_bytes(path, (json.dumps(self.to_json(), indent=1, allow_nan=False) + "\n").encode())

    @classmethod
    def from_json(cls, data: Any, source: str = "<table>", name: str | None = None) -> LatencyTable:
        """A validated table from its JSON object; ``TableError`` names ``source`` and the problem."""
        if not isinstance(data, dict):
            raise TableError(f"{source}: a latency table is a JSON object, got {type(data).__name__}")
        if data.get("schema") != SCHEMA:
            raise TableError(f"{source}: not a latency table (schema {data.get('schema')!r}, expected {SCHEMA!r})")
        if data.get("version") != VERSION:
            raise TableError(f"{source}: table version {data.get('version')!r} is not supported (expected {VERSION})")
        meta = data.get("meta")
        if not isinstance(meta, dict):
            raise TableError(f"{source}: 'meta' must be an object")
        for section in ("meta", "calibration", "validation", "resize"):
            check_bounds(source, section, data.get(section))
        for key, kind in META_FIELDS.items():
            if key not in meta:
                raise TableError(f"{source}: meta.{key} is missing")
            if not isinstance(meta[key], kind) or isinstance(meta[key], bool):
                raise TableError(f"{source}: meta.{key} must be {kind.__name__}, got {meta[key]!r}")
            if isinstance(meta[key], str):
                check_text(source, f"meta.{key}", meta[key])
        res = meta["resolution"]
        if len(res) != 2 or not all(
            isinstance(v, int) and not isinstance(v, bool) and MIN_SIZE <= v <= MAX_SIDE for v in res
        ):
            raise TableError(
                f"{source}: meta.resolution must be [H, W] with ints in {MIN_SIZE}..{MAX_SIDE}, got {res!r}"
            )
        level = meta.get("level")
        if level is not None and not (
            isinstance(level, dict) and _number(source, "meta.level.ratio", level.get("ratio")) > 0
        ):
            raise TableError(f"{source}: meta.level must be an object with a ratio > 0 (a table scaled by a level)")
        entries = data.get("entries")
        if not isinstance(entries, dict):
            raise TableError(f"{source}: 'entries' must be an object")
        missing = [k for k in all_keys() if k not in entries]
        if missing:
            raise TableError(f"{source}: {len(missing)} entries are missing, e.g. {missing[:3]}")
        unknown = [k for k in entries if k not in set(all_keys())]
        if unknown:
            raise TableError(f"{source}: unknown entries {unknown[:3]}")
        clean: dict[str, dict[str, float]] = {}
        for key, entry in entries.items():
            if not isinstance(entry, dict):
                raise TableError(f"{source}: entry {key!r} must be an object with {list(ENTRY_FIELDS)}")
            for f in ENTRY_FIELDS:
                if f not in entry:
                    raise TableError(f"{source}: entry {key!r} lacks {f!r}")
            clean[key] = {f: _number(source, f"entries[{key!r}].{f}", entry[f]) for f in ENTRY_FIELDS}
            if clean[key]["count"] < 1:
                raise TableError(f"{source}: entry {key!r} has count {entry['count']!r}; it was never measured")
        cal = data.get("calibration")
        calibration = Calibration() if cal is None else Calibration.from_json(cal, source)
        validation = data.get("validation")
        if validation is not None:
            if not isinstance(validation, dict):
                raise TableError(f"{source}: 'validation' must be an object or null")
            for f in ("n", "within_10pct", "mape", "kendall_tau"):
                _number(source, f"validation.{f}", validation.get(f), minimum=None)
        try:
            resize = ResizeCost.from_json(data.get("resize"), source)
        except ValueError as exc:
            raise TableError(str(exc)) from None
        return cls(meta, clean, calibration, validation, name or "table", resize=resize)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LatencyTable:
        """Read and validate a table file; errors name the file."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise TableError(f"{path}: no such latency table file") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise TableError(f"{path}: not readable as JSON ({exc})") from None
        return replace(cls.from_json(data, str(path), name=path.stem), path=path)

    def with_calibration(self, calibration: Calibration) -> LatencyTable:
        """A copy using ``calibration``."""
        return replace(self, calibration=calibration)

    def with_resize(self, resize: ResizeCost) -> LatencyTable:
        """A copy with ``resize`` costs."""
        return replace(self, resize=resize)

    def scaled(self, ratio: float, level: dict[str, Any] | None = None) -> LatencyTable:
        """A copy whose every prediction is ``ratio`` times this table's base (unscaled) prediction; ``meta["level"]``
        holds the factor and what the ``level`` argument says measured it. The entries are untouched, so a stored
        Pareto front still answers it."""
        base = self.unscaled()
        record = {**(level or {}), "ratio": float(ratio)}
        return replace(base, meta={**base.meta, "level": record}, calibration=base.calibration.scaled(ratio))

    def unscaled(self) -> LatencyTable:
        """This table without a level it was scaled by (itself when it has none)."""
        level = self.meta.get("level")
        if not isinstance(level, dict):
            return self
        meta = {k: v for k, v in self.meta.items() if k != "level"}
        return replace(self, meta=meta, calibration=self.calibration.scaled(1.0 / float(level["ratio"])))

    def with_meta(self, **changes: Any) -> LatencyTable:
        """A copy whose meta has ``changes`` applied."""
        return replace(self, meta={**self.meta, **changes})

    def with_validation(self, validation: dict[str, Any] | None) -> LatencyTable:
        """A copy carrying ``validation``."""
        return replace(self, validation=validation)

    def describe(self) -> dict[str, Any]:
        """Name, device, backend, resolution, latency range and validation figures (for listings)."""
        fastest, slowest = self.fastest()[1], self.slowest()[1]
        return {
            "name": self.name,
            "device": self.meta["device"],
            "device_model": self.meta["device_model"],
            "backend": self.meta["backend"],
            "dtype": self.meta["dtype"],
            "resolution": format_resolution(self.resolution),
            "threads": self.meta["threads"],
            "date": self.meta["date"],
            "latency_range_ms": [fastest, slowest],
            "validation": None
            if self.validation is None
            else {k: self.validation[k] for k in ("n", "within_10pct", "mape", "kendall_tau")},
        }
