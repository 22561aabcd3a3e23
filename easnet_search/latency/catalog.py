"""The one way from a device name to a latency table: ``TableCatalog.resolve(device, resolution)``.

The catalog reads every ``*.json`` table of its folders, later folders shadowing earlier ones of the same name:
the shipped folder (``latency_tables/`` at the top of the repository, installed inside the package), the
folders of ``EASNET_TABLES_DIR`` (``os.pathsep``-separated), the service's upload folder, and extra folders.
A file that is not a valid table is skipped with a logged reason; it never hides the others.

``resolve`` accepts exactly: a table name (``cpu-xeon-2c-torch-bf16-540x960``), a table family, i.e. a name
without its ``-HxW`` (``cpu-xeon-2c-torch-bf16``), a ``meta.device`` value (``cpu``, ``cuda``, ``cuda:0``), or,
where the caller allows it, the path of a table file. The CLI, the HTTP service and the Python API all use it.
For a search, ``resolve_family(device, camera)`` gives the tables of one family a camera resolution can run at
(``easnet_search.latency.family``).
"""

from __future__ import annotations

import json
import logging
import os
import re
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from easnet_search.latency import machine
from easnet_search.latency.entry import (
    DEFAULT_RESOLUTION,
    ResolutionNotProfiled,
    Table,
    TableEntry,
    UnknownDevice,
    is_quantized,
    is_validated,
    table_family,
)
from easnet_search.latency.family import TableFamily, pick_family, single
from easnet_search.latency.folders import env_dirs, shipped_dir
from easnet_search.latency.table import LatencyTable
from easnet_search.stereo import format_resolution

log = logging.getLogger(__name__)

_DEVICE_KIND = re.compile(r"^(cpu|cuda)(:\d+)?$")


#: ``(JSON object, source for messages, table name) -> table``; raises ``ValueError`` for an invalid table
ParseTable = Callable[[Any, str, str], Table]


def _parse_latency_table(doc: Any, source: str, name: str) -> Table:
    return LatencyTable.from_json(doc, source, name=name)


class TableCatalog:
    """The latency tables of a list of folders, reloaded when a folder changes; thread-safe."""

    def __init__(
        self,
        shipped_dirs: Sequence[str | os.PathLike[str]] | None = None,
        local_dirs: Sequence[str | os.PathLike[str]] = (),
        upload_dir: str | os.PathLike[str] | None = None,
        parse: ParseTable = _parse_latency_table,
    ) -> None:
        self.shipped_dirs = (
            [Path(d) for d in shipped_dirs] if shipped_dirs is not None else [shipped_dir(), *env_dirs()]
        )
        self.upload_dir = Path(upload_dir) if upload_dir is not None else None
        uploads = [self.upload_dir] if self.upload_dir is not None else []
        self.local_dirs = [*uploads, *(Path(d) for d in local_dirs)]
        self.parse = parse
        self._entries: dict[str, TableEntry] = {}
        self._signature: tuple[tuple[str, int], ...] | None = None
        self._lock = threading.Lock()

    @property
    def dirs(self) -> list[Path]:
        """Every folder searched, later ones shadowing earlier ones."""
        return [*self.shipped_dirs, *self.local_dirs]

    # loading -------------------------------------------------------------------------------------
    def load(self) -> None:
        """(Re)read every folder now."""
        with self._lock:
            self._signature = self._dir_signature()
            entries: dict[str, TableEntry] = {}
            for source, folders in (("shipped", self.shipped_dirs), ("local", self.local_dirs)):
                for folder in folders:
                    for path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
                        table = self._read(path)
                        if table is not None:
                            entries[path.stem] = TableEntry.of(table, source, path)
            self._entries = entries
        log.info("latency tables: %s", ", ".join(sorted(entries)) or "none")

    def _read(self, path: Path) -> Table | None:
        """The table in ``path``, or None (logged) when the file is not a valid table."""
        try:
            return self.parse(json.loads(path.read_text()), str(path), path.stem)
        except (OSError, UnicodeDecodeError, RecursionError, json.JSONDecodeError) as exc:
            log.warning("skipping %s: not readable as JSON (%s)", path, exc)
        except ValueError as exc:
            log.warning("skipping %s", exc)
        return None

    def changed(self) -> bool:
        """Whether a folder changed since the last load (or nothing was loaded yet)."""
        return self._signature is None or self._dir_signature() != self._signature

    def refresh(self) -> None:
        """Reload if a folder changed (e.g. an upload by another worker process)."""
        if self.changed():
            self.load()

    def _dir_signature(self) -> tuple[tuple[str, int], ...]:
        sig = []
        for d in self.dirs:
            try:
                sig.append((str(d), os.stat(d).st_mtime_ns))
            except OSError:
                sig.append((str(d), -1))
        return tuple(sig)

    # listing -------------------------------------------------------------------------------------
    def _loaded(self) -> None:
        # the first use loads; later reloads are explicit (``refresh``), so a server decides where file I/O runs
        if self._signature is None:
            self.load()

    def entries(self) -> list[TableEntry]:
        """Every table, by name."""
        self._loaded()
        entries = self._entries
        return [entries[n] for n in sorted(entries)]

    def tables(self) -> list[Table]:
        """Every table, by name."""
        return [e.table for e in self.entries()]

    def names(self) -> list[str]:
        """The table names, sorted."""
        return [e.name for e in self.entries()]

    def get(self, name: str) -> TableEntry | None:
        """The table called ``name``, or None."""
        self._loaded()
        return self._entries.get(name)

    # resolving -----------------------------------------------------------------------------------
    def resolve(
        self, device: str | None = None, resolution: Sequence[int] | None = None, allow_paths: bool = True
    ) -> TableEntry:
        """The table for ``device`` (default: this machine's CPU) at ``resolution`` (default: the device's).

        ``device`` is a table name, a table family, a ``meta.device`` value or (with ``allow_paths``) a table
        file. Among several candidates, a float one wins over an INT8 one, then the one measured on a machine
        with this machine's key (else the closest key, ``latency.machine``), then one at 540x960, then a validated one, then the fastest (its fastest
        sub-network); two equally suitable ones are
        an error for a named device, and decided by name for the default (which must always answer). Raises ``UnknownDevice`` or ``ResolutionNotProfiled``
        (both ``TableError``).
        """
        strict = device is not None
        device = "cpu" if device is None else str(device)
        res = None if resolution is None else (int(resolution[0]), int(resolution[1]))
        if allow_paths and _looks_like_path(device):
            table = LatencyTable.load(device)
            entry = TableEntry.of(table, "file", Path(device))
            if res is not None and entry.resolution != res:
                raise ResolutionNotProfiled(
                    device, f"table file {device} is profiled at {format_resolution(entry.resolution)}, not "
                    f"{format_resolution(res)}",
                )  # fmt: skip
            return entry
        entries = self.entries()
        exact = self._entries.get(device)
        if exact is not None and (res is None or exact.resolution == res):
            return exact
        candidates = _candidates(entries, device, exact)
        if not candidates:
            raise UnknownDevice(
                device,
                [e.name for e in entries],
                sorted({e.family for e in entries} - {e.name for e in entries}),
                sorted({str(e.table.meta.get("device")) for e in entries if e.table.meta.get("device") is not None}),
            )
        return _pick(device, candidates, res, strict)

    def resolve_family(
        self, device: str | None = None, camera: Sequence[int] | None = None, allow_paths: bool = True
    ) -> TableFamily:
        """The ``TableFamily`` (``easnet_search.latency.family``) of the run resolutions ``device`` offers a
        ``camera`` pair: a table file, or a table name without a camera or with its own resolution, fixes the run
        resolution; a family, a device, or a table name with another camera (its family) offers every table at or
        below the camera (default 540x960). ``UnknownDevice`` or ``ResolutionNotProfiled``."""
        dev = "cpu" if device is None else str(device)
        cam = None if camera is None else (int(camera[0]), int(camera[1]))
        exact = self.get(dev)
        if allow_paths and _looks_like_path(dev):
            return single(dev, self.resolve(dev, None, allow_paths), cam)
        if exact is not None and (cam is None or cam == exact.resolution):
            return single(dev, exact, cam)
        entries = self.entries()
        candidates = _candidates(entries, dev, exact)
        if not candidates:
            self.resolve(dev, None, allow_paths)  # raises UnknownDevice naming the known tables
        return pick_family(dev, candidates, cam)


def _looks_like_path(text: str) -> bool:
    return text.endswith(".json") or os.sep in text or (os.altsep is not None and os.altsep in text)


def _candidates(entries: Iterable[TableEntry], device: str, exact: TableEntry | None) -> list[TableEntry]:
    """The tables ``device`` can mean: its name's family, the family it names, or the tables of a device."""
    entries = list(entries)
    family = table_family(exact.name) if exact is not None else device
    found = [e for e in entries if e.family == family]
    if found:
        return found
    found = [e for e in entries if str(e.table.meta.get("device")) == device]
    if found or not _DEVICE_KIND.match(device):
        return found
    return [e for e in entries if machine.device_kind(e.table.meta.get("device")) == machine.device_kind(device)]


def _rank(entry: TableEntry) -> tuple[float | bool, ...]:
    """Smaller is better: not quantized (``is_quantized``: INT8 changes the EPE the accuracy model predicts),
    measured on a machine with this machine's key (else the closest key), at the default resolution, validated."""
    return (
        is_quantized(entry.table),
        machine.key_distance(entry.table.meta),
        entry.resolution != DEFAULT_RESOLUTION,
        not is_validated(entry.table),
    )


def _pick(device: str, candidates: list[TableEntry], res: tuple[int, int] | None, strict: bool) -> TableEntry:
    """The best candidate at ``res``; ``ResolutionNotProfiled`` when none is at it or (``strict``) two tie.

    Tables at one resolution compete on speed (their fastest sub-network): of several backends a deployment
    takes the fastest. Tables at different resolutions never do, since a lower resolution is always faster.
    """
    matching = candidates if res is None else [e for e in candidates if e.resolution == res]
    if res is not None and not matching:
        offered = ", ".join(f"{e.name} ({format_resolution(e.resolution)})" for e in candidates)
        raise ResolutionNotProfiled(
            device,
            f"no latency table of {device!r} is profiled at {format_resolution(res)} (available: {offered}); "
            "latencies hold only at the resolution a table was measured at: choose one of those, or profile the "
            f"device at {format_resolution(res)} with `easnet profile`",
        )
    best = min(_rank(e) for e in matching)
    top = sorted((e for e in matching if _rank(e) == best), key=lambda e: e.name)
    if strict and len({e.resolution for e in top}) > 1:
        tied = ", ".join(f"{e.name} ({format_resolution(e.resolution)})" for e in top)
        where = "" if res is None else f" at {format_resolution(res)}"
        raise ResolutionNotProfiled(
            device, f"device {device!r} has several equally suitable latency tables{where} ({tied}); "
            "give a resolution, or name one table as the device",
        )  # fmt: skip
    at = top[0].resolution  # the default device decides between resolutions by name, so that it always answers
    return min((e for e in top if e.resolution == at), key=lambda e: (round(e.fastest_ms, 3), e.name))


def resolve_table(device: str | None = None, resolution: Sequence[int] | None = None) -> LatencyTable:
    """The table ``TableCatalog().resolve`` picks for ``device`` at ``resolution`` (the Python API's lookup)."""
    return TableCatalog().resolve(device, resolution).table  # type: ignore[return-value]


def list_tables() -> list[LatencyTable]:
    """Every table of the default folders (shipped and ``EASNET_TABLES_DIR``), by name."""
    return TableCatalog().tables()  # type: ignore[return-value]
