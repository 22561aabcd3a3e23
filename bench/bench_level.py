"""Latency tables against this machine, as shipped and adjusted by the level check (not a test).

    python bench/bench_level.py --device cpu-xeon-2c-openvino-bf16-270x480 --json bench/results/level/NAME.json
    python bench/bench_level.py --device ... --busy 1     # the same with one CPU-burning process beside it

Per table, what ``easnet-search --adjust-to-machine`` does and what a user then sees: the fingerprint's ratio,
the level check (EASNet-M and -S timed end to end through the table's backend; timed itself), then the 8
sub-networks of ``bench_calibrate.py`` (L, M, S and 5 sampled) measured end to end in interleaved rounds, against
the table's predictions and against the level-adjusted ones. ``--repeat K`` does level + measurement K times in
the process (the level is re-measured each time, as each ``easnet-search --adjust-to-machine`` call would).
"""

from __future__ import annotations

import argparse
import multiprocessing
import statistics

from bench_calibrate import _archs, _measure, _spin, write_report

from easnet_search import EASNet
from easnet_search.latency import TableCatalog
from easnet_search.latency.fingerprint import compare, measure_fingerprint
from easnet_search.latency.profile import validation_figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", action="append", required=True, help="table name (repeatable)")
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds of the 8 sub-networks")
    parser.add_argument("--repeat", type=int, default=1, help="level check + measurement repeats per table")
    parser.add_argument("--busy", type=int, default=0, help="CPU-spinning processes beside the run")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    burners = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(args.busy)]
    for b in burners:
        b.start()
    net = EASNet.from_pretrained()
    rows = []
    try:
        for name in args.device:
            table = TableCatalog().resolve(name).table
            archs = _archs(table)
            predicted = [table.predict(a) for a in archs]
            for k in range(args.repeat):
                fp = compare(
                    name, table.meta.get("fingerprint"), measure_fingerprint(table.resolution, table.meta["dtype"])
                )
                level = table.measure_level(net)
                adjusted = level.apply(table)
                measured = _measure(net, table, archs, args.rounds)
                predicted_adjusted = [adjusted.predict(a) for a in archs]
                row = {
                    "table": name,
                    "busy": args.busy,
                    "repeat": k,
                    "archs": [a.to_json() for a in archs],
                    "fingerprint_ratio_vs_table": fp.ratio,
                    "level": level.to_json(),
                    "measured_over_predicted": statistics.median(m / p for m, p in zip(measured, predicted)),
                    "as_shipped": validation_figures(predicted, measured),
                    "adjusted": validation_figures(predicted_adjusted, measured),
                    "measured_ms": measured,
                    "predicted_ms": predicted,
                    "predicted_adjusted_ms": predicted_adjusted,
                }
                rows.append(row)
                print(
                    f"{name} (busy {args.busy}, #{k}): level {level.ratio:.2f} in {level.seconds:.1f} s; "
                    f"measured/predicted {row['measured_over_predicted']:.2f}; within +/-10 %: "
                    f"as shipped {100 * row['as_shipped']['within_10pct']:.0f} %, "
                    f"adjusted {100 * row['adjusted']['within_10pct']:.0f} % "
                    f"(MAPE {row['adjusted']['mape']:.1f} %)",
                    flush=True,
                )
    finally:
        for b in burners:
            b.terminate()
    if args.json:
        write_report(args.json, args, rows)


if __name__ == "__main__":
    main()
