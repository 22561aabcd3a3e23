"""Latency tables against this machine: drift, calibration, the level check, warm-up and the tables' span.

    python bench/drift.py calibrate --device NAME --rounds 5 --save-dir runs/cal/tables \\
        --json bench/results/drift/calibrate/NAME.json
    EASNET_TABLES_DIR=runs/cal/tables python bench/drift.py calibrate --device NAME --rounds 3 --no-calibrate --busy 1
    python bench/drift.py level --device NAME --repeat 2 --json bench/results/drift/level/NAME.json
    python bench/drift.py warmup --device NAME --json bench/results/drift/warmup.json
    python bench/drift.py timing-sets --device cpu-xeon-2c-openvino-bf16-270x480 --alone
    python bench/drift.py span --device A --device B --json bench/results/drift/table_span.json

``calibrate``: per table the machine fingerprint's ratio (now / when the table was measured), 8 sub-networks (L,
M, S and 5 sampled, none of them the calibration's own: :func:`bench_archs`) measured end to end in interleaved
rounds against the table's predictions, then ``calibrate_table`` (timed), then the fingerprint and the same 8
again against the new predictions (``--no-calibrate``: the first half only, a drift point). ``level``: what
``easnet-search --adjust-to-machine`` does: the level check, then the same 8 against the table's and the adjusted
predictions, ``--repeat`` times. ``warmup``: each call of freshly prepared EASNet-M and -S over the table's
prediction, in a fresh process and prepared again (what chose ``WARMUP_ROUNDS``). ``timing-sets``: the bench's 8
and the calibration's 7 sub-networks timed apart, together and (``--alone``) one by one. ``span``: each table's
fastest and slowest sub-network measured in the same minute. ``--busy N`` runs N CPU-spinning processes beside.
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing
import statistics
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import harness
import numpy as np

from easnet_search import Arch, EASNet
from easnet_search.latency import TableCatalog, make_backend, measure_arch
from easnet_search.latency.calibrate import calibrate_table, calibration_archs, validation_figures
from easnet_search.latency.fingerprint import compare, measure_fingerprint
from easnet_search.latency.level import measure_level
from easnet_search.latency.timing import image_pair, time_archs


def _spin() -> None:
    while True:
        pass


@contextmanager
def busy(n: int) -> Iterator[None]:
    """``n`` processes that spin on the CPU for the duration (a busy machine)."""
    burners = [multiprocessing.Process(target=_spin, daemon=True) for _ in range(n)]
    for b in burners:
        b.start()
    try:
        yield
    finally:
        for b in burners:
            b.terminate()


def bench_archs(table: Any) -> list[Arch]:
    """L, M, S and 5 sampled sub-networks (seed 2026), none of them one the calibration times."""
    taken = {a.id for a in calibration_archs(table)}
    rng = np.random.default_rng(2026)
    out = [Arch.preset(n) for n in ("L", "M", "S")]
    while len(out) < 8:
        a = Arch.sample(rng).canonical()
        if a.id not in taken and a.id not in {b.id for b in out}:
            out.append(a)
    return out


def _backend(table: Any) -> Any:
    meta = table.meta
    return make_backend(meta["backend"], meta["device"], meta["dtype"])


def _measure(net: EASNet, table: Any, archs: list[Arch], rounds: int) -> list[float]:
    """Steady-state ms as a long-running process sees them: ``time_archs`` (warm-up rounds, interleaved rounds)."""
    return time_archs(net, _backend(table), archs, table.resolution, rounds)


def _fingerprint_ratio(name: str, table: Any) -> float | None:
    now = measure_fingerprint(table.resolution, table.meta["dtype"])
    return compare(name, table.meta.get("fingerprint"), now).ratio


def _over(measured: list[float], predicted: list[float]) -> float:
    return statistics.median(m / p for m, p in zip(measured, predicted))


def _table(name: str) -> Any:
    return TableCatalog().resolve(name).table


def _calibrate_one(net: EASNet, name: str, args: argparse.Namespace) -> dict[str, Any]:
    table = _table(name)
    archs = bench_archs(table)
    ratio = _fingerprint_ratio(name, table)
    predicted = [table.predict(a) for a in archs]
    measured = _measure(net, table, archs, args.rounds)
    row: dict[str, Any] = {
        "table": name,
        "busy": args.busy,
        "archs": [a.to_json() for a in archs],
        "fingerprint_ratio_vs_table": ratio,
        "measured_over_predicted": _over(measured, predicted),
        "before": validation_figures(predicted, measured),
        "measured_ms": measured,
        "predicted_ms": predicted,
    }
    print(f"{name} (busy {args.busy}): fingerprint {ratio or float('nan'):.2f}x, measured/predicted "
          f"{row['measured_over_predicted']:.2f}, {100 * row['before']['within_10pct']:.0f} % within +/-10 %",
          flush=True)  # fmt: skip
    if args.no_calibrate:
        return row
    report = calibrate_table(table, net)
    new = report.table
    if args.save_dir:
        new.save(Path(args.save_dir) / f"{name}.json")
    measured_after = _measure(net, new, archs, args.rounds)
    predicted_after = [new.predict(a) for a in archs]
    row.update(
        calibrate_s=report.seconds,
        fingerprint_ratio_after_calibrate=_fingerprint_ratio(name, new),
        measured_over_predicted_after=_over(measured_after, predicted_after),
        after=validation_figures(predicted_after, measured_after),
        measured_after_ms=measured_after,
        predicted_after_ms=predicted_after,
    )
    print(f"  calibrate {report.seconds:.0f} s; after: {100 * row['after']['within_10pct']:.0f} % within "
          f"(measured/predicted {row['measured_over_predicted_after']:.2f})", flush=True)  # fmt: skip
    return row


def _level_one(net: EASNet, name: str, args: argparse.Namespace) -> list[dict[str, Any]]:
    table = _table(name)
    archs = bench_archs(table)
    predicted = [table.predict(a) for a in archs]
    rows = []
    for k in range(args.repeat):  # re-measured each time, as each --adjust-to-machine call would
        ratio = _fingerprint_ratio(name, table)
        level = measure_level(table, net)
        adjusted = level.apply(table)
        measured = _measure(net, table, archs, args.rounds)
        predicted_adjusted = [adjusted.predict(a) for a in archs]
        row = {
            "table": name,
            "busy": args.busy,
            "repeat": k,
            "archs": [a.to_json() for a in archs],
            "fingerprint_ratio_vs_table": ratio,
            "level": level.to_json(),
            "measured_over_predicted": _over(measured, predicted),
            "as_shipped": validation_figures(predicted, measured),
            "adjusted": validation_figures(predicted_adjusted, measured),
            "measured_ms": measured,
            "predicted_ms": predicted,
            "predicted_adjusted_ms": predicted_adjusted,
        }
        rows.append(row)
        print(f"{name} (busy {args.busy}, #{k}): level {level.ratio:.2f} in {level.seconds:.1f} s; within +/-10 %: "
              f"as shipped {100 * row['as_shipped']['within_10pct']:.0f} %, adjusted "
              f"{100 * row['adjusted']['within_10pct']:.0f} % (MAPE {row['adjusted']['mape']:.1f} %)",
              flush=True)  # fmt: skip
    return rows


def _per_table(fn: Callable[[EASNet, str, argparse.Namespace], Any]) -> Callable[[argparse.Namespace], None]:
    def run(args: argparse.Namespace) -> None:
        net = EASNet.from_pretrained()
        rows: list[Any] = []
        with busy(args.busy):
            for name in args.device:
                got = fn(net, name, args)
                rows.extend(got if isinstance(got, list) else [got])
        if args.json:
            harness.write_report(args.json, {"rows": rows})

    return run


def _warmup_one(net: EASNet, name: str, args: argparse.Namespace) -> list[dict[str, Any]]:
    table = _table(name)
    archs = {n: Arch.preset(n) for n in ("M", "S")}
    rows = []
    for phase in ("fresh process", "prepared again"):
        backend = _backend(table)
        images = image_pair(table.resolution, 0)
        runs = {n: backend.prepare(net.extract(a, recalibrate=None).fuse().eval(), images) for n, a in archs.items()}
        times = harness.alternate(runs, args.rounds, warmup=0)  # no warm-up: the first calls are the point
        ratios = {n: [1e3 * t / table.predict(archs[n]) for t in ts] for n, ts in times.items()}
        steady = {n: statistics.median(r[args.rounds // 2 :]) for n, r in ratios.items()}
        rows.append({"table": name, "phase": phase, "over_predicted": ratios, "steady": steady})
        print(f"{name}, {phase}: " + "; ".join(f"{n} " + " ".join(f"{v / steady[n]:.2f}" for v in r)
              for n, r in ratios.items()) + " (each call / the steady median of the second half)", flush=True)  # fmt: skip
    return rows


def _timing_sets(args: argparse.Namespace) -> None:
    table = _table(args.device[0])
    net = EASNet.from_pretrained()
    bench, cal = bench_archs(table), calibration_archs(table)
    lines: dict[str, list[float]] = {}

    def together(label: str, archs: list[Arch]) -> None:
        ms = time_archs(net, _backend(table), archs, table.resolution, args.rounds)
        lines[f"{label} ({len(archs)}, interleaved)"] = [m / table.predict(a) for m, a in zip(ms, archs)]

    def alone(label: str, archs: list[Arch]) -> None:
        out = []
        for a in archs:
            out.append(time_archs(net, _backend(table), [a], table.resolution, args.rounds)[0] / table.predict(a))
            gc.collect()
        lines[f"{label} ({len(archs)}, each alone)"] = out

    steps: list[tuple[Callable[[str, list[Arch]], None], str, list[Arch]]] = [
        (together, "bench set", bench),
        (together, "calibration set", cal),
        (together, "bench set", bench),
        (together, "calibration L, M, S", cal[:3]),
        (together, "calibration, the rest", cal[3:]),
        (together, "both sets", bench + cal),
    ]
    if args.alone:
        steps = [(alone, "calibration set", cal), *steps, (alone, "bench set", bench), (alone, "calibration set", cal)]
    measured = []
    for fn, label, archs in steps:
        fn(label, archs)
        key = list(lines)[-1]
        measured.append({"what": key, "measured_over_predicted": lines[key]})
        print(f"{key}:", " ".join(f"{r:.2f}" for r in lines[key]), flush=True)
    if args.json:
        harness.write_report(args.json, {"table": table.name, "rows": measured})


def _span(args: argparse.Namespace) -> None:
    net = EASNet.from_pretrained().eval()
    tables: dict[str, Any] = {}
    for name in args.device:
        table = _table(name)
        row: dict[str, Any] = {}
        for which, (arch, predicted) in (("fastest", table.fastest()), ("slowest", table.slowest())):
            ms = measure_arch(net, arch, _backend(table), table.resolution, args.rounds, warmup=1).median_ms
            row[which] = {
                "arch": arch.to_json(),
                "summary": arch.summary(),
                "predicted_ms": predicted,
                "measured_ms": ms,
            }
        fast, slow = row["fastest"], row["slowest"]
        row["predicted_ratio"] = slow["predicted_ms"] / fast["predicted_ms"]
        row["measured_ratio"] = slow["measured_ms"] / fast["measured_ms"]
        tables[table.name] = row
        print(f"{table.name}: fastest {fast['summary']} predicted {fast['predicted_ms']:.1f} measured "
              f"{fast['measured_ms']:.1f} ms; slowest {slow['summary']} predicted {slow['predicted_ms']:.1f} measured "
              f"{slow['measured_ms']:.1f} ms", flush=True)  # fmt: skip
    if args.json:
        harness.write_report(args.json, {"tables": tables})


def _common(p: argparse.ArgumentParser, rounds: int, busy_option: bool = True) -> None:
    p.add_argument("--device", action="append", required=True, help="table name (repeatable)")
    p.add_argument("--rounds", type=int, default=rounds, help=f"timed rounds (default {rounds})")
    if busy_option:
        p.add_argument("--busy", type=int, default=0, help="CPU-spinning processes beside the run")
    harness.add_json(p)


def _add_calibrate(p: argparse.ArgumentParser) -> None:
    _common(p, 5)
    p.add_argument("--save-dir", default=None, help="write the recalibrated tables here (then EASNET_TABLES_DIR=it)")
    p.add_argument("--no-calibrate", action="store_true", help="only measure against the table as it is (drift)")


def _add_level(p: argparse.ArgumentParser) -> None:
    _common(p, 5)
    p.add_argument("--repeat", type=int, default=1, help="level check + measurement repeats per table")


def _add_timing_sets(p: argparse.ArgumentParser) -> None:
    _common(p, 3, busy_option=False)
    p.add_argument("--alone", action="store_true", help="also time each sub-network by itself")


COMMANDS: dict[str, harness.Command] = {
    "calibrate": ("tables against this machine before and after easnet calibrate", _add_calibrate,
                  _per_table(_calibrate_one)),
    "level": ("tables as shipped and adjusted by the level check", _add_level, _per_table(_level_one)),
    "warmup": ("calls a freshly prepared network needs to reach its steady speed", lambda p: _common(p, 12),
               _per_table(_warmup_one)),
    "timing-sets": ("the bench's and the calibration's sub-networks timed apart and together", _add_timing_sets,
                    _timing_sets),
    "span": ("each table's fastest and slowest sub-network measured end to end", lambda p: _common(p, 5, False),
             _span),
}  # fmt: skip


if __name__ == "__main__":
    harness.run_commands(__doc__.splitlines()[0], COMMANDS)
