"""A budget sweep for a camera: the answers over run resolutions against each run resolution's own answer.

    python bench/eval_camera_sweep.py --json bench/results/camera_sweep.json

For the default device (``easnet-search --budget B`` with no --device) and a 540x960 camera, at each budget: the
product's answer (run resolution and architecture chosen together, ``choose_subnet``), and the answer each run
resolution of the family gives alone within the budget less its resize cost. Every answer is extracted with the
deployment recipe, run on the real Scene Flow sample pair at its run resolution and scored at 540x960 on the
pair's part b (never an accuracy-dataset term; cached with ``bench/eval_search_regret.py``'s scores).
Deterministic measurements, not timings.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from eval_search_regret import score_key, score_missing  # noqa: E402

from easnet_search.io import atomic_write_bytes  # noqa: E402


def main() -> None:
    from easnet_search.latency import TableCatalog
    from easnet_search.search.budget import NoFeasibleArch
    from easnet_search.search.find import best_subnet, choose_subnet
    from easnet_search.search.predictor import AccuracyPredictor
    from easnet_search.stereo import format_resolution, parse_resolution

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None)
    parser.add_argument("--camera", default="540x960")
    parser.add_argument("--budgets", default="100,150,250,400,600")
    parser.add_argument("--cache", type=Path, default=Path("bench/results/real_pair_scores.json"))
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    predictor = AccuracyPredictor.open(None)
    family = TableCatalog().resolve_family(args.device, parse_resolution(args.camera))
    plan = []
    for budget in (float(b) for b in args.budgets.split(",")):
        choice, _ = choose_subnet(family, budget, predictor)
        alone = {}
        for entry in family.entries:
            try:
                c, _ = best_subnet(entry.table, budget - family.resize_ms(entry), predictor)
                alone[format_resolution(entry.resolution)] = c
            except NoFeasibleArch:
                continue
        plan.append((budget, choice, alone))

    cache = json.loads(args.cache.read_text()) if args.cache.exists() else {}
    todo = {}
    for _, choice, alone in plan:
        for c in [choice, *alone.values()]:
            k = score_key(c.arch, c.run)
            if k not in cache:
                todo[k] = (k, c.arch.to_json(), tuple(c.run))
    score_missing(todo, cache, args.cache, args.workers)

    rows = []
    for budget, choice, alone in plan:
        true = cache[score_key(choice.arch, choice.run)]["b"]
        single = {res: cache[score_key(c.arch, c.run)]["b"] for res, c in alone.items()}
        rows.append(
            {
                "budget_ms": budget,
                "run_resolution": format_resolution(choice.run),
                "answer": choice.arch.summary(),
                "answer_arch": choice.arch.to_json(),
                "predicted_ms": round(choice.predicted_latency_ms, 2),
                "resize_ms": round(choice.resize_ms, 3),
                "predicted_epe": round(choice.predicted_epe, 3),
                "true_epe_b": round(true, 3),
                "single_resolution_true_epe_b": {k: round(v, 3) for k, v in single.items()},
                "best_single_b": round(min(single.values()), 3),
                "beats_or_equals_best_single": bool(true <= min(single.values()) + 1e-9),
            }
        )
    rises = [max(0.0, b["true_epe_b"] - a["true_epe_b"]) for a, b in zip(rows, rows[1:])]
    out = {
        "device": family.name,
        "camera": format_resolution(family.camera),
        "runs": [format_resolution(e.resolution) for e in family.entries],
        "rows": rows,
        "max_rise_with_budget": round(max(rises, default=0.0), 3),
        "answers_beating_or_equal_to_best_single": sum(r["beats_or_equals_best_single"] for r in rows),
    }
    print(f"{family.name}, camera {out['camera']}, run resolutions {out['runs']}")
    print("| budget (ms) | run at | predicted ms | true EPE, part b (px) | each run resolution alone (px) |")
    print("|---|---|---|---|---|")
    for r in rows:
        alone = ", ".join(f"{k}: {v:.2f}" for k, v in r["single_resolution_true_epe_b"].items())
        print(
            f"| {r['budget_ms']:g} | {r['run_resolution']} | {r['predicted_ms']:.1f} | {r['true_epe_b']:.2f} | {alone} |"
        )
    print(f"largest rise with the budget: {out['max_rise_with_budget']:.3f} px; "
          f"{out['answers_beating_or_equal_to_best_single']}/{len(rows)} answers beat or equal the best single one")  # fmt: skip
    if args.json:
        atomic_write_bytes(args.json, json.dumps(out, indent=1).encode())


if __name__ == "__main__":
    main()
