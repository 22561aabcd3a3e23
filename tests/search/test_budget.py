"""Latency budgets as text."""

from __future__ import annotations

import pytest

from easnet_search.search.budget import parse_budget


@pytest.mark.parametrize(
    ("text", "ms"),
    [
        ("100ms", 100.0),
        ("0.1s", 100.0),
        ("100", 100.0),
        ("12.5ms", 12.5),
        ("12.5", 12.5),
        ("2s", 2000.0),
        (" 40 ms ", 40.0),
        ("1e2ms", 100.0),
        (".5ms", 0.5),
        ("100MS", 100.0),
    ],
)
def test_good_budgets(text: str, ms: float) -> None:
    """Milliseconds with or without ``ms``, seconds with ``s``, float forms."""
    assert parse_budget(text) == pytest.approx(ms)


@pytest.mark.parametrize(
    "text",
    [
        "-5ms",
        "0",
        "0ms",
        "0.0s",
        "nan",
        "inf",
        "1e999",
        "1min",
        "100us",
        "ms",
        "",
        "  ",
        "1,5ms",
        "5 m s",
        "fast",
        "١٠٠ms",
    ],
)
def test_bad_budgets(text: str) -> None:
    """Negative, zero, non-finite, unknown units and junk are rejected, naming the accepted forms."""
    with pytest.raises(ValueError, match="100ms") as info:
        parse_budget(text)
    assert "0.1s" in str(info.value)


def test_budget_must_be_text() -> None:
    """A number is not parsed silently."""
    with pytest.raises(ValueError, match="text"):
        parse_budget(100)  # type: ignore[arg-type]
