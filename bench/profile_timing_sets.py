"""Is a slow calibration the calibration's sub-networks, their order, or the moment? (not a test)

    python bench/profile_timing_sets.py --device cpu-xeon-2c-openvino-bf16-270x480 [--alone]

In one process, times the calibration bench's 8 sub-networks (``bench_calibrate._archs``) and the 7 calibration
sub-networks (``calibration_archs``) with ``time_archs`` (interleaved rounds), alternately: bench, calibration,
bench, then L/M/S of the calibration set and the rest of it apart, then all 15 together. ``--alone`` also times
every sub-network by itself (prepared, warmed up, timed, released) before and after. Each figure is measured /
predicted by the shipped table.
"""

from __future__ import annotations

import argparse
import gc

from bench_calibrate import _archs

from easnet_search import EASNet
from easnet_search.latency import TableCatalog, make_backend
from easnet_search.latency.calibrate import calibration_archs, time_archs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", required=True, help="table name")
    parser.add_argument("--alone", action="store_true", help="also time each sub-network by itself")
    args = parser.parse_args()
    table = TableCatalog().resolve(args.device).table
    meta = table.meta
    net = EASNet.from_pretrained()
    bench, cal = _archs(table), calibration_archs(table)

    def together(label: str, archs: list) -> None:  # type: ignore[type-arg]
        backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
        ms = time_archs(net, backend, archs, table.resolution, 3)
        print(
            f"{label} ({len(archs)}, interleaved):",
            " ".join(f"{m / table.predict(a):.2f}" for m, a in zip(ms, archs)),
            flush=True,
        )

    def alone(label: str, archs: list) -> None:  # type: ignore[type-arg]
        backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
        out = []
        for a in archs:
            out.append(time_archs(net, backend, [a], table.resolution, 3)[0] / table.predict(a))
            gc.collect()
        print(f"{label} ({len(archs)}, each alone):", " ".join(f"{r:.2f}" for r in out), flush=True)

    if args.alone:
        alone("calibration set", cal)
    together("bench set", bench)
    together("calibration set", cal)
    together("bench set", bench)
    together("calibration L, M, S", cal[:3])
    together("calibration, the rest", cal[3:])
    together("both sets", bench + cal)
    if args.alone:
        alone("bench set", bench)
        alone("calibration set", cal)


if __name__ == "__main__":
    main()
