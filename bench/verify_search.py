"""Check found sub-networks for real (not a test): measured latency against the budget, true EPE against predicted.

    python bench/verify_search.py --device cpu-xeon-2c-torch-bf16-270x480 --n 5 --json bench/results/verify_search.json

For ``--n`` budgets spread over the table's range (or ``--budgets 300,400,...`` in ms), runs ``find_subnet``,
then measures the found sub-network end to end on this machine with the table's backend, dtype and resolution
(median of ``--repetitions`` runs after one warm-up) and scores its true EPE exactly as the accuracy dataset does
(``easnet_search.search.accuracy_dataset.measure_terms`` and ``target_value``: the row's target, in the
predictor's unit), and its EPE on the real pair's half ``b``, which no row is scored on.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json

import numpy as np

from easnet_search.io import atomic_write_bytes
from easnet_search.latency import make_backend, measure_arch, resolve_table
from easnet_search.latency.profile import device_model
from easnet_search.search.accuracy_dataset import (
    AccuracyConfig,
    measure_terms,
    real_sample,
    target_value,
    validation_samples,
)
from easnet_search.search.find import find_subnet
from easnet_search.supernet import EASNet


def main() -> None:
    """Search, measure, score, print a Markdown table and optionally write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="latency table name or path (default: this CPU's)")
    parser.add_argument("--n", type=int, default=5, help="budgets spread over the table's range")
    parser.add_argument("--budgets", default=None, help="comma-separated budgets in ms (instead of --n)")
    parser.add_argument("--repetitions", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()

    table = resolve_table(args.device)
    if args.budgets:
        budgets = [float(b) for b in args.budgets.split(",")]
    else:
        lo, hi = table.fastest()[1], table.slowest()[1]
        budgets = [float(b) for b in np.linspace(lo, hi, args.n + 2)[1:-1]]  # inside the range
    net = EASNet.from_pretrained().eval()
    meta = table.meta
    backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
    config = AccuracyConfig()
    samples = validation_samples(config)
    real = real_sample(config)
    rows = []
    for budget in budgets:
        choice, _ = find_subnet(table, budget, seed=args.seed)
        timing = measure_arch(net, choice.arch, backend, table.resolution, args.repetitions, warmup=1)
        terms = measure_terms(net, choice.arch, samples, config, real)
        rows.append(
            {
                "budget_ms": budget,
                "arch": choice.arch.to_json(),
                "summary": choice.arch.summary(),
                "predicted_latency_ms": choice.predicted_latency_ms,
                "measured_latency_ms": timing.median_ms,
                "over_budget_pct": max(0.0, 100 * (timing.median_ms - budget) / budget),
                "predicted_epe": choice.predicted_epe,
                "true_epe": target_value(config, terms),
                "real_half_b": {k: v for k, v in terms.items() if k.endswith("_b")},
            }
        )
        r = rows[-1]
        meets = "yes" if r["over_budget_pct"] == 0 else "no (+{:.1f} %)".format(r["over_budget_pct"])
        print(
            f"| {budget:.0f} | `{r['summary']}` | {r['predicted_latency_ms']:.0f} | {r['measured_latency_ms']:.0f} | "
            f"{meets} | "
            f"{r['predicted_epe']:.2f} | {r['true_epe']:.2f} |",
            flush=True,
        )
    if args.json:
        out = {
            "command": "python bench/verify_search.py "
            + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v not in (None, False)),
            "table": table.name,
            "cpu": device_model("cpu"),
            "date": dt.date.today().isoformat(),
            "accuracy_protocol": {
                "val_pairs": config.val_pairs,
                "resolution": list(config.resolution),
                "recalibrate": config.recalibrate,
                "target": config.target,
            },
            "rows": rows,
        }
        atomic_write_bytes(args.json, (json.dumps(out, indent=2) + "\n").encode())


if __name__ == "__main__":
    main()
