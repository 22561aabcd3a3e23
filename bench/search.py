"""Search speed and quality in predicted EPE: evolution against random search, stored fronts, ``lookup_subnet``.

    python bench/search.py evolution --device cpu-xeon-2c-openvino-bf16-540x960 --budgets 12 --seeds 3 --rounds 5 \\
        --json bench/results/search/evolution_vs_random.json
    python bench/search.py fronts --build --method union --json bench/results/search/fronts.json
    python bench/search.py lookup --device cpu-xeon-2c-openvino-bf16-540x960 --json bench/results/search/lookup.json

``evolution``: at ``--budgets`` budgets evenly spread over the table's [fastest, slowest] range (the fastest
nudged up 0.1 %), every seed runs the evolutionary search (default ``EvolutionConfig``), then random search scoring
as many sub-networks; the figure of merit is the best predicted EPE; ``find_subnet`` timed ``--rounds`` times at
the middle budget. ``fronts``: per table, the stored front (or ``--build``: built and written to the shipped
fronts) against a fresh per-budget search at 12 budgets inside the range (aim: never worse by more than 0.01 px),
the lookup's time (median over 2000 calls per budget) and the search's. ``lookup``: ``lookup_subnet`` with the
default predictor on a shipped table and a calibrated copy of it: the first call, the median of ``--rounds``
later ones, and with a new copy before every call. Tables are shipped ones (``latency_tables/``).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import harness
import numpy as np

from easnet_search.latency import TableCatalog, resolve_table
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.evolution import EvolutionConfig, evolutionary_search, random_search
from easnet_search.search.predictor import AccuracyPredictor

DEFAULT_TABLE = "cpu-xeon-2c-openvino-bf16-540x960"


def budgets_between(fastest: float, slowest: float, n: int) -> list[float]:
    """``n`` budgets evenly spaced over [fastest, slowest], the first just above the fastest latency."""
    if n < 2:
        raise ValueError(f"--budgets must be >= 2, got {n}")
    return [float(b) for b in np.linspace(fastest * 1.001, slowest, n)]


def evolution_vs_random(table: Any, predictor: AccuracyPredictor, budget: float, seed: int) -> dict[str, Any]:
    """Best predicted EPE of evolution and of random search with equal evaluations, at one budget and seed."""
    t0 = time.perf_counter()
    evo = evolutionary_search(table, predictor, budget, EvolutionConfig(), np.random.default_rng(seed))
    t_evo = time.perf_counter() - t0
    try:
        rnd = random_search(table, predictor, budget, evo.evaluations, np.random.default_rng(seed))
        rnd_epe: float | None = rnd.best.predicted_epe
        rnd_evals = rnd.evaluations
    except NoFeasibleArch:
        rnd_epe, rnd_evals = None, 0
    return {
        "budget_ms": budget,
        "seed": seed,
        "evaluations": evo.evaluations,
        "evolution_epe": evo.best.predicted_epe,
        "evolution_latency_ms": evo.best.predicted_latency_ms,
        "evolution_arch": evo.best.arch.to_json(),
        "evolution_seconds": t_evo,
        "random_epe": rnd_epe,
        "random_evaluations": rnd_evals,
        "evolution_better": rnd_epe is None or evo.best.predicted_epe < rnd_epe,
        "evolution_not_worse": rnd_epe is None or evo.best.predicted_epe <= rnd_epe,
    }


def _evolution(args: argparse.Namespace) -> None:
    from easnet_search.search.find import find_subnet

    table = resolve_table(args.device)
    predictor = AccuracyPredictor.open(args.predictor)
    fastest, slowest = table.fastest()[1], table.slowest()[1]
    budgets = budgets_between(fastest, slowest, args.budgets)
    rows = []
    for budget in budgets:
        for seed in range(args.seeds):
            rows.append(row := evolution_vs_random(table, predictor, budget, seed))
            rnd = "n/a" if row["random_epe"] is None else f"{row['random_epe']:.4f}"
            print(f"budget {budget:9.3f} ms seed {seed}: evolution {row['evolution_epe']:.4f} px random {rnd} px "
                  f"({row['evaluations']} evaluations)", flush=True)  # fmt: skip
    middle = budgets[len(budgets) // 2]
    calls = {"find_subnet": lambda: find_subnet(table, middle, predictor, seed=0)}
    times = harness.alternate(calls, args.rounds, warmup=0)["find_subnet"]
    margins = [r["random_epe"] - r["evolution_epe"] for r in rows if r["random_epe"] is not None]
    summary = {
        "runs": len(rows),
        "evolution_better": sum(r["evolution_better"] for r in rows),
        "evolution_not_worse": sum(r["evolution_not_worse"] for r in rows),
        "median_epe_margin_px": statistics.median(margins) if margins else None,
        "median_evaluations": statistics.median(r["evaluations"] for r in rows),
        "find_subnet_median_seconds": statistics.median(times),
        "find_subnet_seconds": times,
        "find_subnet_budget_ms": middle,
    }
    print(f"evolution better in {summary['evolution_better']}/{len(rows)}, not worse in "
          f"{summary['evolution_not_worse']}/{len(rows)}; find_subnet median {statistics.median(times):.3f} s")  # fmt: skip
    if args.json:
        config = EvolutionConfig()
        harness.write_report(args.json, {
            "table": table.name, "predictor_model": predictor.report.model if predictor.report else None,
            "config": {k: getattr(config, k) for k in config.__dataclass_fields__}, "latency_range_ms": [fastest, slowest],
            "budgets_ms": budgets, "summary": summary, "runs": rows,
        })  # fmt: skip


def _fronts(args: argparse.Namespace) -> None:
    from easnet_search.search.front import FRONT_METHODS, build_front_nsga2, sweep_budgets
    from easnet_search.search.front_store import FrontIndex, save_front, shipped_fronts_dir

    catalog = TableCatalog()
    predictor = AccuracyPredictor.default()
    index = FrontIndex(predictor)
    rows = []
    for name in args.device or catalog.names():
        table = catalog.get(name).table
        if args.build:
            index.add(front := FRONT_METHODS[args.method](table, predictor))
            save_front(front, shipped_fronts_dir())
        front = index.get(table)
        if front is None:
            raise SystemExit(f"no stored front for {name}: run with --build")
        budgets = sweep_budgets(table, args.budgets + 2)[1:-1]  # inside the range: both methods have a choice
        other = build_front_nsga2(table, predictor) if args.compare_nsga2 else None
        gaps, lookup_us, search_s, other_gaps = [], [], [], []
        for k, budget in enumerate(budgets):
            looked = front.lookup(table, budget)

            def lookups(f: Any = front, t: Any = table, b: float = budget) -> None:
                for _ in range(2000):
                    f.lookup(t, b)

            lookup_us.append(1e6 * harness.time_call(lookups) / 2000)
            t0 = time.perf_counter()
            searched = evolutionary_search(table, predictor, budget, None, np.random.default_rng([7, k])).best
            search_s.append(time.perf_counter() - t0)
            gaps.append(looked.predicted_epe - searched.predicted_epe)
            if other is not None:
                other_gaps.append(other.lookup(table, budget).predicted_epe - searched.predicted_epe)
        row = {"table": name, "points": len(front.points), "build_s": front.seconds, "budgets": budgets, "gap_px": gaps,
               "worst_gap_px": max(gaps), "mean_gap_px": statistics.fmean(gaps),
               "lookup_us_median": statistics.median(lookup_us), "search_s_median": statistics.median(search_s)}  # fmt: skip
        if other is not None:
            row.update(nsga2_points=len(other.points), nsga2_build_s=other.seconds, nsga2_gap_px=other_gaps,
                       nsga2_worst_gap_px=max(other_gaps), nsga2_mean_gap_px=statistics.fmean(other_gaps))  # fmt: skip
        rows.append(row)
        print(f"{name}: {row['points']} points; front - search EPE: worst {row['worst_gap_px']:+.4f} px, mean "
              f"{row['mean_gap_px']:+.4f} px; lookup {row['lookup_us_median']:.1f} us, search "
              f"{row['search_s_median']:.2f} s", flush=True)  # fmt: skip
    if args.json:
        harness.write_report(args.json, {"method": args.method, "built": args.build, "rows": rows})


def _lookup(args: argparse.Namespace) -> None:
    from easnet_search.search.find import lookup_subnet

    table = resolve_table(args.device)
    copy = table.with_calibration(table.calibration)
    lo, hi = table.fastest()[1], table.slowest()[1]
    budgets = [float(b) for b in np.linspace(lo * 1.01, hi, 16)]
    cycle = [budgets[i % len(budgets)] for i in range(args.rounds)]
    out: dict[str, Any] = {"table": table.name}
    for name, t in (("shipped table", table), ("calibrated copy", copy)):
        first = 1e6 * harness.time_call(lambda t=t: lookup_subnet(t, budgets[0]))
        later = [1e6 * harness.time_call(lambda t=t, b=b: lookup_subnet(t, b)) for b in cycle]
        out[name] = {"first_us": round(first, 1), "median_us": round(statistics.median(later), 1)}
        print(f"{name}: first call {first:.0f} us, then median {statistics.median(later):.1f} us", flush=True)
    fresh = [1e6 * harness.time_call(lambda b=b: lookup_subnet(table.with_calibration(table.calibration), b))
             for b in cycle[: max(10, args.rounds // 10)]]  # fmt: skip
    out["new copy every call"] = {"median_us": round(statistics.median(fresh), 1)}
    print(f"a new calibrated copy every call: median {statistics.median(fresh):.0f} us", flush=True)
    if args.json:
        harness.write_report(args.json, out)


def _add_evolution(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=DEFAULT_TABLE, help=f"a shipped table name or path (default {DEFAULT_TABLE})")
    p.add_argument("--predictor", default=None, help="accuracy predictor JSON (default: the shipped one)")
    p.add_argument("--budgets", type=int, default=12, help="number of budgets over [fastest, slowest]")
    p.add_argument("--seeds", type=int, default=3, help="seeds per budget")
    p.add_argument("--rounds", type=int, default=5, help="timed runs of find_subnet at the middle budget")
    harness.add_json(p)


def _add_fronts(p: argparse.ArgumentParser) -> None:
    from easnet_search.search.front import FRONT_METHODS

    p.add_argument("--device", action="append", help="table name (repeatable; default: every shipped table)")
    p.add_argument("--build", action="store_true", help="build the fronts and write them to the shipped fronts")
    p.add_argument("--budgets", type=int, default=12)
    p.add_argument("--method", default="evolution-sweep", choices=tuple(FRONT_METHODS), help="how --build builds")
    p.add_argument("--compare-nsga2", action="store_true", help="also build an NSGA-II front and compare it")
    harness.add_json(p)


def _add_lookup(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=DEFAULT_TABLE, help=f"a shipped table name or path (default {DEFAULT_TABLE})")
    p.add_argument("--rounds", type=int, default=200, help="timed later calls")
    harness.add_json(p)


COMMANDS: dict[str, harness.Command] = {
    "evolution": ("evolution against random search with as many predictor calls; search time", _add_evolution,
                  _evolution),
    "fronts": ("stored Pareto fronts against per-budget search: answer quality and times", _add_fronts, _fronts),
    "lookup": ("how long lookup_subnet takes from Python", _add_lookup, _lookup),
}  # fmt: skip


if __name__ == "__main__":
    harness.run_commands(__doc__.splitlines()[0], COMMANDS)
