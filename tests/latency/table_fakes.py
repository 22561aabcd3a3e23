"""A latency table built from a formula, for tests that need a valid table without profiling."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from easnet_search.latency import LatencyTable, machine
from easnet_search.latency.keys import all_keys


def fake_ms(key: str) -> float:
    """A made-up but structured latency: blocks grow with kernel and expand ratio, finer scales cost more."""
    parts = key.split("/")
    if parts[0] == "block":
        unit, k, e = int(parts[1][1:]), int(parts[3][1:]), int(parts[4][1:])
        return (4 - unit) * (0.5 + 0.1 * k * e) * (1.3 if parts[2] == "first" else 1.0)
    if parts[0] in ("cost", "regress"):
        return 3.0 / (1 + int(parts[1][1:]))
    if parts[0] == "aggregation":
        return 10.0 * int(parts[1][1:])
    return 7.0  # refinement


def fake_key(model: str = "Test CPU", backend: str = "torch") -> dict[str, Any]:
    """The machine key of a fake table measured on a ``model`` CPU with this machine's ``backend`` release."""
    return {
        "vendor": "TestVendor",
        "model": model,
        "features": ["avx2"],
        "cores": 1,
        "backend": backend,
        "backend_version": machine.backend_version(backend),
    }


def pin_machine(monkeypatch: Any, model: str = "Test CPU") -> None:
    """Act as the machine of ``fake_key(model)`` (its CPU model string too)."""
    key = {k: v for k, v in fake_key(model).items() if k not in ("backend", "backend_version")}
    monkeypatch.setenv(machine.KEY_ENV, json.dumps(key))
    monkeypatch.setattr(machine, "machine_model", lambda kind: model)


def fake_table_json(
    resolution: tuple[int, int] = (96, 192), speed: float = 1.0, validated: bool = True, **meta: Any
) -> dict[str, Any]:
    """The JSON object of a complete, valid table; ``speed`` 2 makes every entry twice as fast."""
    entries = {
        k: {"mean_ms": fake_ms(k) / speed, "std_ms": 0.1, "median_ms": fake_ms(k) / speed, "count": 5}
        for k in all_keys()
    }
    base = {
        "device": "cpu",
        "device_model": "Test CPU",
        "backend": "torch",
        "dtype": "float32",
        "resolution": list(resolution),
        "threads": 1,
        "torch": "2.x",
        "onnxruntime": "1.x",
        "date": "2026-12-14T00:00:00+00:00",
        "warmup": 1,
        "repetitions": 5,
    }
    base.update(meta)
    base.setdefault("machine_key", fake_key(str(base["device_model"]), str(base["backend"])))
    return {
        "schema": "easnet-latency-table",
        "version": 1,
        "meta": base,
        "statistic": "median_ms",
        "entries": entries,
        "calibration": {"method": "linear", "slope": 1.5, "intercept": 2.0, "n": 4, "samples": []},
        "validation": {"n": 4, "within_10pct": 1.0 if validated else 0.5, "mape": 3.0, "kendall_tau": 0.9},
    }


def write_fake_table(
    folder: Path, name: str, resolution: tuple[int, int] = (96, 192), speed: float = 1.0, validated: bool = True,
    **meta: Any,
) -> Path:  # fmt: skip
    """Write a fake table ``folder/name.json`` and return its path."""
    path = folder / f"{name}.json"
    LatencyTable.from_json(fake_table_json(resolution, speed, validated, **meta), str(path)).save(path)
    return path
