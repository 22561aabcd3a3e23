"""Small fakes of the service's heavy parts: a latency table, the search, the builder, and an app built on them."""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.testclient import TestClient

from easnet_search.arch import DEPTH_CHOICES, EXPAND_CHOICES, KERNEL_CHOICES, SCALE_CHOICES, Arch
from easnet_search.io import atomic_write_bytes
from easnet_search.latency.catalog import TableCatalog
from easnet_search.latency.resize import ResizeNotMeasured
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.find import SubnetChoice
from easnet_search.service import Settings, create_app
from easnet_search.service.builder import IR_BIN_FILE, IR_XML_FILE, ONNX_FILE, WEIGHTS_FILE
from easnet_search.service.services import Services

FAKE_FORMAT = "fake-latency-table/1"
RES = (96, 192)
UNIFORM = [
    Arch.uniform(k, w, d, s) for k, w, d, s in product(KERNEL_CHOICES, EXPAND_CHOICES, DEPTH_CHOICES, SCALE_CHOICES)
]


@dataclass(frozen=True)
class FakeTable:
    """A latency table whose latency is a simple function of the arch, scaled by ``scale``."""

    name: str
    resolution: tuple[int, int] = RES
    scale: float = 1.0
    meta: dict[str, Any] = field(default_factory=dict)
    validation: dict[str, Any] | None = None

    def predict(self, arch: Arch) -> float:
        """Latency in ms: 10 + sum over active blocks of k * e / 4 + 5 per scale, times ``scale``."""
        cost = 10.0 + sum(arch.ks[i] * arch.e[i] / 4 for i in arch.active_blocks()) + 5.0 * arch.s
        return cost * self.scale

    def resize_ms(self, camera: tuple[int, int]) -> float:
        """A fake measures no resizes: it serves its own resolution only."""
        raise ResizeNotMeasured(f"{self.name} has no resize cost measured")

    def fastest(self) -> tuple[Arch, float]:
        """The fastest uniform arch."""
        arch = min(UNIFORM, key=self.predict)
        return arch, self.predict(arch)

    def slowest(self) -> tuple[Arch, float]:
        """The slowest uniform arch."""
        arch = max(UNIFORM, key=self.predict)
        return arch, self.predict(arch)

    def to_json(self) -> dict[str, Any]:
        """The fake's file format."""
        return {
            "format": FAKE_FORMAT,
            "resolution": list(self.resolution),
            "scale": self.scale,
            "meta": self.meta,
            "validation": self.validation,
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the JSON atomically."""
        atomic_write_bytes(path, json.dumps(self.to_json()).encode())


def parse_fake_table(doc: dict[str, Any], source: str, name: str) -> FakeTable:
    """A ``FakeTable`` called ``name`` from its JSON; ``ValueError`` naming the problem otherwise."""
    if doc.get("format") != FAKE_FORMAT:
        raise ValueError(f"{source}: format must be {FAKE_FORMAT!r}, got {doc.get('format')!r}")
    res = doc.get("resolution")
    if not (isinstance(res, list) and len(res) == 2 and all(isinstance(v, int) and v >= 48 for v in res)):
        raise ValueError(f"{source}: resolution must be [H, W] ints >= 48, got {res!r}")
    scale = doc.get("scale", 1.0)
    if not isinstance(scale, (int, float)) or not scale > 0:
        raise ValueError(f"{source}: scale must be a positive number")
    meta = doc.get("meta") or {}
    if not isinstance(meta, dict):
        raise ValueError(f"{source}: meta must be an object")
    return FakeTable(name, (res[0], res[1]), float(scale), meta, doc.get("validation"))


def fake_choice(table: Any, arch: Arch, epe: float, ms: float, params: int, flops: int) -> SubnetChoice:
    """A search result of ``table`` (what the real search returns, with invented figures)."""
    return SubnetChoice(arch, epe, ms, params, flops, table.name, tuple(table.resolution))


class Counter:
    """A thread-safe call counter."""

    def __init__(self) -> None:
        self.calls: list[Any] = []
        self._lock = threading.Lock()

    def add(self, item: Any) -> None:
        """Record one call."""
        with self._lock:
            self.calls.append(item)

    def __len__(self) -> int:
        return len(self.calls)


class FakeSearch:
    """The slowest uniform arch within the budget (slower = more accurate here)."""

    def __init__(self, delay: float = 0.0) -> None:
        self.delay = delay
        self.counter = Counter()

    def __call__(self, table: FakeTable, budget_ms: float) -> SubnetChoice:
        """Search; ``NoFeasibleArch`` when nothing fits."""
        self.counter.add((table.name, budget_ms))
        time.sleep(self.delay)
        feasible = [a for a in UNIFORM if table.predict(a) <= budget_ms]
        if not feasible:
            raise NoFeasibleArch(budget_ms, table.fastest()[1], table.name)
        arch = max(feasible, key=lambda a: (table.predict(a), a.id))
        ms = table.predict(arch)
        return fake_choice(table, arch, 100.0 / ms, ms, 1000 + int(ms), 10_000 + int(ms))


class FakeBuild:
    """Writes placeholder files of ``size`` bytes (arch-dependent content) instead of extracting and exporting."""

    def __init__(
        self,
        size: int = 1000,
        delay: float = 0.0,
        fail: bool = False,
        gate: threading.Event | None = None,
        exports_gate: threading.Event | None = None,
    ) -> None:
        self.size = size
        self.delay = delay
        self.fail = fail
        self.gate = gate  # when given, every build waits for it (after setting ``started``)
        self.exports_gate = exports_gate  # when given, the exports wait for it (after the weights are published)
        self.published = threading.Event()
        self.started = threading.Event()
        self.counter = Counter()
        self.openvino = Counter()  # the archs built with an OpenVINO IR

    def __call__(
        self,
        arch: Arch,
        resolution: tuple[int, int],
        folder: Path,
        run_resolution: tuple[int, int] | None = None,
        openvino: bool = False,
        on_weights: Callable[[], None] | None = None,
    ) -> None:
        """Write ``weights.safetensors`` and ``model.onnx`` into ``folder`` (``run_resolution``: as the builder
        takes it for a camera larger than the table), and with ``openvino`` the IR's two files; ``on_weights()``
        between the weights and the rest, as the builder calls it."""
        self.counter.add(arch.id)
        self.started.set()
        if self.gate is not None and not self.gate.wait(30):
            raise TimeoutError("the test never opened the build gate")
        time.sleep(self.delay)
        seed = f"{arch.id}{resolution}".encode()
        atomic_write_bytes(folder / WEIGHTS_FILE, (b"W" + seed) * (self.size // (len(seed) + 1) + 1))
        if on_weights is not None:
            on_weights()
            self.published.set()
        if self.exports_gate is not None and not self.exports_gate.wait(30):
            raise TimeoutError("the test never opened the exports gate")
        if self.fail:
            raise RuntimeError("build failed half-way")
        atomic_write_bytes(folder / ONNX_FILE, (b"O" + seed) * (self.size // (len(seed) + 1) + 1))
        if openvino:
            self.openvino.add(arch.id)
            atomic_write_bytes(folder / IR_XML_FILE, b"<net>" + seed + b"</net>")
            atomic_write_bytes(folder / IR_BIN_FILE, (b"B" + seed) * (self.size // (len(seed) + 1) + 1))


@dataclass
class Fakes:
    """The fakes behind one app, for assertions."""

    search: FakeSearch
    build: FakeBuild
    loads: Counter


def default_tables() -> list[FakeTable]:
    """Two shipped fakes: a CPU and a slower board at the same resolution, plus the board at another one."""
    return [
        FakeTable("cpu-fake", meta={"device": "cpu", "backend": "onnxruntime", "dtype": "fp32"}, validation={"n": 5}),
        FakeTable("board-fake", scale=3.0, meta={"device": "board", "backend": "torch"}),
        FakeTable("board-fake-192x384", resolution=(192, 384), scale=9.0, meta={"device": "board", "backend": "torch"}),
    ]


def make_app(
    tmp_path: Path,
    *,
    build: FakeBuild | None = None,
    search: FakeSearch | None = None,
    tables: Sequence[FakeTable] | None = None,
    gate: threading.Event | None = None,
    fail_loading: bool = False,
    calibrate: Any = None,
    **overrides: Any,
) -> tuple[FastAPI, Fakes]:
    """An app with fake services, state under ``tmp_path``; ``gate`` holds loading back until set."""
    # answers wait for their (instant, fake) builds unless a test says otherwise: most tests are about the files
    base = {"data_dir": tmp_path / "data", "worker_threads": 4, "recalibrate": 0, "answer_wait_s": 30}
    settings = Settings(**{**base, **overrides})
    fakes = Fakes(search or FakeSearch(), build or FakeBuild(), Counter())
    shipped_dir = tmp_path / "shipped-tables"
    shipped_dir.mkdir(parents=True, exist_ok=True)
    for table in default_tables() if tables is None else tables:
        table.save(shipped_dir / f"{table.name}.json")

    def loader(s: Settings) -> Services:
        fakes.loads.add(s)
        if gate is not None:
            gate.wait(10)
        if fail_loading:
            raise OSError("supernet file is unreadable")
        catalog = TableCatalog([shipped_dir], s.extra_tables_dirs, s.resolved_upload_dir, parse=parse_fake_table)
        catalog.load()
        return Services(
            catalog=catalog,
            search=fakes.search,
            build=fakes.build,
            supernet_id="f" * 64,
            recalibrate=s.recalibrate,
            calibrate=calibrate,
        )

    return create_app(settings, loader=loader), fakes


def wait_ready(client: TestClient, timeout: float = 10.0, allow_no_tables: bool = False) -> None:
    """Poll ``/readyz`` until it answers 200 (or, with ``allow_no_tables``, says only that tables are missing)."""
    deadline = time.monotonic() + timeout
    while True:
        r = client.get("/readyz")
        if r.status_code == 200 or (allow_no_tables and r.json().get("status") == "no-tables"):
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"not ready after {timeout} s: {r.status_code} {r.text}")
        time.sleep(0.01)


def leftovers(root: Path) -> list[Path]:
    """Temporary files or folders of interrupted writes under ``root``."""
    return [p for p in root.rglob("*") if p.name.endswith(".tmp") or p.name.startswith((".staging-", ".trash-"))]


def real_table_json(resolution: tuple[int, int] = RES, device: str = "cpu", backend: str = "torch") -> dict[str, Any]:
    """A valid ``easnet-latency-table`` document (invented times that grow with kernel, width and unit)."""
    from easnet_search.latency.keys import all_keys
    from easnet_search.latency.table import SCHEMA, STATISTIC, VERSION

    def ms(key: str) -> float:
        parts = key.split("/")
        if parts[0] == "block":
            unit, k, e = int(parts[1][1:]), int(parts[3][1:]), int(parts[4][1:])
            return 0.05 * k * e / (unit + 1) * (1.5 if parts[2] == "first" else 1.0)
        if parts[0] == "aggregation":
            return 2.0 * int(parts[1][1:])
        return 0.5

    entries = {k: {"mean_ms": ms(k), "std_ms": 0.01, "median_ms": ms(k), "count": 5} for k in all_keys()}
    meta = {
        "device": device,
        "device_model": "test CPU",
        "backend": backend,
        "dtype": "float32",
        "resolution": list(resolution),
        "threads": 1,
        "torch": "2.x",
        "onnxruntime": "1.x",
        "date": "2026-01-01",
        "warmup": 1,
        "repetitions": 5,
    }
    validation = {"n": 4, "within_10pct": 0.75, "mape": 6.5, "kendall_tau": 0.8}
    return {"schema": SCHEMA, "version": VERSION, "meta": meta, "statistic": STATISTIC, "entries": entries,
            "calibration": None, "validation": validation}  # fmt: skip
