"""Reading the accuracy dataset: the CSV of measured sub-networks that ``easnet accuracy-dataset`` writes."""

from __future__ import annotations

import csv
import hashlib
import json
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
    """Measured sub-networks: one canonical arch per row with its target EPE (px), and what the rows describe."""

    archs: tuple[Arch, ...]
    epe: np.ndarray
    sha256: str
    path: str
    #: SHA-256 of the supernet file the rows were measured on ("" for a CSV without a ``supernet`` column)
    supernet_sha256: str = ""
    #: the rows' target (``easnet_search.search.accuracy_target``; "" for a CSV without a ``target`` column)
    target: str = ""
    #: each arch's measured terms (``easnet_search.search.accuracy_terms``; {} without a ``terms`` column)
    terms: tuple[dict[str, float], ...] = ()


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
    term_rows: dict[Arch, list[dict[str, float]]] = {}
    seen: dict[str, set[str]] = {"supernet": set(), "target": set()}
    for line, row in enumerate(reader, start=2):
        for col, values in seen.items():
            if row.get(col):
                values.add(str(row[col]))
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
        term_rows.setdefault(arch.canonical(), []).append(_terms(row.get("terms"), path, line))
    for col, values in seen.items():
        if len(values) > 1:
            raise ValueError(
                f"{path}: rows of {len(values)} different {col}s ({sorted(v[:16] for v in values)}); a dataset "
                "describes one supernet and one target"
            )
    if len(sums) < MIN_ROWS:
        raise ValueError(f"{path}: {len(sums)} distinct sub-networks; fitting needs at least {MIN_ROWS}")
    dupes = sum(len(v) > 1 for v in sums.values())
    if dupes:
        log.info("%s: %d sub-networks appear more than once; their EPEs are averaged", path, dupes)
    archs = tuple(sums)
    epe_arr = np.array([float(np.mean(sums[a])) for a in archs])
    return AccuracyData(
        archs,
        epe_arr,
        hashlib.sha256(raw).hexdigest(),
        str(path),
        supernet_sha256=next(iter(seen["supernet"]), ""),
        target=next(iter(seen["target"]), ""),
        terms=tuple(_mean_terms(term_rows[a]) for a in archs),
    )


def _terms(text: str | None, path: Path, line: int) -> dict[str, float]:
    """A row's ``terms`` JSON object of finite numbers ({} when the column is absent or empty)."""
    if not text:
        return {}
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{line}: terms is not JSON ({exc})") from None
    if not isinstance(doc, dict) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in doc.values()
    ):
        raise ValueError(f"{path}:{line}: terms must be an object of finite numbers")
    return {str(k): float(v) for k, v in doc.items()}


def _mean_terms(rows: list[dict[str, float]]) -> dict[str, float]:
    """The terms every duplicate of an arch has, averaged."""
    keys = set(rows[0]).intersection(*rows[1:])
    return {k: float(np.mean([r[k] for r in rows])) for k in sorted(keys)}
