"""Reading the accuracy dataset: the CSV of measured sub-networks that ``easnet accuracy-dataset`` writes."""

from __future__ import annotations

import csv
import hashlib
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from easnet_search.arch import Arch

log = logging.getLogger(__name__)

#: the ``easnet_search`` package folder (data/ and assets/ live there)
PACKAGE_DIR = Path(__file__).resolve().parents[2]
DEFAULT_DATA = PACKAGE_DIR / "data" / "accuracy.csv"
#: distinct sub-networks needed to fit at all
MIN_ROWS = 10


@dataclass(frozen=True)
class AccuracyData:
    """Measured sub-networks: one canonical arch per row with its mean EPE (px)."""

    archs: tuple[Arch, ...]
    epe: np.ndarray
    sha256: str
    path: str


def read_accuracy_csv(path: str | os.PathLike[str]) -> AccuracyData:
    """Read an accuracy CSV (columns ``arch`` and ``epe`` at least); duplicate archs are averaged."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(
            f"{path}: no such accuracy dataset (write one with `easnet accuracy-dataset`; expected a CSV with "
            "columns arch,arch_id,source,epe,d1,bad3,seconds)"
        )
    raw = path.read_bytes()
    reader = csv.DictReader(raw.decode("utf-8").splitlines())
    missing = [c for c in ("arch", "epe") if c not in (reader.fieldnames or [])]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}; the header must contain arch and epe")
    sums: dict[Arch, list[float]] = {}
    for line, row in enumerate(reader, start=2):
        try:
            arch = Arch.from_json(row["arch"] or "")
        except ValueError as exc:
            raise ValueError(f"{path}:{line}: bad arch: {exc}") from exc
        try:
            epe = float(row["epe"] or "")
        except ValueError as exc:
            raise ValueError(f"{path}:{line}: epe {row['epe']!r} is not a number") from exc
        if not math.isfinite(epe) or epe < 0:
            raise ValueError(f"{path}:{line}: epe must be a finite number >= 0, got {epe}")
        sums.setdefault(arch.canonical(), []).append(epe)
    if len(sums) < MIN_ROWS:
        raise ValueError(f"{path}: {len(sums)} distinct sub-networks; fitting needs at least {MIN_ROWS}")
    dupes = sum(len(v) > 1 for v in sums.values())
    if dupes:
        log.info("%s: %d sub-networks appear more than once; their EPEs are averaged", path, dupes)
    archs = tuple(sums)
    epe_arr = np.array([float(np.mean(sums[a])) for a in archs])
    return AccuracyData(archs, epe_arr, hashlib.sha256(raw).hexdigest(), str(path))
