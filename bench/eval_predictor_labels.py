"""Does recalibrating each accuracy-dataset row on more BN batches make a better predictor? (not a test)

    python bench/eval_predictor_labels.py --noisy bench/results/accuracy_recal2.csv \
        --clean easnet_search/data/accuracy.csv --json bench/results/predictor_labels.json

Both CSVs hold the same sub-networks measured the same way but for the BN recalibration batches (2 and 8). On
the rows both have, in the clean file's order: the agreement of the two label sets (Kendall tau, mean absolute
difference), then ``fit`` on each (same seed, so the same held-out split), each predictor scored on its own
held-out labels and on the other file's labels for the same held-out rows. A predictor's tau against the
cleaner labels is the better estimate of how well it ranks.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import tempfile
from pathlib import Path

import numpy as np

from easnet_search.arch import Arch
from easnet_search.search.predictor.fitting import TEST_FRACTION, _split, fit, rank_metrics


def _rows(path: str) -> dict[str, dict[str, str]]:
    with open(path, newline="") as f:
        return {r["arch_id"]: r for r in csv.DictReader(f)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noisy", required=True, help="accuracy CSV recalibrated on fewer batches")
    parser.add_argument("--clean", required=True, help="the same sub-networks recalibrated on more batches")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    noisy, clean = _rows(args.noisy), _rows(args.clean)
    ids = [k for k in clean if k in noisy]
    with tempfile.TemporaryDirectory() as tmp:
        paths = {}
        for label, rows in (("noisy", noisy), ("clean", clean)):
            paths[label] = Path(tmp) / f"{label}.csv"
            with open(paths[label], "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=list(next(iter(rows.values()))))
                writer.writeheader()
                writer.writerows(rows[k] for k in ids)
        fitted = {label: fit(path, seed=args.seed) for label, path in paths.items()}
    y = {label: np.array([float(rows[k]["epe"]) for k in ids]) for label, rows in (("noisy", noisy), ("clean", clean))}
    _, test = _split(len(ids), args.seed, TEST_FRACTION)
    archs = [Arch.from_json(json.loads(clean[k]["arch"])) for k in ids]
    labels_tau = rank_metrics(y["noisy"], y["clean"])[1]
    out = {
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "args": vars(args),
        "rows": len(ids),
        "labels_kendall_tau": labels_tau,
        "labels_mean_abs_diff_px": float(np.mean(np.abs(y["noisy"] - y["clean"]))),
        "predictors": {},
    }
    print(
        f"{len(ids)} rows; the two label sets agree with Kendall tau {labels_tau:.3f}, "
        f"mean |difference| {out['labels_mean_abs_diff_px']:.3f} px"
    )
    for label, (predictor, report) in fitted.items():
        pred = predictor.predict([archs[i] for i in test])
        scores = {}
        for against in ("noisy", "clean"):
            rmse, tau, rho = rank_metrics(pred, y[against][test])
            scores[against] = {"rmse": rmse, "kendall_tau": tau, "spearman_rho": rho}
        out["predictors"][label] = {"model": report.model, "n_test": len(test), "held_out": scores}
        print(
            f"fitted on {label} labels ({report.model}): held-out tau {scores['noisy']['kendall_tau']:.3f} against "
            f"the noisy labels, {scores['clean']['kendall_tau']:.3f} against the clean ones; RMSE "
            f"{scores['noisy']['rmse']:.3f} / {scores['clean']['rmse']:.3f} px"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
