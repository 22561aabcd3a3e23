"""How long ``lookup_subnet`` takes from Python (a benchmark, not a test).

    python bench/bench_lookup.py --json bench/results/lookup.json

Times ``lookup_subnet(table, budget)`` with the default predictor (``AccuracyPredictor.default()`` inside the
call, as a user writes it) on a shipped table and on a calibrated copy of it (``with_calibration``, the kind of
table ``easnet calibrate`` gives), over budgets spread across the table's range: the first call (which reads the
stored front) and the median of ``--repeats`` later calls, each call timed alone. Then the same with a new
calibrated copy made before every call (a table object the lookup has never seen: its entries are hashed again).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import time

import numpy as np

from easnet_search.io import atomic_write_bytes
from easnet_search.latency import resolve_table
from easnet_search.latency.profile import device_model
from easnet_search.search.find import lookup_subnet


def _time(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return (time.perf_counter() - t0) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu-xeon-2c-openvino-bf16-540x960")
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    table = resolve_table(args.device)
    copy = table.with_calibration(table.calibration)
    lo, hi = table.fastest()[1], table.slowest()[1]
    budgets = [float(b) for b in np.linspace(lo * 1.01, hi, 16)]
    out: dict[str, object] = {
        "command": f"python bench/bench_lookup.py --device {args.device} --repeats {args.repeats}",
        "cpu": device_model("cpu"),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="minutes"),
    }
    cycle = [budgets[i % len(budgets)] for i in range(args.repeats)]
    for name, t in (("shipped table", table), ("calibrated copy", copy)):
        first = _time(lambda t=t: lookup_subnet(t, budgets[0]))
        later = [_time(lambda t=t, b=b: lookup_subnet(t, b)) for b in cycle]
        out[name] = {"first_us": round(first, 1), "median_us": round(statistics.median(later), 1)}
        print(f"{name}: first call {first:.0f} us, then median {statistics.median(later):.1f} us", flush=True)
    fresh = [
        _time(lambda b=b: lookup_subnet(table.with_calibration(table.calibration), b))
        for b in cycle[: max(10, args.repeats // 10)]
    ]
    out["new copy every call"] = {"median_us": round(statistics.median(fresh), 1)}
    print(f"a new calibrated copy every call: median {statistics.median(fresh):.0f} us", flush=True)
    if args.json:
        atomic_write_bytes(args.json, (json.dumps(out, indent=2) + "\n").encode())


if __name__ == "__main__":
    main()
