"""What the search's answers lose on the real pair against the best sub-network the same table offers (not a test).

    python bench/eval_search_regret.py --json bench/results/search_regret.json

For each table (default: the shipped 270x480 tables and the default device at 540x960), 8 budgets evenly spaced
from its fastest to its slowest predicted latency: the answer of ``easnet-search --budget B`` (the product's path:
the stored front, else the search) against the best member of a pool (every answer, L/M/S at r = 0/1/2 and 12
random sub-networks, seeds 600-611) that the table predicts within B. Every pool member is extracted with the
deployment recipe, run on the real Scene Flow sample pair at the table's resolution and scored at 540x960 on the
pair's part ``b`` (the checkerboard's other colour, ``easnet_search.search.accuracy_terms``), which no
accuracy-dataset row is scored on. Regret = answer - best (px).
Scores are cached in ``--cache`` (arch id and run resolution), so re-running after a new predictor only measures
the new answers. Deterministic measurements, not timings.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from pathlib import Path

import numpy as np

from easnet_search.io import atomic_write_bytes

DEFAULT_TABLES = (
    "cpu-xeon-2c-openvino-bf16-270x480",
    "cpu-xeon-2c-torch-bf16-270x480",
    "cpu-xeon-2c-openvino-bf16-540x960",
)
_W: dict = {}


def _init() -> None:
    import torch

    from easnet_search import EASNet
    from easnet_search.data import SceneFlowSample

    torch.set_num_threads(1)
    _W.update(net=EASNet.from_pretrained().eval(), real=SceneFlowSample()[0])


def _score(item: tuple[str, dict, tuple[int, int]]) -> tuple[str, dict]:
    from easnet_search import Arch
    from easnet_search.search.accuracy_terms import real_terms

    key, arch_json, res = item
    sub = _W["net"].extract(Arch.from_json(arch_json), 8).eval().fuse()
    t = real_terms(sub, _W["real"], [res])
    return key, {part: t[f"real{res[0]}_{part}"] for part in ("a", "b", "left", "right")}


def score_key(arch, res) -> str:
    return f"{arch.id}@{res[0]}x{res[1]}"


def score_missing(todo: dict, cache: dict, path: Path, workers: int) -> None:
    """Score ``todo`` (key -> (key, arch JSON, run resolution)) into ``cache``, saved to ``path`` after each."""
    print(f"{len(todo)} sub-networks to score ({len(cache)} cached)", flush=True)
    if todo:
        with mp.get_context("spawn").Pool(workers, initializer=_init) as pool:
            for k, v in pool.imap_unordered(_score, list(todo.values())):
                cache[k] = v
                atomic_write_bytes(path, json.dumps(cache, indent=1, sort_keys=True).encode())


def main() -> None:
    from easnet_search import Arch
    from easnet_search.latency.catalog import resolve_table
    from easnet_search.search.find import best_subnet
    from easnet_search.search.predictor import AccuracyPredictor

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tables", default=",".join(DEFAULT_TABLES))
    parser.add_argument("--budgets", type=int, default=8)
    parser.add_argument("--cache", type=Path, default=Path("bench/results/real_pair_scores.json"))
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--predictor", default=None, help="accuracy predictor file (default: the shipped one)")
    parser.add_argument(
        "--extra-pool",
        action="append",
        default=[],
        help="another run's --json: its answers join the pool (so two predictors are judged against one pool)",
    )
    args = parser.parse_args()

    predictor = AccuracyPredictor.open(args.predictor)
    fixed = [Arch.preset(p).with_refinement(r) for p in "LMS" for r in (0, 1, 2)]
    fixed += [Arch.sample(np.random.default_rng(600 + i)).canonical() for i in range(12)]
    extra: dict[str, list] = {}
    for path in args.extra_pool:
        for name, t in json.loads(Path(path).read_text())["tables"].items():
            extra.setdefault(name, []).extend(Arch.from_json(r["answer_arch"]) for r in t["rows"])
    plan = {}
    for name in args.tables.split(","):
        table = resolve_table(name)
        lo, hi = table.fastest()[1], table.slowest()[1]
        budgets = [float(b) for b in np.linspace(lo * 1.001, hi, args.budgets)]
        answers = []
        for b in budgets:
            choice, searched = best_subnet(table, b, predictor)  # easnet-search --budget B: front, else search
            answers.append((b, choice, "front" if searched is None else "search"))
        plan[name] = (table, budgets, answers)

    cache = json.loads(args.cache.read_text()) if args.cache.exists() else {}
    todo = {}
    for table, _, answers in plan.values():
        res = tuple(int(v) for v in table.resolution)
        for arch in fixed + extra.get(table.name, []) + [c.arch for _, c, _ in answers]:
            k = score_key(arch, res)
            if k not in cache:
                todo[k] = (k, arch.to_json(), res)
    score_missing(todo, cache, args.cache, args.workers)

    out = {"predictor": args.predictor or "shipped", "predictor_target": predictor.target, "tables": {}}
    for name, (table, _budgets, answers) in plan.items():
        res = tuple(int(v) for v in table.resolution)
        pool_archs = {a.id: a for a in fixed + extra.get(name, []) + [c.arch for _, c, _ in answers]}
        lat = {i: table.predict(a) for i, a in pool_archs.items()}
        rows, regrets, prev = [], [], []
        for b, choice, how in answers:
            epe = cache[score_key(choice.arch, res)]["b"]
            best_id = min(
                (i for i in pool_archs if lat[i] <= b), key=lambda i: cache[score_key(pool_archs[i], res)]["b"]
            )
            best = cache[score_key(pool_archs[best_id], res)]["b"]
            worse_than_smaller = max((epe - p for p in prev), default=0.0)
            prev.append(epe)
            regrets.append(epe - best)
            rows.append(
                {
                    "budget_ms": round(b, 2),
                    "answer": choice.arch.summary(),
                    "answer_arch": choice.arch.to_json(),
                    "answer_ms": round(choice.predicted_latency_ms, 2),
                    "answer_r": choice.arch.r,
                    "how": how,
                    "true_epe_b": round(epe, 3),
                    "best_in_pool_b": round(best, 3),
                    "best": pool_archs[best_id].summary(),
                    "regret": round(epe - best, 3),
                    "worse_than_a_smaller_budget": round(worse_than_smaller, 3),
                }
            )
        summary = {
            "mean_regret": round(float(np.mean(regrets)), 3),
            "max_regret": round(float(np.max(regrets)), 3),
            "max_worse_than_smaller": round(max(r["worse_than_a_smaller_budget"] for r in rows), 3),
        }
        out["tables"][name] = {"rows": rows, **summary}
        print(
            f"\n{name} ({res[0]}x{res[1]}): mean regret {summary['mean_regret']:.3f} px, max "
            f"{summary['max_regret']:.3f}, worst rise over a smaller budget {summary['max_worse_than_smaller']:.3f}"
        )
        print("| budget (ms) | answer: predicted ms, r | true EPE, part b (px) | best in pool (px) | regret (px) |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(
                f"| {r['budget_ms']:.1f} | {r['answer_ms']:.1f}, r={r['answer_r']} | {r['true_epe_b']:.2f} | "
                f"{r['best_in_pool_b']:.2f} | {r['regret']:.2f} |"
            )
    if args.json:
        atomic_write_bytes(args.json, json.dumps(out, indent=1).encode())


if __name__ == "__main__":
    main()
