"""Latency tables against this machine, before and right after ``easnet calibrate`` (not a test).

    python bench/bench_calibrate.py --device cpu-xeon-2c-openvino-bf16-270x480 --json bench/results/calibrate.json
    python bench/bench_calibrate.py --device ... --busy 1      # the same with one CPU-burning process beside it

Per table: the machine fingerprint's ratio (now / when the table was measured), 8 sub-networks (L, M, S and 5
sampled, none of them the calibration's own) measured end to end in interleaved rounds against the table's
predictions, then ``calibrate_table`` (timed), then the fingerprint and the same 8 measured again against the new
predictions. ``--busy N`` starts N processes that spin on the CPU for the whole run (a busy machine), so the
fingerprint's ratio can be compared with the measured/predicted ratio it is meant to anticipate: calibrate on a
quiet machine with ``--save-dir D``, then run ``EASNET_TABLES_DIR=D ... --busy 1`` against those tables.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import multiprocessing
import platform
import statistics
from pathlib import Path

import numpy as np

from easnet_search import Arch, EASNet
from easnet_search.latency import TableCatalog, make_backend
from easnet_search.latency.calibrate import calibrate_table, calibration_archs, time_archs
from easnet_search.latency.fingerprint import compare, measure_fingerprint
from easnet_search.latency.profile import device_model, validation_figures


def _spin() -> None:
    while True:
        pass


def _archs(table) -> list[Arch]:  # type: ignore[no-untyped-def]
    taken = {a.id for a in calibration_archs(table)}
    rng = np.random.default_rng(2026)
    out = [Arch.preset(n) for n in ("L", "M", "S")]
    while len(out) < 8:
        a = Arch.sample(rng).canonical()
        if a.id not in taken and a.id not in {b.id for b in out}:
            out.append(a)
    return out


def _measure(net, table, archs, rounds: int) -> list[float]:  # type: ignore[no-untyped-def]
    """Steady-state latency as a user's long-running process sees it: ``calibrate.time_archs`` (its warm-up rounds,
    then ``rounds`` interleaved timed rounds, medians)."""
    meta = table.meta
    backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
    return time_archs(net, backend, archs, table.resolution, rounds)


def _drift_row(name, busy, archs, ratio, predicted, measured) -> dict:  # type: ignore[no-untyped-def]
    return {
        "table": name,
        "busy": busy,
        "archs": [a.to_json() for a in archs],
        "fingerprint_ratio_vs_table": ratio,
        "measured_over_predicted": statistics.median(m / p for m, p in zip(measured, predicted)),
        "figures": validation_figures(predicted, measured),
        "measured_ms": measured,
        "predicted_ms": predicted,
    }


def write_report(path: str, args: argparse.Namespace, rows: list) -> None:  # type: ignore[type-arg]
    """The bench's JSON report (date, machine, arguments, rows), written atomically."""
    doc = {
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{device_model('cpu')}, {platform.machine()}",
        "args": vars(args),
        "rows": rows,
    }
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=2))
    tmp.replace(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", action="append", required=True, help="table name (repeatable)")
    parser.add_argument("--rounds", type=int, default=5, help="timed rounds of the 8 sub-networks")
    parser.add_argument("--busy", type=int, default=0, help="CPU-spinning processes beside the run")
    parser.add_argument(
        "--save-dir", default=None, help="write the recalibrated tables here (run again with EASNET_TABLES_DIR=it)"
    )
    parser.add_argument(
        "--no-calibrate", action="store_true", help="only measure against the table as it is (drift points)"
    )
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
            fp_before = compare(
                name, table.meta.get("fingerprint"), measure_fingerprint(table.resolution, table.meta["dtype"])
            )
            predicted = [table.predict(a) for a in archs]
            measured = _measure(net, table, archs, args.rounds)
            if args.no_calibrate:
                rows.append(_drift_row(name, args.busy, archs, fp_before.ratio, predicted, measured))
                print(
                    f"{name} (busy {args.busy}): fingerprint {fp_before.ratio or float('nan'):.2f}x, "
                    f"measured/predicted {rows[-1]['measured_over_predicted']:.2f}",
                    flush=True,
                )
                continue
            report = calibrate_table(table, net)
            new = report.table
            if args.save_dir:
                new.save(Path(args.save_dir) / f"{name}.json")
            fp_after = compare(
                name, new.meta.get("fingerprint"), measure_fingerprint(new.resolution, new.meta["dtype"])
            )
            measured_after = _measure(net, new, archs, args.rounds)
            predicted_after = [new.predict(a) for a in archs]
            row = {
                "table": name,
                "busy": args.busy,
                "archs": [a.to_json() for a in archs],
                "fingerprint_ratio_vs_table": fp_before.ratio,
                "measured_over_predicted_before": statistics.median(m / p for m, p in zip(measured, predicted)),
                "before": validation_figures(predicted, measured),
                "calibrate_s": report.seconds,
                "fingerprint_ratio_after_calibrate": fp_after.ratio,
                "measured_over_predicted_after": statistics.median(
                    m / p for m, p in zip(measured_after, predicted_after)
                ),
                "after": validation_figures(predicted_after, measured_after),
                "measured_ms": measured,
                "predicted_ms": predicted,
                "measured_after_ms": measured_after,
                "predicted_after_ms": predicted_after,
            }
            rows.append(row)
            print(
                f"{name} (busy {args.busy}): fingerprint {fp_before.ratio if fp_before.ratio else float('nan'):.2f}x, "
                f"measured/predicted {row['measured_over_predicted_before']:.2f}, "
                f"{100 * row['before']['within_10pct']:.0f} % within +/-10 % before; calibrate {report.seconds:.0f} s; "
                f"after: {100 * row['after']['within_10pct']:.0f} % within (measured/predicted "
                f"{row['measured_over_predicted_after']:.2f})",
                flush=True,
            )
    finally:
        for b in burners:
            b.terminate()
    if args.json:
        write_report(args.json, args, rows)


if __name__ == "__main__":
    main()
