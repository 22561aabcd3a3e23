"""The Pareto-front figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from search_fakes import FakeAccuracy, FakeTable

from easnet_search.search.evolution import EvolutionConfig, evolutionary_search
from easnet_search.search.plot import plot_pareto


def test_plot_writes_png(tmp_path: Path) -> None:
    """A PNG with the front, the budget and the presets; the folder is created, the write is atomic."""
    table, acc = FakeTable(), FakeAccuracy()
    result = evolutionary_search(
        table, acc, 6.0, EvolutionConfig(population=20, generations=3), np.random.default_rng(0)
    )
    path = plot_pareto(result, tmp_path / "figs" / "pareto.png", table, acc)
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert [p.name for p in path.parent.iterdir()] == ["pareto.png"]  # no temporary file left behind
    assert acc.scored == result.evaluations + 3  # the three presets were predicted for the figure
    plain = plot_pareto(result, tmp_path / "plain.png")
    assert plain.stat().st_size > 0
    with pytest.raises(ValueError, match=".png"):
        plot_pareto(result, tmp_path / "x.svg")
