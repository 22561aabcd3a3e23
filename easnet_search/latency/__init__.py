"""Latency lookup tables: profile once per device, then predict any sub-network's latency in microseconds."""

from easnet_search.latency.backends import BACKENDS, OnnxRuntimeBackend, TorchBackend, make_backend
from easnet_search.latency.profile import measure_arch, profile_table
from easnet_search.latency.registry import default_table, list_tables, resolve_table, table_dirs
from easnet_search.latency.table import Calibration, LatencyTable, TableError

__all__ = [
    "BACKENDS",
    "Calibration",
    "LatencyTable",
    "OnnxRuntimeBackend",
    "TableError",
    "TorchBackend",
    "default_table",
    "list_tables",
    "make_backend",
    "measure_arch",
    "profile_table",
    "resolve_table",
    "table_dirs",
]
