"""Latency lookup tables: profile once per device, then predict any sub-network's latency in microseconds.

The tables are plain data (``table``, ``catalog``, ``family``); the measuring code (``backends``, ``profile``,
``timing``) depends on them, never the reverse, and is imported only when one of its names is asked for here.
"""

from typing import Any

from easnet_search.latency.catalog import (
    ResolutionNotProfiled,
    TableCatalog,
    TableEntry,
    UnknownDevice,
    list_tables,
    resolve_table,
)
from easnet_search.latency.family import TableFamily
from easnet_search.latency.resize import ResizeCost, ResizeNotMeasured
from easnet_search.latency.table import Calibration, LatencyTable, TableError

__all__ = [
    "BACKENDS",
    "Calibration",
    "LatencyTable",
    "OnnxRuntimeBackend",
    "ResizeCost",
    "ResizeNotMeasured",
    "ResolutionNotProfiled",
    "TableCatalog",
    "TableEntry",
    "TableError",
    "TableFamily",
    "TorchBackend",
    "UnknownDevice",
    "list_tables",
    "make_backend",
    "measure_arch",
    "profile_table",
    "resolve_table",
]

#: the measuring names, by the module that defines them (imported on first use: ``__getattr__``)
_MEASURING = {
    "BACKENDS": "backends",
    "OnnxRuntimeBackend": "backends",
    "TorchBackend": "backends",
    "make_backend": "backends",
    "profile_table": "profile",
    "measure_arch": "timing",
}


def __getattr__(name: str) -> Any:
    """The measuring names, imported when first asked for (the data model above never needs them)."""
    if name in _MEASURING:
        import importlib

        return getattr(importlib.import_module(f"easnet_search.latency.{_MEASURING[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
