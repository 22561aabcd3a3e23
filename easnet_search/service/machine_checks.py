"""Machine checks: which tables this server can time (``calibratable``), and how far this machine is now from when
each of them was measured (``MachineChecks``, the fingerprint micro-benchmark, refreshed in the background)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from easnet_search.latency.entry import Table

log = logging.getLogger(__name__)

#: ``measure(resolution, dtype)``: this machine's fingerprint (``easnet_search.latency.fingerprint``)
MeasureFn = Callable[[tuple[int, int], str], dict[str, Any]]


def calibratable(table: Table) -> str | None:
    """Why ``table`` cannot be calibrated on this machine (None: it can): calibration measures here, so only a
    CPU table measured under this machine's key qualifies."""
    from easnet_search.latency.machine import here_for, key_of, measurable_here

    meta = table.meta
    if measurable_here(meta):
        return None
    key = key_of(meta)
    whose = "a machine it does not record" if key is None else key.describe()
    return (
        f"{table.name} was measured on {meta.get('device')} {whose}; calibration measures on this server "
        f"({here_for(meta).describe()}), so it only refits CPU tables of this machine's key (`easnet onboard` "
        "makes this machine's tables)"
    )


class MachineChecks:
    """The fingerprint check of each table of this machine, refreshed in the background at most every
    ``max_age_s`` (a check runs torch for a fraction of a second per resolution and precision)."""

    def __init__(self, max_age_s: float = 600.0) -> None:
        self.max_age_s = max_age_s
        self._checks: dict[str, tuple[float, dict[str, Any]]] = {}
        self._lock = threading.Lock()
        self._running = False

    def get(self, table: Table) -> dict[str, Any] | None:
        """The latest check of ``table`` (None until one ran, or for tables of other machines)."""
        found = self._checks.get(table.name)
        return None if found is None else found[1]

    def stale(self, tables: list[Table]) -> list[Table]:
        """The tables of this machine whose check is missing or older than ``max_age_s``."""
        now = time.monotonic()
        return [
            t
            for t in tables
            if calibratable(t) is None
            and (t.name not in self._checks or now - self._checks[t.name][0] > self.max_age_s)
        ]

    def refresh_in_background(self, tables: list[Table], executor: Executor, measure: MeasureFn | None = None) -> bool:
        """Start ``refresh`` in ``executor`` when a table of ``tables`` is stale (the answer does not wait for it);
        whether one was started."""
        if not self.stale(tables):
            return False
        executor.submit(self.refresh, tables, measure)
        return True

    def refresh(self, tables: list[Table], measure: MeasureFn | None = None) -> None:
        """Check every stale table (one refresh at a time; a second caller returns at once); ``measure(resolution,
        dtype)`` takes the fingerprint (default: in this process)."""
        from easnet_search.latency.fingerprint import compare, measure_fingerprint

        measure = measure if measure is not None else measure_fingerprint

        with self._lock:
            if self._running:
                return
            self._running = True
        try:
            measured: dict[tuple[tuple[int, int], str], dict[str, Any]] = {}
            for table in self.stale(tables):
                h, w = table.resolution
                key = ((int(h), int(w)), str(table.meta.get("dtype", "float32")))
                if key not in measured:
                    measured[key] = measure(key[0], key[1])
                check = compare(table.name, table.meta.get("fingerprint"), measured[key])
                self._checks[table.name] = (
                    time.monotonic(),
                    {**check.to_json(), "checked_at": measured[key]["measured_at"], "message": check.message()},
                )
        finally:
            self._running = False
