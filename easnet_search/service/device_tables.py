"""The latency tables of the service: uploads of tables profiled elsewhere (name and content checks, the
conflict rule, the atomic write, under one lock), recalibration of this machine's tables, and how far this
machine is now from when each of them was measured (``MachineChecks``)."""

from __future__ import annotations

import asyncio
import json
import logging
import re
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from easnet_search.latency.catalog import TableCatalog
from easnet_search.latency.entry import TableEntry
from easnet_search.service.handlers import (
    CalibrationUnavailable,
    NotCalibratable,
    TableExists,
    TableNotFound,
    TableRejected,
    UploadsUnavailable,
)
from easnet_search.service.settings import Settings, pixel_limit_problem

if TYPE_CHECKING:
    from easnet_search.latency.entry import Table
    from easnet_search.service.offload import Offload
    from easnet_search.service.services import Services

log = logging.getLogger(__name__)

#: matched with ``fullmatch``: ``$`` alone would accept a trailing newline (``nl%0A`` made the file ``nl\n.json``)
TABLE_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")
TABLE_NAME_RULE = "1-128 characters from A-Z a-z 0-9 . _ -, starting with a letter or digit"


#: ``measure(resolution, dtype)``: this machine's fingerprint (``easnet_search.latency.fingerprint``)
MeasureFn = Callable[[tuple[int, int], str], dict[str, Any]]


def calibratable(table: Table) -> str | None:
    """Why ``table`` cannot be calibrated on this machine (None: it can): only a CPU table of this machine's key."""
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


@dataclass(frozen=True)
class Uploaded:
    """A stored upload: the catalog's entry for it, whether it replaced a table, and where it was written."""

    entry: TableEntry
    replaced: bool
    path: Path


def parse_upload_body(name: str, raw: bytes) -> dict[str, Any]:
    """The JSON object of an upload of table ``name``; ``TableRejected`` for a bad name or a body that is not one."""
    if not TABLE_NAME_RE.fullmatch(name):
        raise TableRejected(f"table name {name!r} is not accepted: use {TABLE_NAME_RULE}")
    try:
        doc: Any = json.loads(raw)
    except (UnicodeDecodeError, ValueError) as exc:
        raise TableRejected(f"the body is not JSON ({exc}); send the table file written by easnet profile") from exc
    except RecursionError as exc:
        raise TableRejected("the body nests too deeply to be a latency table; send what easnet profile wrote") from exc
    if not isinstance(doc, dict):
        raise TableRejected(f"the body must be a JSON object (a latency table), got {type(doc).__name__}")
    return doc


async def upload_table(
    catalog: TableCatalog,
    offload: Offload,
    settings: Settings,
    lock: asyncio.Lock,
    name: str,
    raw: bytes,
    replace: bool = False,
) -> Uploaded:
    """Check ``raw`` as latency table ``name`` and write it into the upload folder (an existing table is replaced
    only with ``replace``); raises ``TableRejected``, ``UploadsUnavailable`` or ``TableExists``."""
    doc = parse_upload_body(name, raw)
    try:
        table = await offload.io(catalog.parse, doc, f"upload {name!r}", name)
    except ValueError as exc:
        raise TableRejected(f"not a valid latency table: {exc}") from exc
    except (TypeError, KeyError, IndexError, AttributeError) as exc:  # the parser should have said TableError
        log.warning("LatencyTable.from_json raised %s instead of TableError", type(exc).__name__, exc_info=True)
        raise TableRejected(f"not a valid latency table: {type(exc).__name__}: {exc}") from exc
    too_large = pixel_limit_problem(table.resolution, settings, "the table's resolution")
    if too_large is not None:  # every build for it would run at that size
        raise TableRejected(too_large)
    if catalog.upload_dir is None:
        raise UploadsUnavailable("this server has no upload folder for latency tables")
    async with lock:  # the check and the write as one step: two uploads of a name cannot both "add" it
        await offload.io(catalog.refresh)
        path = catalog.upload_dir / f"{name}.json"
        current = catalog.get(name)
        exists = current is not None or path.exists()
        if exists and not replace:
            kind = current.source if current is not None else "local"
            raise TableExists(
                f"a {kind} latency table {name!r} exists; pass ?replace=true to replace it "
                "(an uploaded table shadows a shipped one of the same name)"
            )
        await offload.io(path.parent.mkdir, 0o777, True, True)
        await offload.io(table.save, path)
        await offload.io(catalog.load)
    log.info("%s latency table %s (%s)", "replaced" if exists else "added", name, path)
    entry = catalog.get(name)
    if entry is None:  # the folder scan did not pick it up under this name: describe the upload itself
        entry = TableEntry.of(table, "local", path)
    return Uploaded(entry, exists, path)


async def calibrate_here(
    catalog: TableCatalog,
    services: Services,
    offload: Offload,
    lock: asyncio.Lock,
    name: str,
    repetitions: int = 3,
) -> dict[str, Any]:
    """Refit table ``name`` on this machine now, one at a time; raises ``TableNotFound``, ``NotCalibratable``."""
    entry = catalog.get(name)
    if entry is None:
        raise TableNotFound(f"no latency table {name!r}; GET /devices lists them")
    why = calibratable(entry.table)
    if why is not None:
        raise NotCalibratable(why)
    if services.calibrate is None or catalog.upload_dir is None:
        raise CalibrationUnavailable("this server cannot calibrate tables")
    async with lock:
        return await offload.cpu(calibrate_and_store, services, catalog, entry.table, repetitions)


def calibrate_and_store(
    services: Services, catalog: TableCatalog, table: Table, repetitions: int = 3
) -> dict[str, Any]:
    """Recalibrate ``table`` here, write it into the upload folder and reload the catalog; the refit's figures."""
    if services.calibrate is None or catalog.upload_dir is None:
        raise CalibrationUnavailable("this server cannot calibrate tables")
    new, figures = services.calibrate(table, repetitions)
    catalog.upload_dir.mkdir(parents=True, exist_ok=True)
    path = catalog.upload_dir / f"{table.name}.json"
    new.save(path)
    catalog.load()
    log.info(
        "calibrated %s in %.1f s: within +/-10 %% %.0f %% -> %.0f %% (slope %.4f)",
        table.name,
        figures["seconds"],
        100 * figures["before"]["within_10pct"],
        100 * figures["after"]["within_10pct"],
        figures["slope"],
    )
    return {"name": table.name, "path": str(path), **figures}


def calibrate_on_start(services: Services, catalog: TableCatalog) -> None:
    """``EASNET_CALIBRATE_ON_START``: refit every table of this machine, one after the other, in the background."""
    for table in catalog.tables():
        if calibratable(table) is None:
            try:
                calibrate_and_store(services, catalog, table)
            except Exception:  # noqa: BLE001 - a failed calibration keeps the old one; never kill the service
                log.exception("calibrating %s at start failed; it keeps its calibration", table.name)
