"""Latency lookup tables: profile once per device, then predict any sub-network's latency in microseconds."""

from easnet_search.latency.backends import BACKENDS, OnnxRuntimeBackend, TorchBackend, make_backend
from easnet_search.latency.catalog import (
    ResolutionNotProfiled,
    TableCatalog,
    TableEntry,
    UnknownDevice,
    list_tables,
    resolve_table,
)
from easnet_search.latency.family import TableFamily
from easnet_search.latency.profile import profile_table
from easnet_search.latency.resize import ResizeCost, ResizeNotMeasured
from easnet_search.latency.table import Calibration, LatencyTable, TableError
from easnet_search.latency.timing import measure_arch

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
