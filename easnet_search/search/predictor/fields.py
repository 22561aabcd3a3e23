"""Checked parsing of the JSON values a predictor file holds: finite numbers and rectangular numeric arrays."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def to_list(v: Any) -> Any:
    """``v`` with numpy arrays (also inside lists and dicts) turned into nested lists, ready for ``json.dumps``."""
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [to_list(x) for x in v]
    if isinstance(v, dict):  # a member model of an ensemble
        return {k: to_list(x) for k, x in v.items()}
    return v


def number(v: Any, name: str) -> float:
    """``v`` as a float; ``ValueError`` naming ``name`` unless it is a finite number (bools are not numbers)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


def _numeric(x: Any) -> bool:
    if isinstance(x, list):
        return all(_numeric(y) for y in x)
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def array(v: Any, name: str, ndim: int) -> np.ndarray:
    """``v`` (nested lists) as a float array of ``ndim`` dimensions; ``ValueError`` naming ``name`` otherwise."""
    if not isinstance(v, list) or not _numeric(v):
        raise ValueError(f"{name} must be a {ndim}-d array of numbers")
    try:
        arr = np.array(v, dtype=float)
    except ValueError as exc:  # ragged
        raise ValueError(f"{name} must be a rectangular {ndim}-d array of numbers") from exc
    if arr.ndim != ndim or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a {ndim}-d array of finite numbers, got shape {list(arr.shape)}")
    return arr
