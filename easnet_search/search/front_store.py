"""Where Pareto fronts are stored and found: the fronts shipped with the package (``latency_tables/fronts/``)
and the user's front cache (``$EASNET_FRONTS_DIR``, default ``$XDG_CACHE_HOME/easnet/fronts``), each file named by
its table and the hashes of the table's entries and of the predictor (``front.front_file_name``)."""

from __future__ import annotations

import json
import logging
import os
import weakref
from collections.abc import Sequence
from pathlib import Path

from easnet_search.io import atomic_write_bytes
from easnet_search.latency.table import LatencyTable
from easnet_search.search.front import Front, entries_id, front_file_name, predictor_id
from easnet_search.search.scoring import AccuracyModel

log = logging.getLogger(__name__)


def shipped_fronts_dir() -> Path:
    """The fronts shipped with the package (for the shipped tables and predictor)."""
    return Path(__file__).resolve().parent.parent / "latency_tables" / "fronts"


def user_fronts_dir() -> Path:
    """Where fronts built on this machine are kept: ``$EASNET_FRONTS_DIR`` or ``$XDG_CACHE_HOME/easnet/fronts``."""
    if os.environ.get("EASNET_FRONTS_DIR"):
        return Path(os.environ["EASNET_FRONTS_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "easnet" / "fronts"


def default_front_dirs() -> list[Path]:
    """Where fronts are looked for: the shipped ones, the ``fronts/`` beside each ``EASNET_TABLES_DIR`` folder's
    tables (``easnet onboard -o DIR`` writes them there), and the user's front cache."""
    from easnet_search.latency.folders import env_dirs

    return [shipped_fronts_dir(), *(d / "fronts" for d in env_dirs()), user_fronts_dir()]


#: the default folders' index of each predictor object, so that repeated lookups from Python hash nothing
_INDEXES: weakref.WeakKeyDictionary[AccuracyModel, FrontIndex] = weakref.WeakKeyDictionary()


def stored_front(table: LatencyTable, predictor: AccuracyModel, dirs: Sequence[Path] | None = None) -> Front | None:
    """The stored front of ``table``'s entries and ``predictor``, or None (an unreadable file is skipped)."""
    if dirs is not None:
        return FrontIndex(predictor, dirs).get(table)
    try:
        index = _INDEXES.get(predictor)
    except TypeError:  # not weakly referenceable
        return FrontIndex(predictor).get(table)
    if index is None or index.dirs != default_front_dirs():  # $EASNET_FRONTS_DIR or $EASNET_TABLES_DIR changed
        index = _INDEXES[predictor] = FrontIndex(predictor)
    return index.get(table)


class FrontIndex:
    """Stored fronts for one predictor, read once per table content: ``index.get(table)`` in microseconds after
    the first call (the service keeps one; the predictor's hash is computed once)."""

    def __init__(self, predictor: AccuracyModel, dirs: Sequence[Path] | None = None) -> None:
        self.predictor = predictor
        self.predictor_id = predictor_id(predictor)
        self.dirs = list(dirs) if dirs is not None else default_front_dirs()
        self._fronts: dict[tuple[str, str], Front | None] = {}

    def get(self, table: LatencyTable) -> Front | None:
        """The stored front of ``table``'s entries, or None."""
        key = (table.name, entries_id(table))
        if key not in self._fronts or self._fronts[key] is None:  # a missing front may be built meanwhile
            self._fronts[key] = self._read(table, key[1])
        return self._fronts[key]

    def _read(self, table: LatencyTable, entries: str) -> Front | None:
        name = front_file_name(table.name, entries, self.predictor_id)
        for folder in self.dirs:
            path = Path(folder) / name
            try:
                front = Front.from_json(json.loads(path.read_text()), str(path))
            except FileNotFoundError:
                continue
            except (OSError, ValueError) as exc:
                log.warning("ignoring %s: %s", path, exc)
                continue
            if front.entries_id == entries and front.predictor_id == self.predictor_id:
                return front
        return None

    def loaded(self, table: LatencyTable) -> bool:
        """Whether ``table``'s front is in memory (``get`` reads no file for it)."""
        return self._fronts.get((table.name, entries_id(table))) is not None

    def add(self, front: Front) -> None:
        """Use ``front`` from now on (after building and saving it)."""
        self._fronts[(front.table_name, front.entries_id)] = front


def save_front(front: Front, folder: Path | None = None) -> Path:
    """Write ``front`` atomically into ``folder`` (default: the user's front cache); its path."""
    path = Path(folder if folder is not None else user_fronts_dir()) / front.file_name()
    atomic_write_bytes(path, (json.dumps(front.to_json(), indent=1) + "\n").encode())
    return path


__all__ = ["FrontIndex", "save_front", "shipped_fronts_dir", "stored_front", "user_fronts_dir"]
