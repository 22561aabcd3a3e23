"""What the catalog knows of a loaded latency table: the ``Table`` protocol every table satisfies, its
``TableEntry`` (fingerprint, family, latency range), the lookup errors, and the rule for a validated table."""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from easnet_search.arch import Arch
from easnet_search.latency.table_bounds import TableError

#: the resolution chosen when a device has tables at several and none is asked for
DEFAULT_RESOLUTION = (540, 960)
#: a table is "validated" when at least this share of its held-out sub-networks measured within +/-10 %
VALIDATED_SHARE = 0.9
_FAMILY_SUFFIX = re.compile(r"-\d+x\d+$")


class Table(Protocol):
    """What the catalog, the search and the service need of any latency table: ``LatencyTable``, or a test's fake
    (``TableCatalog(parse=...)``); building a Pareto front needs a ``LatencyTable`` itself."""

    @property
    def name(self) -> str: ...
    @property
    def resolution(self) -> tuple[int, int]: ...
    @property
    def meta(self) -> dict[str, Any]: ...
    @property
    def validation(self) -> dict[str, Any] | None: ...
    def predict(self, arch: Arch) -> float: ...
    def resize_ms(self, camera: tuple[int, int]) -> float: ...
    def fastest(self) -> tuple[Arch, float]: ...
    def slowest(self) -> tuple[Arch, float]: ...
    def to_json(self) -> dict[str, Any]: ...
    def save(self, path: str | os.PathLike[str]) -> None: ...


class UnknownDevice(TableError, LookupError):
    """No table, family or device of that name; ``known`` lists the table names."""

    def __init__(self, device: str, known: Sequence[str], families: Sequence[str], devices: Sequence[str]) -> None:
        self.device = device
        self.known = list(known)
        shown = ", ".join(self.known) if self.known else "none (profile one with `easnet profile`)"
        extra = ""
        if families:
            extra += f"; families: {', '.join(families)}"
        if devices:
            extra += f"; devices: {', '.join(devices)}"
        super().__init__(f"unknown device {device!r}; known latency tables: {shown}{extra}")


class ResolutionNotProfiled(TableError):
    """The device has tables, but none at the resolution asked for, or several equally good ones."""

    def __init__(self, device: str, message: str) -> None:
        self.device = device
        super().__init__(message)


def table_family(name: str) -> str:
    """A table's name without a trailing ``-HxW``."""
    return _FAMILY_SUFFIX.sub("", name)


def table_fingerprint(table: Table) -> str:
    """SHA-256 of the table's canonical JSON (changes whenever its content does)."""
    return hashlib.sha256(json.dumps(table.to_json(), sort_keys=True, default=str).encode()).hexdigest()


def is_validated(table: Table) -> bool:
    """Whether ``table``'s end-to-end validation put at least ``VALIDATED_SHARE`` of its sub-networks within 10 %."""
    share = (table.validation or {}).get("within_10pct")
    return isinstance(share, (int, float)) and share >= VALIDATED_SHARE


#: precisions whose answers are not the accuracy model's: a table of them is the default for no device
QUANTIZED_DTYPES = frozenset({"int8"})


def is_quantized(table: Table) -> bool:
    """Whether ``table`` times quantized (INT8) graphs: their EPE moves by up to 0.18 px (BENCHMARKS "INT8"),
    which the accuracy model does not predict, so they are chosen by name only (no accuracy given away unasked)."""
    return str((getattr(table, "meta", None) or {}).get("dtype")) in QUANTIZED_DTYPES


@dataclass(frozen=True)
class TableEntry:
    """A loaded latency table with what the catalog derives from it once."""

    table: Table
    fingerprint: str
    #: "shipped" (the package's folder or EASNET_TABLES_DIR), "local" (upload and extra folders) or "file"
    source: str
    fastest_ms: float
    slowest_ms: float
    path: Path | None = None

    @classmethod
    def of(cls, table: Table, source: str, path: Path | None = None) -> TableEntry:
        """The entry of ``table``, computing its fingerprint and latency range."""
        fastest, slowest = table.fastest()[1], table.slowest()[1]
        return cls(table, table_fingerprint(table), source, float(fastest), float(slowest), path)

    @property
    def name(self) -> str:
        """The table's name."""
        return self.table.name

    @property
    def family(self) -> str:
        """The table's name without ``-HxW``."""
        return table_family(self.table.name)

    @property
    def resolution(self) -> tuple[int, int]:
        """``(H, W)`` the table was profiled at."""
        h, w = self.table.resolution
        return int(h), int(w)
