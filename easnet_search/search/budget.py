"""Latency budgets: text (``100ms``, ``12.5ms``, ``0.1s`` or a bare number of ms) and the one feasibility check."""

from __future__ import annotations

import math
import re

import numpy as np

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


class NoFeasibleArch(ValueError):
    """No sub-network meets the latency budget; ``fastest_ms`` is the lowest predicted latency known."""

    def __init__(
        self, budget_ms: float, fastest_ms: float, table_name: str | None = None, camera: str | None = None
    ) -> None:
        self.budget_ms = float(budget_ms)
        self.fastest_ms = float(fastest_ms)
        self.table_name = table_name
        where = f" on {table_name}" if table_name else ""
        where += f" for a {camera} camera" if camera else ""
        shown = f"{fastest_ms:.3f} ms" if math.isfinite(fastest_ms) else "unknown"
        super().__init__(
            f"no sub-network fits a latency budget of {budget_ms:g} ms{where}: the fastest predicted latency"
            f"{where} is {shown}"
        )


def check_budget(budget_ms: float, fastest_ms: float | None = None, table_name: str | None = None) -> float:
    """``budget_ms`` as a float: ``ValueError`` unless a finite number > 0, ``NoFeasibleArch`` if under ``fastest_ms``.

    The one place a budget is checked: the searches call it where they start.
    """
    if isinstance(budget_ms, bool) or not isinstance(budget_ms, (int, float, np.floating, np.integer)):
        raise ValueError(f"budget_ms must be a number of milliseconds, got {budget_ms!r}")
    if not math.isfinite(budget_ms) or budget_ms <= 0:
        raise ValueError(f"budget_ms must be a finite number > 0, got {budget_ms!r}")
    if fastest_ms is not None and fastest_ms > budget_ms:
        raise NoFeasibleArch(budget_ms, fastest_ms, table_name)
    return float(budget_ms)
