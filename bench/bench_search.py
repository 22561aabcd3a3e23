"""Search benchmark (not a test): evolution against random search with as many predictor calls, and search time.

    python bench/bench_search.py --device xeon-2c-torch-bf16-540x960 --budgets 12 --seeds 3 --repeats 5 \
        --json bench/results/search.json

For ``--budgets`` latency budgets spread evenly over the table's [fastest, slowest] range (both ends included,
the fastest nudged up by 0.1 % so that it is feasible), every seed runs the evolutionary search with the default
``EvolutionConfig`` and then random search scoring exactly as many sub-networks (``SearchResult.evaluations``).
Both use the same latency table and accuracy predictor (the shipped one unless ``--predictor``); the figure of
merit is the best predicted EPE found. Search wall time is the median over ``--repeats`` runs of the default
search at the middle budget.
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
from easnet_search.latency import resolve_table
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.evolution import EvolutionConfig, evolutionary_search, random_search
from easnet_search.search.find import find_subnet
from easnet_search.search.predictor import AccuracyPredictor


def budgets_between(fastest: float, slowest: float, n: int) -> list[float]:
    """``n`` budgets evenly spaced over [fastest, slowest], the first just above the fastest latency."""
    if n < 2:
        raise ValueError(f"--budgets must be >= 2, got {n}")
    return [float(b) for b in np.linspace(fastest * 1.001, slowest, n)]


def compare(table: object, predictor: AccuracyPredictor, budget: float, seed: int, config: EvolutionConfig) -> dict:
    """Best predicted EPE of evolution and of random search with equal evaluations, at one budget and seed."""
    t0 = time.perf_counter()
    evo = evolutionary_search(table, predictor, budget, config, np.random.default_rng(seed))  # type: ignore[arg-type]
    t_evo = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        rnd = random_search(table, predictor, budget, evo.evaluations, np.random.default_rng(seed))  # type: ignore[arg-type]
        rnd_epe: float | None = rnd.best.predicted_epe
        rnd_lat: float | None = rnd.best.predicted_latency_ms
        rnd_evals = rnd.evaluations
    except NoFeasibleArch:
        rnd_epe = rnd_lat = None
        rnd_evals = 0
    t_rnd = time.perf_counter() - t0
    return {
        "budget_ms": budget,
        "seed": seed,
        "evaluations": evo.evaluations,
        "evolution_epe": evo.best.predicted_epe,
        "evolution_latency_ms": evo.best.predicted_latency_ms,
        "evolution_arch": evo.best.arch.to_json(),
        "evolution_seconds": t_evo,
        "random_epe": rnd_epe,
        "random_latency_ms": rnd_lat,
        "random_evaluations": rnd_evals,
        "random_seconds": t_rnd,
        "evolution_better": rnd_epe is None or evo.best.predicted_epe < rnd_epe,
        "evolution_not_worse": rnd_epe is None or evo.best.predicted_epe <= rnd_epe,
    }


def main() -> None:
    """Run the benchmark and write the JSON report."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--device", default=None, help="device: a table name, family, device or path (default: this CPU's table)"
    )
    ap.add_argument("--predictor", default=None, help="accuracy predictor JSON (default: the shipped one)")
    ap.add_argument("--budgets", type=int, default=12, help="number of budgets over [fastest, slowest] (>= 10)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per budget")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of find_subnet at the middle budget")
    ap.add_argument("--json", default="bench/results/search.json", help="report path")
    args = ap.parse_args()

    table = resolve_table(args.device)
    predictor = AccuracyPredictor.open(args.predictor)
    config = EvolutionConfig()
    fastest, slowest = table.fastest()[1], table.slowest()[1]
    budgets = budgets_between(fastest, slowest, args.budgets)
    rows = []
    for budget in budgets:
        for seed in range(args.seeds):
            row = compare(table, predictor, budget, seed, config)
            rows.append(row)
            rnd = "n/a" if row["random_epe"] is None else f"{row['random_epe']:.4f}"
            print(
                f"budget {budget:9.3f} ms seed {seed}: evolution {row['evolution_epe']:.4f} px "
                f"random {rnd} px ({row['evaluations']} evaluations, {row['evolution_seconds']:.3f} s)",
                flush=True,
            )

    middle = budgets[len(budgets) // 2]
    times = []
    for r in range(args.repeats):
        t0 = time.perf_counter()
        find_subnet(table, middle, predictor, seed=r, config=config)
        times.append(time.perf_counter() - t0)

    margins = [r["random_epe"] - r["evolution_epe"] for r in rows if r["random_epe"] is not None]
    report = {
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": platform.platform(),
        "table": table.name,
        "table_resolution": list(table.resolution),
        "predictor_model": predictor.report.model if predictor.report else None,
        "config": {k: getattr(config, k) for k in config.__dataclass_fields__},
        "latency_range_ms": [fastest, slowest],
        "budgets_ms": budgets,
        "seeds": args.seeds,
        "summary": {
            "runs": len(rows),
            "evolution_better": sum(r["evolution_better"] for r in rows),
            "evolution_not_worse": sum(r["evolution_not_worse"] for r in rows),
            "median_epe_margin_px": statistics.median(margins) if margins else None,
            "mean_epe_margin_px": statistics.fmean(margins) if margins else None,
            "median_evaluations": statistics.median(r["evaluations"] for r in rows),
            "median_evolution_seconds": statistics.median(r["evolution_seconds"] for r in rows),
            "find_subnet_median_seconds": statistics.median(times),
            "find_subnet_seconds": times,
            "find_subnet_budget_ms": middle,
        },
        "runs": rows,
    }
    atomic_write_bytes(args.json, (json.dumps(report, indent=1) + "\n").encode())
    s = report["summary"]
    print(
        f"evolution better in {s['evolution_better']}/{s['runs']}, not worse in {s['evolution_not_worse']}/{s['runs']}; "
        f"median margin {s['median_epe_margin_px']} px; find_subnet median {s['find_subnet_median_seconds']:.3f} s"
    )
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
