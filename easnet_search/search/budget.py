"""Latency budgets as text: ``100ms``, ``12.5ms``, ``0.1s`` or a bare number of milliseconds."""

from __future__ import annotations

import math
import re

ACCEPTED_FORMS = "a positive number of milliseconds such as 100, 100ms, 12.5ms, or seconds such as 0.1s"
_BUDGET = re.compile(
    r"^\s*(?P<value>(?:\d+\.?\d*|\.\d+)(?:e[+-]?\d+)?)\s*(?P<unit>ms|s)?\s*$", re.IGNORECASE | re.ASCII
)
_UNIT_MS = {"ms": 1.0, "s": 1000.0}


def parse_budget(text: str) -> float:
    """The latency budget ``text`` in milliseconds; ``ValueError`` naming the accepted forms otherwise."""
    if not isinstance(text, str):
        raise ValueError(f"a latency budget is text ({ACCEPTED_FORMS}), got {type(text).__name__}")
    match = _BUDGET.match(text)
    if match is None:
        raise ValueError(f"latency budget {text!r} is not understood; use {ACCEPTED_FORMS}")
    ms = float(match["value"]) * _UNIT_MS[(match["unit"] or "ms").lower()]
    if not math.isfinite(ms) or ms <= 0:
        raise ValueError(f"latency budget {text!r} must be finite and > 0; use {ACCEPTED_FORMS}")
    return ms
