"""How many calls a freshly prepared network needs before it runs at its steady speed, per backend (not a test).

    python bench/profile_warmup.py --device cpu-xeon-2c-openvino-bf16-270x480 --json bench/results/warmup.json

In a fresh process, EASNet-M and -S are prepared on the table's backend and called alternately ``--rounds``
times; then prepared again (new networks, warm process) and called ``--rounds`` times more. Each call's time is
printed as a multiple of the table's prediction, so the first calls' excess shows against the steady state. This
is what chose ``calibrate.WARMUP_ROUNDS``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import statistics
import time
from pathlib import Path

from easnet_search import Arch, EASNet
from easnet_search.latency import TableCatalog, make_backend
from easnet_search.latency.profile import _image_pair


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", action="append", required=True, help="table name (repeatable)")
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    net = EASNet.from_pretrained()
    rows = []
    for name in args.device:
        table = TableCatalog().resolve(name).table
        meta = table.meta
        for phase in ("fresh process", "prepared again"):
            backend = make_backend(meta["backend"], meta["device"], meta["dtype"])
            images = _image_pair(table.resolution, 0)
            archs = {n: Arch.preset(n) for n in ("M", "S")}
            runs = {
                n: backend.prepare(net.extract(a, calibration=None).fuse().eval(), images) for n, a in archs.items()
            }
            ratios: dict[str, list[float]] = {n: [] for n in runs}
            for _ in range(args.rounds):
                for n, run in runs.items():
                    t0 = time.perf_counter()
                    run()
                    ratios[n].append((time.perf_counter() - t0) * 1e3 / table.predict(archs[n]))
            steady = {n: statistics.median(r[args.rounds // 2 :]) for n, r in ratios.items()}
            rows.append({"table": name, "phase": phase, "over_predicted": ratios, "steady": steady})
            print(
                f"{name}, {phase}: "
                + "; ".join(f"{n} " + " ".join(f"{v / steady[n]:.2f}" for v in r) for n, r in ratios.items())
                + " (each call / the steady median of the second half)",
                flush=True,
            )
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = {"date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), "args": vars(args), "rows": rows}
        path.write_text(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
