"""Pareto-front figure of a search: predicted EPE against predicted latency, with EASNet-L/M/S marked."""

from __future__ import annotations

import io
import logging
import os
from pathlib import Path

from easnet_search.arch import Arch
from easnet_search.io import atomic_write_bytes
from easnet_search.search.scoring import AccuracyModel, LatencyModel, SearchResult

log = logging.getLogger(__name__)

PRESETS: tuple[str, ...] = ("L", "M", "S")


#: marker of the Pareto points of each refinement depth r
REFINE_MARKERS: dict[int, str] = {0: "v", 1: "D", 2: "o"}


def plot_pareto(
    result: SearchResult,
    path: str | os.PathLike[str],
    latency: LatencyModel | None = None,
    accuracy: AccuracyModel | None = None,
    title: str | None = None,
) -> Path:
    """Write the Pareto front of ``result`` as a PNG (atomically); with both models, the presets L/M/S too."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # Agg on this figure only, no global backend
    from matplotlib.figure import Figure

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"the Pareto plot is written as PNG; give a .png path, got {str(path)!r}")
    if not result.pareto:
        raise ValueError("the search result has an empty Pareto front; nothing to plot")
    fig = Figure(figsize=(6.4, 4.4), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    xs = [c.predicted_latency_ms for c in result.pareto]
    ys = [c.predicted_epe for c in result.pareto]
    ax.step(xs, ys, where="post", color="tab:blue", alpha=0.6)
    ax.plot([], [], color="tab:blue", alpha=0.6, label=f"Pareto front ({len(xs)} of {result.evaluations} evaluated)")
    for r, marker in REFINE_MARKERS.items():  # each refinement depth its own marker
        points = [(c.predicted_latency_ms, c.predicted_epe) for c in result.pareto if c.arch.r == r]
        if points:
            px, py = zip(*points)
            ax.scatter(px, py, s=16, marker=marker, color="tab:blue", label=f"r = {r} ({len(points)})")
    best = result.best
    ax.scatter(
        [best.predicted_latency_ms], [best.predicted_epe], s=90, marker="*", color="tab:red", zorder=3, label="chosen"
    )
    ax.axvline(result.budget_ms, color="tab:red", linestyle="--", linewidth=1, label=f"budget {result.budget_ms:g} ms")
    if latency is not None and accuracy is not None:
        from easnet_search.search.scoring import accuracy_at

        archs = [Arch.preset(p) for p in PRESETS]
        resolution = getattr(latency, "resolution", None)
        model = accuracy_at(accuracy, resolution) if resolution is not None else accuracy
        epes = [float(v) for v in model.predict(archs)]
        lats = [float(latency(a)) for a in archs]
        ax.scatter(lats, epes, s=40, marker="s", color="tab:green", zorder=3, label="EASNet-L/M/S")
        for name, x, y in zip(PRESETS, lats, epes):
            ax.annotate(name, (x, y), textcoords="offset points", xytext=(5, 4), fontsize=9, color="tab:green")
    ax.set_xlabel("predicted latency (ms)")
    ax.set_ylabel("predicted EPE (px)")
    unit = getattr(model if latency is not None and accuracy is not None else accuracy, "unit", None)
    footer = 0.0
    if isinstance(unit, str):  # the scale the EPEs are on (the predictor's target)
        import textwrap

        text = textwrap.fill(f"EPE scale: {unit}", 118)
        fig.text(0.01, 0.005, text, fontsize=7, color="0.3", va="bottom")
        footer = 0.03 * (text.count("\n") + 1)
    ax.set_title(title or f"{result.method} search, budget {result.budget_ms:g} ms")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout(rect=(0, footer, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    log.info("wrote %s", path)
    return path
