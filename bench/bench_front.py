"""Stored Pareto fronts against per-budget search (not a test): answer quality at 12 budgets and answer times.

    python bench/bench_front.py --json bench/results/fronts.json [--device NAME ...] [--build]

For each table: builds its front (``--build``, and writes it to ``latency_tables/fronts/``) or loads the stored
one, then at 12 budgets spread geometrically over the table's range compares the front's answer with a fresh
per-budget evolutionary search (predicted EPE; aim: never worse by more than 0.01 px), and times the lookup
(``lookup_subnet``'s bisection, median over 2000 calls per budget) and the search (median over the 12).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import statistics
import time

import numpy as np

from easnet_search.io import atomic_write_bytes
from easnet_search.latency import TableCatalog
from easnet_search.latency.profile import device_model
from easnet_search.search.evolution import evolutionary_search
from easnet_search.search.front import (
    FRONT_METHODS,
    FrontIndex,
    build_front_nsga2,
    save_front,
    shipped_fronts_dir,
    sweep_budgets,
)
from easnet_search.search.predictor import AccuracyPredictor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", action="append", help="table name (repeatable; default: every shipped table)")
    parser.add_argument("--build", action="store_true", help="build the fronts and write them to latency_tables/fronts")
    parser.add_argument("--budgets", type=int, default=12)
    parser.add_argument("--method", default="evolution-sweep", choices=tuple(FRONT_METHODS), help="how --build builds")
    parser.add_argument("--compare-nsga2", action="store_true", help="also build an NSGA-II front and compare it")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    catalog = TableCatalog()
    names = args.device or catalog.names()
    predictor = AccuracyPredictor.default()
    index = FrontIndex(predictor)
    rows = []
    for name in names:
        table = catalog.get(name).table
        if args.build:
            front = FRONT_METHODS[args.method](table, predictor)
            save_front(front, shipped_fronts_dir())
            index.add(front)
        front = index.get(table)
        assert front is not None, f"no stored front for {name}: run with --build"
        budgets = sweep_budgets(table, args.budgets + 2)[1:-1]  # inside the range: both methods have a choice
        other = build_front_nsga2(table, predictor) if args.compare_nsga2 else None
        gaps, lookup_us, search_s, other_gaps = [], [], [], []
        for k, budget in enumerate(budgets):
            t0 = time.perf_counter()
            for _ in range(2000):
                looked = front.lookup(table, budget)
            lookup_us.append((time.perf_counter() - t0) / 2000 * 1e6)
            t0 = time.perf_counter()
            searched = evolutionary_search(table, predictor, budget, None, np.random.default_rng([7, k])).best
            search_s.append(time.perf_counter() - t0)
            gaps.append(looked.predicted_epe - searched.predicted_epe)
            if other is not None:
                other_gaps.append(other.lookup(table, budget).predicted_epe - searched.predicted_epe)
        row = {
            "table": name,
            "points": len(front.points),
            "build_s": front.seconds,
            "budgets": budgets,
            "gap_px": gaps,
            "worst_gap_px": max(gaps),
            "mean_gap_px": statistics.fmean(gaps),
            "lookup_us_median": statistics.median(lookup_us),
            "search_s_median": statistics.median(search_s),
        }
        if other is not None:
            row.update(
                nsga2_points=len(other.points),
                nsga2_build_s=other.seconds,
                nsga2_gap_px=other_gaps,
                nsga2_worst_gap_px=max(other_gaps),
                nsga2_mean_gap_px=statistics.fmean(other_gaps),
            )
            print(
                f"  NSGA-II: {len(other.points)} points in {other.seconds:.1f} s; front - search EPE: worst "
                f"{max(other_gaps):+.4f} px, mean {statistics.fmean(other_gaps):+.4f} px",
                flush=True,
            )
        rows.append(row)
        print(
            f"{name}: {row['points']} points (built in {row['build_s']:.1f} s); front - search EPE: worst "
            f"{row['worst_gap_px']:+.4f} px, mean {row['mean_gap_px']:+.4f} px; lookup {row['lookup_us_median']:.1f} us, "
            f"search {row['search_s_median']:.2f} s",
            flush=True,
        )
    if args.json:
        report = {
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "machine": f"{device_model('cpu')}, {platform.machine()}",
            "args": vars(args),
            "rows": rows,
        }
        atomic_write_bytes(args.json, json.dumps(report, indent=2).encode())


if __name__ == "__main__":
    main()
