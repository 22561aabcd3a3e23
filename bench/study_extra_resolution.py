"""How many rows an extra run resolution needs: the predictor at 360x640 fitted on k rows measured there.

The accuracy dataset measures every row at 270x480 and 540x960; ``easnet accuracy-dataset --add-resolution
360x640`` adds 360x640 to its first rows. This study holds out ``--held-out`` of those rows entirely (their archs
leave the fit), fits the predictor with 0, 10, 20, 40, ... of the others also at 360x640, and judges it on the
held-out sub-networks at 360x640 against the real pair's part b (never a training term), also showing part a:

- Kendall tau at 360x640 (the ranking a 360x640 table's front depends on);
- the mean signed error at 360x640 (the level, which decides between run resolutions);
- "order across runs": for each held-out arch, the share of its (270, 360, 540) pairs the predictor orders as
  part b does (the choice of run resolution for one architecture).

k = 0 is the predictor without rows there (``at`` answers 360x640 with its 270x480 model); "interpolated" is a
resolution term without rows: the 270x480 and 540x960 predictions interpolated in log pixel count.

    python bench/study_extra_resolution.py --out bench/results/accuracy_extra_resolution.json
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import math
import platform
import tempfile
from pathlib import Path

import numpy as np
from scipy.stats import kendalltau

from easnet_search.arch import Arch
from easnet_search.search.accuracy_dataset import COLUMNS
from easnet_search.search.predictor import fit

EXTRA, LOW, HIGH = (360, 640), (270, 480), (540, 960)


def _write(path: Path, rows: list[dict[str, str]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def _without_extra(row: dict[str, str]) -> dict[str, str]:
    terms = {k: v for k, v in json.loads(row["terms"]).items() if not k.startswith(f"real{EXTRA[0]}_")}
    return {**row, "terms": json.dumps(terms, separators=(",", ":"))}


def _judge(predictor, archs: list[Arch], terms: list[dict[str, float]], interpolate: bool = False) -> dict:
    low, high = predictor.at(LOW).predict(archs), predictor.at(HIGH).predict(archs)
    if interpolate:
        t = (math.log(EXTRA[0] * EXTRA[1]) - math.log(LOW[0] * LOW[1])) / (
            math.log(HIGH[0] * HIGH[1]) - math.log(LOW[0] * LOW[1])
        )
        mid = (1 - t) * low + t * high
    else:
        mid = predictor.at(EXTRA).predict(archs)
    out: dict[str, float] = {}
    for part in ("a", "b"):
        y = np.array([t[f"real{EXTRA[0]}_{part}"] for t in terms])
        out[f"tau_{part}"] = float(kendalltau(mid, y).statistic)
        out[f"bias_{part}"] = float(np.mean(mid - y))
        out[f"rmse_{part}"] = float(np.sqrt(np.mean((mid - y) ** 2)))
    agree = []
    for i, t in enumerate(terms):
        pred = {LOW: low[i], EXTRA: mid[i], HIGH: high[i]}
        true = {r: t[f"real{r[0]}_b"] for r in pred}
        for r1, r2 in ((LOW, EXTRA), (EXTRA, HIGH), (LOW, HIGH)):
            agree.append((pred[r1] < pred[r2]) == (true[r1] < true[r2]))
    out["order_across_runs_b"] = float(np.mean(agree))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="easnet_search/data/accuracy.csv")
    parser.add_argument("--held-out", type=int, default=40)
    parser.add_argument("--ks", default="0,10,20,40,80")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--out", default="bench/results/accuracy_extra_resolution.json")
    args = parser.parse_args()
    with open(args.data, newline="") as f:
        rows = list(csv.DictReader(f))
    extra = [i for i, r in enumerate(rows) if f"real{EXTRA[0]}_a" in json.loads(r["terms"])]
    results: dict[str, list[dict]] = {}
    for seed in (int(s) for s in args.seeds.split(",")):
        perm = list(np.random.default_rng(seed).permutation(extra))
        held, pool = perm[: args.held_out], perm[args.held_out :]
        archs = [Arch.from_json(json.loads(rows[i]["arch"])) for i in held]
        terms = [json.loads(rows[i]["terms"]) for i in held]
        for k in (int(v) for v in args.ks.split(",")):
            if k > len(pool):
                continue
            keep = set(pool[:k])
            train = [rows[i] if i in keep else _without_extra(rows[i]) for i in range(len(rows)) if i not in held]
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "train.csv"
                _write(path, train)
                predictor, _ = fit(path, seed=0, models=["gradient_boosting"])
            results.setdefault(str(k), []).append(_judge(predictor, archs, terms))
            if k == 0:
                results.setdefault("interpolated", []).append(_judge(predictor, archs, terms, interpolate=True))
            print(seed, k, results[str(k)][-1], flush=True)
    summary = {name: {m: float(np.mean([r[m] for r in rs])) for m in rs[0]} for name, rs in results.items()}
    report = {
        "command": "python bench/study_extra_resolution.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()),
        "machine": f"{platform.processor() or platform.machine()}, {__import__('os').cpu_count()} cores",
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "rows_with_extra": len(extra),
        "held_out": args.held_out,
        "mean_over_seeds": summary,
        "per_seed": results,
    }
    Path(args.out).write_text(json.dumps(report, indent=1) + "\n")
    for name, m in summary.items():
        print(
            f"k={name:>12}: tau b {m['tau_b']:.3f} (a {m['tau_a']:.3f}), bias b {m['bias_b']:+.3f} px, "
            f"RMSE b {m['rmse_b']:.3f}, order across runs {m['order_across_runs_b']:.2f}"
        )


if __name__ == "__main__":
    main()
