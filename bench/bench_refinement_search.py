"""The search with and without the refinement depth r, measured for real (not a test).

    python bench/bench_refinement_search.py --device cpu-xeon-2c-openvino-bf16-270x480 \\
        --budgets 60,70,80,90,100,150,200,300,450 --json bench/results/refinement_search.json

For each budget, ``find_subnet`` on the table as shipped (r free) and on the same table with every ``r < 2``
sub-network made infeasible (the search space before r existed), with the same predictor and seed. Each found
sub-network is extracted from the shipped supernet, measured end to end on this machine with the table's backend,
dtype and resolution (median of ``--repetitions`` runs after one warm-up), and scored on the real Scene Flow sample
pair as `easnet eval` does (BN recalibrated on 8 synthetic batches, run at the table's resolution, scored at
540x960).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json

from easnet_search import EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import evaluate
from easnet_search.io import atomic_write_bytes
from easnet_search.latency import make_backend, measure_arch, resolve_table
from easnet_search.latency.profile import device_model
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.find import find_subnet


def main() -> None:
    """Search both ways at every budget, measure, score, print a Markdown table and optionally write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu-xeon-2c-openvino-bf16-270x480")
    parser.add_argument("--budgets", default="60,70,80,90,100,150,200,300,450")
    parser.add_argument("--repetitions", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    table = resolve_table(args.device)
    meta = table.meta
    backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
    net = EASNet.from_pretrained().eval()
    pair = [SceneFlowSample()[0]]
    rows = []
    print(f"{table.name}: predicted range {table.fastest()[1]:.0f}-{table.slowest()[1]:.0f} ms")
    print(
        "| budget (ms) | space | found sub-network | predicted ms | measured ms | predicted EPE | true EPE (real pair) |"
    )
    print("|---|---|---|---|---|---|---|")
    for budget in (float(b) for b in args.budgets.split(",")):
        for space, min_refinement in (("with r", 0), ("r = 2 only", 2)):
            try:
                choice, _ = find_subnet(table, budget, seed=args.seed, min_refinement=min_refinement)
            except NoFeasibleArch as exc:
                rows.append({"budget_ms": budget, "space": space, "infeasible": str(exc)})
                print(
                    f"| {budget:.0f} | {space} | nothing fits (fastest {exc.fastest_ms:.0f} ms) | | | | |", flush=True
                )
                continue
            timing = measure_arch(net, choice.arch, backend, table.resolution, args.repetitions, warmup=1)
            sub = net.extract(choice.arch).eval().fuse()
            true_epe = evaluate(sub, pair, table.resolution).metrics["epe"]
            row = {
                "budget_ms": budget,
                "space": space,
                "arch": choice.arch.to_json(),
                "summary": choice.arch.summary(),
                "predicted_latency_ms": choice.predicted_latency_ms,
                "measured_latency_ms": timing.median_ms,
                "predicted_epe": choice.predicted_epe,
                "true_epe_real_pair": true_epe,
            }
            rows.append(row)
            print(
                f"| {budget:.0f} | {space} | `{row['summary']}` | {row['predicted_latency_ms']:.0f} | "
                f"{row['measured_latency_ms']:.0f} | {row['predicted_epe']:.2f} | {true_epe:.2f} |",
                flush=True,
            )
    if args.json:
        out = {
            "command": f"python bench/bench_refinement_search.py --device {args.device} --budgets {args.budgets}",
            "table": table.name,
            "cpu": device_model("cpu"),
            "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "rows": rows,
        }
        atomic_write_bytes(args.json, (json.dumps(out, indent=2) + "\n").encode())


if __name__ == "__main__":
    main()
