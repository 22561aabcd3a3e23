"""The accuracy predictor judged on the real pair: held-out sub-networks, and how many rows an extra run resolution needs.

    python bench/predictor.py real --json bench/results/predictor/real_pair.json
    python bench/predictor.py extra-resolution --json bench/results/predictor/extra_resolution.json

``real``: the held-out split of the shipped dataset (``fit``'s own: 20 %, seed 0), minus every sub-network of the
protocol study (``bench/results/protocol/study.json``): for each, its EPE on the real pair's part ``b`` (never a row
target) at each run resolution, against the shipped predictor asked at that resolution; ``--old``, a predictor
fitted on the synthetic protocol; the stricter check, a predictor fitted on the pair's left half only, judged on its
right half; and the FLOPs baseline (fewer FLOPs, higher EPE). Kendall tau each.

``extra-resolution``: the accuracy dataset measures every row at 270x480 and 540x960; ``easnet accuracy-dataset
--add-resolution 360x640`` adds 360x640 to its first rows. This holds out ``--held-out`` of those rows entirely, fits
the predictor with 0, 10, 20, 40, ... of the others also at 360x640, and judges it on the held-out sub-networks at
360x640 against part b (also part a): Kendall tau, the mean signed error (the level, which decides between run
resolutions) and "order across runs" (the share of each arch's (270, 360, 540) pairs ordered as part b does). k = 0
is the predictor without rows there; "interpolated": the 270x480 and 540x960 predictions interpolated in log pixel
count. Deterministic computations, not timings.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import tempfile
from pathlib import Path

import harness
import numpy as np
from scipy.stats import kendalltau

from easnet_search.arch import Arch
from easnet_search.search.accuracy_dataset import COLUMNS
from easnet_search.search.encoding import arch_flops
from easnet_search.search.predictor import DEFAULT_DATA, AccuracyPredictor, fit, read_accuracy_csv
from easnet_search.search.predictor.fitting import TEST_FRACTION, _split


def _tau(a: np.ndarray, b: np.ndarray) -> float:
    return float(kendalltau(a, b).statistic)


def _real(args: argparse.Namespace) -> None:

    data = read_accuracy_csv(args.data)
    predictor = AccuracyPredictor.open(args.predictor)
    _, test = _split(len(data.archs), 0, TEST_FRACTION)
    study = {Arch.from_json(r["arch"]).canonical() for r in harness.read_figures(args.study)["rows"].values()}
    rows = [i for i in test if data.archs[i] not in study]
    archs = [data.archs[i] for i in rows]
    strict, _ = fit(args.data, target="real-pair-left")
    old = AccuracyPredictor.load(args.old) if Path(args.old).is_file() else None
    out: dict = {"n": len(rows), "held_out": len(test), "resolutions": {}}
    print(f"{len(rows)} held-out sub-networks outside the protocol study ({len(test)} held out)")
    print(
        "| run at | shipped predictor vs part b | synthetic-protocol predictor vs part b | "
        "fitted on the left half, vs the right half | FLOPs vs part b |"
    )
    print("|---|---|---|---|---|")
    for res in predictor.resolutions:
        # an extra run resolution was measured on the first rows only: those of them held out
        at = [i for i in rows if f"real{res[0]}_b" in data.terms[i]]
        archs = [data.archs[i] for i in at]
        b = np.array([data.terms[i][f"real{res[0]}_b"] for i in at])
        right = np.array([data.terms[i][f"real{res[0]}_right"] for i in at])
        fig = {
            "shipped_vs_b": _tau(predictor.at(res).predict(archs), b),
            "synthetic_vs_b": _tau(old.at(res).predict(archs), b) if old is not None else None,
            "left_fit_vs_right": _tau(strict.at(res).predict(archs), right),
            "flops_vs_b": _tau(-np.array([arch_flops(a, res) for a in archs], dtype=float), b),
        }
        fig["n"] = len(at)
        out["resolutions"][f"{res[0]}x{res[1]}"] = fig
        syn = f"{fig['synthetic_vs_b']:.3f}" if fig["synthetic_vs_b"] is not None else "-"
        print(
            f"| {res[0]}x{res[1]} | {fig['shipped_vs_b']:.3f} | {syn} | {fig['left_fit_vs_right']:.3f} | "
            f"{fig['flops_vs_b']:.3f} |"
        )
    if args.json:
        harness.write_report(args.json, out)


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


def _extra_resolution(args: argparse.Namespace) -> None:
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
        "rows_with_extra": len(extra),
        "held_out": args.held_out,
        "mean_over_seeds": summary,
        "per_seed": results,
    }
    if args.json:
        harness.write_report(args.json, report)
    for name, m in summary.items():
        print(
            f"k={name:>12}: tau b {m['tau_b']:.3f} (a {m['tau_a']:.3f}), bias b {m['bias_b']:+.3f} px, "
            f"RMSE b {m['rmse_b']:.3f}, order across runs {m['order_across_runs_b']:.2f}"
        )


def _add_real(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--predictor", default=None, help="default: the shipped one")
    p.add_argument("--old", default=str(harness.RESULTS / "predictor" / "synthetic_protocol_predictor.json"))
    p.add_argument("--study", default=str(harness.RESULTS / "protocol" / "study.json"))
    harness.add_json(p)


def _add_extra(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default=str(DEFAULT_DATA))
    p.add_argument("--held-out", type=int, default=40)
    p.add_argument("--ks", default="0,10,20,40,80")
    p.add_argument("--seeds", default="0,1")
    harness.add_json(p, str(harness.RESULTS / "predictor" / "extra_resolution.json"))


COMMANDS: dict[str, harness.Command] = {
    "real": ("how the predictor ranks held-out sub-networks on the real pair", _add_real, _real),
    "extra-resolution": ("how many rows an extra run resolution needs", _add_extra, _extra_resolution),
}


if __name__ == "__main__":
    harness.run_commands(__doc__.splitlines()[0], COMMANDS)
