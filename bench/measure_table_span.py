"""The fastest and slowest sub-network of each table, measured end to end (not a test).

    python bench/measure_table_span.py TABLE [TABLE ...] bench/results/table_span.json

Each table's exact fastest and slowest predicted sub-network, extracted from the shipped supernet and run with the
table's backend, dtype and resolution (median of 5 runs after one warm-up), both measured in the same minute.
"""

from __future__ import annotations

import datetime as dt
import json
import sys
import warnings

from easnet_search import EASNet
from easnet_search.latency import make_backend, measure_arch, resolve_table


def main(argv: list[str]) -> None:
    """Measure every table named in ``argv[:-1]``; write the JSON report to ``argv[-1]``."""
    warnings.simplefilter("ignore")  # the exporter's tracer warnings for fixed-size graphs
    names, out_path = argv[:-1], argv[-1]
    net = EASNet.from_pretrained().eval()
    report = {
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "command": "python bench/measure_table_span.py " + " ".join(argv),
        "tables": {},
    }
    for name in names:
        table = resolve_table(name)
        meta = table.meta
        backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
        row: dict[str, object] = {}
        for which, (arch, predicted) in (("fastest", table.fastest()), ("slowest", table.slowest())):
            ms = measure_arch(net, arch, backend, table.resolution, 5, warmup=1).median_ms
            row[which] = {
                "arch": arch.to_json(),
                "summary": arch.summary(),
                "predicted_ms": predicted,
                "measured_ms": ms,
            }
        fast, slow = row["fastest"], row["slowest"]
        row["predicted_ratio"] = slow["predicted_ms"] / fast["predicted_ms"]  # type: ignore[index]
        row["measured_ratio"] = slow["measured_ms"] / fast["measured_ms"]  # type: ignore[index]
        report["tables"][table.name] = row  # type: ignore[index]
        print(
            f"{table.name}: fastest {fast['summary']} predicted {fast['predicted_ms']:.1f} measured "  # type: ignore[index]
            f"{fast['measured_ms']:.1f} ms; slowest {slow['summary']} predicted {slow['predicted_ms']:.1f} "  # type: ignore[index]
            f"measured {slow['measured_ms']:.1f} ms; ratio predicted {row['predicted_ratio']:.2f}, "  # type: ignore[index]
            f"measured {row['measured_ratio']:.2f}",
            flush=True,
        )
    with open(out_path, "w") as f:
        f.write(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
