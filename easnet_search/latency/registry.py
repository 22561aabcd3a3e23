"""Where latency tables live and how a name finds one.

Shipped tables are ``latency_tables/*.json`` at the top of the repository (installed inside the package as
``easnet_search/latency_tables``). More folders come from ``extra_dirs`` or the ``EASNET_TABLES_DIR``
environment variable (``os.pathsep``-separated); a table there shadows a shipped one of the same name.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

from easnet_search.latency.profile import device_model
from easnet_search.latency.table import LatencyTable, TableError

log = logging.getLogger(__name__)

TABLES_ENV = "EASNET_TABLES_DIR"
#: tie-breaks of ``default_table`` after "profiled on this very CPU/GPU model"
DEFAULT_PREFERENCE: tuple[tuple[str, str], ...] = (("backend", "torch"), ("dtype", "bfloat16"))
DEFAULT_RESOLUTION = (540, 960)


def shipped_dir() -> Path:
    """The folder of the tables shipped with the project."""
    return Path(__file__).resolve().parents[1] / "latency_tables"


def table_dirs(extra_dirs: Sequence[str | os.PathLike[str]] = ()) -> list[Path]:
    """Folders searched for tables, later ones shadowing earlier ones: shipped, ``EASNET_TABLES_DIR``, extras."""
    dirs = [shipped_dir()]
    dirs += [Path(p) for p in os.environ.get(TABLES_ENV, "").split(os.pathsep) if p]
    dirs += [Path(p) for p in extra_dirs]
    return dirs


def list_tables(extra_dirs: Sequence[str | os.PathLike[str]] = ()) -> list[LatencyTable]:
    """Every valid table in ``table_dirs`` by name (an invalid file is skipped with a warning)."""
    found: dict[str, LatencyTable] = {}
    for folder in table_dirs(extra_dirs):
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.json")):
            try:
                found[path.stem] = LatencyTable.load(path)
            except TableError as exc:
                log.warning("skipping %s", exc)
    return [found[name] for name in sorted(found)]


def resolve_table(
    name_or_path: str | os.PathLike[str], extra_dirs: Sequence[str | os.PathLike[str]] = ()
) -> LatencyTable:
    """The table of that name (see ``list_tables``) or at that path; ``TableError`` lists the known names."""
    text = str(name_or_path)
    if text.endswith(".json") or os.sep in text or Path(text).is_file():
        return LatencyTable.load(text)
    tables = {t.name: t for t in list_tables(extra_dirs)}
    if text not in tables:
        known = ", ".join(tables) or "none"
        raise TableError(f"unknown latency table {text!r}; known tables: {known} (or give the path of a table file)")
    return tables[text]


def default_table(
    device: str = "cpu",
    resolution: tuple[int, int] | None = None,
    extra_dirs: Sequence[str | os.PathLike[str]] = (),
) -> LatencyTable:
    """The table to use for ``device`` here: profiled on this device model if there is one, then PyTorch, bf16,
    and at ``resolution`` (default 540x960 if several)."""
    kind = "cuda" if device.startswith("cuda") else "cpu"
    tables = [t for t in list_tables(extra_dirs) if str(t.meta["device"]).split(":")[0] == kind]
    if resolution is not None:
        tables = [t for t in tables if t.resolution == tuple(resolution)]
    if not tables:
        where = f" at {resolution[0]}x{resolution[1]}" if resolution else ""
        raise TableError(f"no latency table for {kind}{where}; profile one with `easnet profile --device {device}`")
    here = device_model(device)

    def rank(t: LatencyTable) -> tuple:
        prefs = tuple(t.meta.get(k) != v for k, v in DEFAULT_PREFERENCE)
        return (t.meta["device_model"] != here, *prefs, t.resolution != DEFAULT_RESOLUTION, t.name)

    return min(tables, key=rank)
