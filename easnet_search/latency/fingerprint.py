"""A machine fingerprint: a sub-second micro-benchmark of the operations that dominate the network, stored in a
table when it is profiled or calibrated, and re-run to tell how far this machine, now, is from that moment.

The operations: a GEMM and a channels-last 3x3 convolution in the table's precision, a bilinear ``grid_sample``
at the network's 1/3-scale feature size for the table's resolution, and a memory copy. Their times move with
what moves a whole network's (clock, contention, page reclaim on a VM), at a fraction of the cost of measuring
one: ``check_machine`` says whether predictions can be trusted as they are or want ``easnet onboard --quick``.
"""

from __future__ import annotations

import datetime as dt
import gc
import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from easnet_search.latency.entry import Table
from easnet_search.latency.folders import calibrate_hint

FINGERPRINT_VERSION = 1
#: how far off (either way) the machine may be before a warning: the tables' own validation bar is +/-10 %
WARN_RATIO = 0.20


def _ops(resolution: tuple[int, int], dtype: str) -> dict[str, Callable[[], object]]:
    h, w = max(resolution[0] // 3, 16), max(resolution[1] // 3, 16)
    g = torch.Generator().manual_seed(0)
    low = torch.bfloat16 if dtype == "bfloat16" else torch.float32
    a = torch.randn(512, 1152, generator=g).to(low)
    b = torch.randn(1152, 512, generator=g).to(low)
    conv = torch.nn.Conv2d(32, 32, 3, padding=1).eval().to(memory_format=torch.channels_last)
    x = torch.randn(1, 32, h, w, generator=g).contiguous(memory_format=torch.channels_last)
    feat = torch.randn(1, 32, h, w, generator=g)
    grid = torch.rand(1, h, w, 2, generator=g) * 2 - 1
    big = torch.randn(8 * 1024 * 1024, generator=g)  # 32 MB

    def run_conv() -> object:
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == "bfloat16"):
            return conv(x)

    return {
        "gemm": lambda: a @ b,
        "conv3x3": run_conv,
        "grid_sample": lambda: F.grid_sample(feat, grid, mode="bilinear", align_corners=True),
        "memcopy": big.clone,
    }


def measure_fingerprint(resolution: tuple[int, int], dtype: str = "float32", repeats: int = 7) -> dict[str, Any]:
    """Median milliseconds of each fingerprint operation (after a warm-up), with what and when it measured."""
    ops = _ops(resolution, dtype)
    times: dict[str, list[float]] = {name: [] for name in ops}
    for run in ops.values():
        run()
        run()
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):  # rounds: a drifting machine biases no operation against another
            for name, run in ops.items():
                t0 = time.perf_counter()
                run()
                times[name].append((time.perf_counter() - t0) * 1e3)
    finally:
        if gc_was_enabled:
            gc.enable()
    return {
        "version": FINGERPRINT_VERSION,
        "resolution": list(resolution),
        "dtype": dtype,
        "threads": torch.get_num_threads(),
        "measured_at": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "ops_ms": {name: statistics.median(t) for name, t in times.items()},
    }


@dataclass(frozen=True)
class MachineCheck:
    """How this machine compares now with the moment a table was profiled or calibrated."""

    table: str
    ratio: float | None  #: geometric mean of now / then over the operations (> 1: slower now); None: nothing stored
    ops_ratio: dict[str, float]
    stored_at: str | None

    @property
    def off(self) -> bool:
        """Whether the machine is more than ``WARN_RATIO`` off the table's moment."""
        return self.ratio is not None and abs(self.ratio - 1.0) > WARN_RATIO

    def message(self) -> str:
        """One line for a user."""
        if self.ratio is None:
            return (
                f"{self.table} stores no machine fingerprint, so this machine's speed is not checked against it; "
                f"a calibrated copy stores one: {calibrate_hint(self.table)}"
            )
        pct = 100 * (self.ratio - 1.0)
        line = f"this machine runs {abs(pct):.0f} % {'slower' if pct > 0 else 'faster'} than when {self.table} was measured ({self.stored_at})"
        if self.off:
            line += f": predictions may be off by as much; refit them here: {calibrate_hint(self.table)}"
        return line

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"ratio": self.ratio, "ops_ratio": self.ops_ratio, "stored_at": self.stored_at, "off": self.off}


def compare(table_name: str, stored: dict[str, Any] | None, now: dict[str, Any]) -> MachineCheck:
    """The check of fingerprint ``now`` against ``stored`` (a table's ``meta["fingerprint"]``)."""
    if not isinstance(stored, dict) or not isinstance(stored.get("ops_ms"), dict):
        return MachineCheck(table_name, None, {}, None)
    ratios = {
        name: now["ops_ms"][name] / float(then)
        for name, then in stored["ops_ms"].items()
        if name in now["ops_ms"] and isinstance(then, int | float) and then > 0
    }
    if not ratios:
        return MachineCheck(table_name, None, {}, stored.get("measured_at"))
    ratio = math.exp(statistics.fmean(math.log(r) for r in ratios.values()))
    return MachineCheck(table_name, ratio, ratios, stored.get("measured_at"))


def check_machine(table: Table) -> MachineCheck:
    """Re-run the fingerprint at ``table``'s resolution and precision and compare with the one it stores."""
    stored = table.meta.get("fingerprint")
    if not isinstance(stored, dict):  # nothing to compare with: no micro-benchmark either
        return MachineCheck(table.name, None, {}, None)
    now = measure_fingerprint(table.resolution, str(table.meta.get("dtype", "float32")))
    return compare(table.name, stored, now)
