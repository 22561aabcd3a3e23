"""The text tables of a real-pairs evaluation (``easnet eval --data real-pairs``): per pair, then per dataset."""

from __future__ import annotations

from collections.abc import Sequence

from easnet_search.metrics import METRICS
from easnet_search.real_eval import PairResult, RealEvalReport, SummaryRow

__all__ = ["format_report"]

HEADS = {"epe": "EPE", "bad1": "bad-1", "bad2": "bad-2", "bad3": "bad-3", "d1": "D1"}
NONE = "-"


def _cells(metrics: dict[str, float] | None) -> list[str]:
    if metrics is None:
        return [NONE] * len(METRICS)
    return [f"{metrics['epe']:.2f}", *(f"{metrics[k]:.1f}" for k in METRICS[1:])]


def _table(rows: Sequence[Sequence[str]], right_from: int) -> list[str]:
    """Rows as aligned text: the first ``right_from`` columns left-aligned, the rest right-aligned."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    out = []
    for r in rows:
        cells = [c.ljust(w) if i < right_from else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))]
        out.append("  ".join(cells).rstrip())
    return out


def _metric_heads() -> list[str]:
    return [HEADS[k] for k in METRICS] + [f"{HEADS[k]} nocc" for k in METRICS]


def _pair_rows(results: Sequence[PairResult]) -> list[list[str]]:
    rows = [["pair", "dataset", "method", *_metric_heads(), "time s"]]
    last = None
    for r in results:
        first = r.pair != last
        last = r.pair
        rows.append(
            [
                r.pair if first else "",
                r.dataset if first else "",
                r.method,
                *_cells(r.all),
                *_cells(r.nonocc),
                f"{r.seconds:.3f}",
            ]
        )
    return rows


def _summary_rows(summary: Sequence[SummaryRow]) -> list[list[str]]:
    rows = [["group", "pairs", "method", *_metric_heads(), "time s"]]
    order = list(dict.fromkeys(s.group for s in summary))
    for group in order:
        for i, s in enumerate(r for r in summary if r.group == group):
            masked = f" ({s.nonocc_pairs} masked)" if s.nonocc_pairs else ""
            rows.append(
                [
                    group if i == 0 else "",
                    f"{s.pairs}{masked}" if i == 0 else "",
                    s.method,
                    *_cells(s.all),
                    *_cells(s.nonocc),
                    f"{s.seconds:.3f}",
                ]
            )
    return rows


def format_report(report: RealEvalReport) -> str:
    """The report as text: a heading, a row per pair and method, a summary row per group and method."""
    n = len({r.pair for r in report.pairs})
    run = "each pair's own size" if report.resolution is None else "x".join(str(v) for v in report.resolution)
    lines = [
        f"{report.model} on {n} real pairs in {report.folder}, run at {run}; scored at each pair's own size",
        "EPE in px; bad-k (error > k px) and D1 (> 3 px and > 5 % of the truth) in % of ground-truth pixels; "
        "'nocc': non-occluded pixels (pairs with a mask); time: seconds per pair on this machine",
    ]
    lines += [
        "",
        *_table(_pair_rows(report.pairs), 3),
        "",
        "mean over pairs",
        *_table(_summary_rows(report.summary), 3),
    ]
    return "\n".join(lines)
