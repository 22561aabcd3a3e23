"""The search's answers measured for real: regret on the real pair, a camera's budget sweep, measured latency.

    python bench/answers.py regret --json bench/results/answers/regret.json
    python bench/answers.py camera --json bench/results/answers/camera_sweep.json
    python bench/answers.py verify --device cpu-xeon-2c-openvino-bf16-540x960 --n 5 --json bench/results/answers/verify.json

``regret``: per table (default: the shipped 270x480 tables and the default device at 540x960), ``--budgets``
budgets from its fastest to its slowest predicted latency: the answer of ``easnet-search --budget B`` (the stored
front, else the search) against the best member of a pool (every answer, L/M/S at r = 0/1/2, 12 random
sub-networks, seeds 600-611, and ``--extra-pool`` runs' answers) the table predicts within B. ``camera``: for the
default device and a 540x960 camera, the product's answer (run resolution and architecture chosen together)
against each run resolution's own answer within the budget less its resize cost. Both score every sub-network
with the deployment recipe on the real pair's part ``b`` (never an accuracy-dataset term) at the run resolution,
scored at 540x960, cached by arch id and run resolution in ``--cache``. ``verify``: ``find_subnet`` at ``--n``
budgets, the answer measured end to end with the table's backend (``--rounds`` runs after one warm-up) and scored
as the accuracy dataset scores a row, plus its EPE on part ``b``. Deterministic measurements except ``verify``'s
latency.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from pathlib import Path
from typing import Any

import harness
import numpy as np

DEFAULT_TABLES = ("cpu-xeon-2c-openvino-bf16-270x480", "cpu-xeon-2c-torch-bf16-270x480", "cpu-xeon-2c-openvino-bf16-540x960")  # fmt: skip
DEFAULT_CACHE = harness.RESULTS / "answers" / "real_pair_scores.json"
#: ``--scene real-pairs``: the real pairs with ground truth (every pair's mean), and its cache
PAIRS_CACHE = harness.RESULTS / "answers" / "real_pairs_scores.json"
PAIRS_DATASET = harness.REPO / "easnet_search" / "data" / "accuracy_real_pairs.csv"
_W: dict = {}


def _init(sample_dir: str | None, scene: str = "sceneflow-b") -> None:
    import torch

    from easnet_search import EASNet

    torch.set_num_threads(1)
    _W.update(net=EASNet.from_pretrained().eval(), scene=scene)
    if scene == "real-pairs":
        from easnet_search.data.real_pairs import load_real_pairs

        _W["pairs"] = load_real_pairs(sample_dir)
    else:
        _W["real"] = harness.real_pair(sample_dir)[0]


def _score(item: tuple[str, dict, tuple[int, int]]) -> tuple[str, dict]:
    from easnet_search import Arch
    from easnet_search.search.accuracy_terms import real_terms

    key, arch_json, res = item
    sub = _W["net"].extract(Arch.from_json(arch_json), 8).eval().fuse()
    if _W["scene"] == "real-pairs":
        from easnet_search.search.real_dataset import RealPairsConfig, pair_terms

        return key, pairs_score(pair_terms(sub, _W["pairs"], RealPairsConfig(resolutions=(res,))), res)
    t = real_terms(sub, _W["real"], [res])
    return key, {part: t[f"real{res[0]}_{part}"] for part in ("a", "b", "left", "right")}


def pairs_score(terms: dict[str, float], res: tuple[int, int]) -> dict:
    """A real-pairs score: the mean over pairs of each metric (``epe``, ``bad3``, ``d1``) and the per-pair EPEs."""
    from easnet_search.search.accuracy_terms import pair_values

    out: dict[str, Any] = {m: float(np.mean(list(pair_values(terms, res, m).values()))) for m in ("epe", "bad3", "d1")}
    out["pairs_epe"] = pair_values(terms, res, "epe")
    return out


def _dataset_scores() -> dict[str, dict]:
    """Scores the real-pairs dataset already holds (its rows are measured the same way), by cache key."""
    from easnet_search import Arch
    from easnet_search.search.accuracy_dataset import read_rows
    from easnet_search.search.accuracy_target import PAIRS_RESOLUTIONS

    out = {}
    for row in read_rows(PAIRS_DATASET):
        arch, terms = Arch.from_json(row["arch"]), json.loads(row["terms"])
        for res in PAIRS_RESOLUTIONS:
            out[score_key(arch, res)] = pairs_score(terms, res)
    return out


def score_key(arch: Any, res: tuple[int, int]) -> str:
    """The cache key of ``arch`` run at ``res``."""
    return f"{arch.id}@{res[0]}x{res[1]}"


def scores(wanted: list[tuple[Any, tuple[int, int]]], args: argparse.Namespace) -> dict[str, dict]:
    """The real-pair scores of every (arch, run resolution), measuring the uncached ones (saved after each)."""
    cache: dict[str, dict] = dict(harness.read_figures(args.cache) or {})
    if args.scene == "real-pairs":
        cache.update(_dataset_scores())
    todo = {score_key(a, r): (score_key(a, r), a.to_json(), tuple(r)) for a, r in wanted}
    todo = {k: v for k, v in todo.items() if k not in cache}
    print(f"{len(todo)} sub-networks to score ({len(cache)} cached)", flush=True)
    if todo:
        ctx = mp.get_context("spawn")
        with ctx.Pool(args.workers, initializer=_init, initargs=(args.sample_dir, args.scene)) as pool:
            for k, v in pool.imap_unordered(_score, list(todo.values())):
                cache[k] = v
                harness.write_report(args.cache, dict(sorted(cache.items())))
    return cache


def _regret(args: argparse.Namespace) -> None:
    _resolve_scoring(args)
    from easnet_search import Arch
    from easnet_search.latency import resolve_table
    from easnet_search.search.find import best_subnet
    from easnet_search.search.predictor import AccuracyPredictor

    predictor = AccuracyPredictor.open(args.predictor)
    fixed = [Arch.preset(p).with_refinement(r) for p in "LMS" for r in (0, 1, 2)]
    fixed += [Arch.sample(np.random.default_rng(600 + i)).canonical() for i in range(12)]
    extra: dict[str, list] = {}
    for path in args.extra_pool:
        for name, t in harness.read_figures(path)["tables"].items():
            extra.setdefault(name, []).extend(Arch.from_json(r["answer_arch"]) for r in t["rows"])
    plan = {}
    for name in args.tables.split(","):
        table = resolve_table(name)
        lo, hi = table.fastest()[1], table.slowest()[1]
        answers = []
        for b in (float(b) for b in np.linspace(lo * 1.001, hi, args.budgets)):
            choice, searched = best_subnet(table, b, predictor)  # easnet-search --budget B: front, else search
            answers.append((b, choice, "front" if searched is None else "search"))
        res = tuple(int(v) for v in table.resolution)
        pool = {a.id: a for a in fixed + extra.get(table.name, []) + [c.arch for _, c, _ in answers]}
        plan[table.name] = (table, res, answers, pool)
    cache = scores([(a, res) for _, res, _, pool in plan.values() for a in pool.values()], args)
    out: dict[str, Any] = {"predictor": args.predictor or "shipped", "predictor_target": predictor.target,
                           "scene": args.scene, "score": args.value, "tables": {}}  # fmt: skip
    for name, (table, res, answers, pool) in plan.items():
        b_of = {i: cache[score_key(a, res)][args.value] for i, a in pool.items()}
        lat = {i: table.predict(a) for i, a in pool.items()}
        rows, prev = [], []
        for b, choice, how in answers:
            epe = b_of[choice.arch.id]
            best_id = min((i for i in pool if lat[i] <= b), key=b_of.__getitem__)
            rows.append({"budget_ms": round(b, 2), "answer": choice.arch.summary(), "answer_arch": choice.arch.to_json(),
                         "answer_ms": round(choice.predicted_latency_ms, 2), "answer_r": choice.arch.r, "how": how,
                         "true_epe_b": round(epe, 3), "best_in_pool_b": round(b_of[best_id], 3),
                         "best": pool[best_id].summary(), "regret": round(epe - b_of[best_id], 3),
                         "worse_than_a_smaller_budget": round(max((epe - p for p in prev), default=0.0), 3)})  # fmt: skip
            prev.append(epe)
        regrets = [r["regret"] for r in rows]
        summary = {"mean_regret": round(float(np.mean(regrets)), 3), "max_regret": round(float(np.max(regrets)), 3),
                   "max_worse_than_smaller": round(max(r["worse_than_a_smaller_budget"] for r in rows), 3)}  # fmt: skip
        out["tables"][name] = {"rows": rows, **summary}
        print(f"\n{name}: mean regret {summary['mean_regret']:.3f} px, max {summary['max_regret']:.3f}")
        print("| budget (ms) | answer: predicted ms, r | true EPE, part b (px) | best in pool (px) | regret (px) |")
        print("|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['budget_ms']:.1f} | {r['answer_ms']:.1f}, r={r['answer_r']} | {r['true_epe_b']:.2f} | "
                  f"{r['best_in_pool_b']:.2f} | {r['regret']:.2f} |")  # fmt: skip
    if args.json:
        harness.write_report(args.json, out)


def _camera(args: argparse.Namespace) -> None:
    _resolve_scoring(args)
    from easnet_search.latency import TableCatalog
    from easnet_search.search.budget import NoFeasibleArch
    from easnet_search.search.find import best_subnet, choose_subnet
    from easnet_search.search.predictor import AccuracyPredictor
    from easnet_search.stereo import format_resolution

    predictor = AccuracyPredictor.open(args.predictor)
    family = TableCatalog().resolve_family(args.device, args.camera)
    plan = []
    for budget in (float(b) for b in args.budgets.split(",")):
        choice, _ = choose_subnet(family, budget, predictor)
        alone = {}
        for entry in family.entries:
            try:
                alone[format_resolution(entry.resolution)], _ = best_subnet(entry.table, budget - family.resize_ms(entry), predictor)  # fmt: skip
            except NoFeasibleArch:
                continue
        plan.append((budget, choice, alone))
    cache = scores([(c.arch, tuple(c.run)) for _, ch, al in plan for c in [ch, *al.values()]], args)

    def true_b(c: Any) -> float:
        return cache[score_key(c.arch, tuple(c.run))][args.value]

    rows = []
    for budget, choice, alone in plan:
        single = {res: true_b(c) for res, c in alone.items()}
        rows.append({"budget_ms": budget, "run_resolution": format_resolution(choice.run), "answer": choice.arch.summary(),
                     "answer_arch": choice.arch.to_json(), "predicted_ms": round(choice.predicted_latency_ms, 2),
                     "resize_ms": round(choice.resize_ms, 3), "predicted_epe": round(choice.predicted_epe, 3),
                     "true_epe_b": round(true_b(choice), 3), "single_resolution_true_epe_b": {k: round(v, 3) for k, v in single.items()},
                     "best_single_b": round(min(single.values()), 3),
                     "beats_or_equals_best_single": bool(true_b(choice) <= min(single.values()) + 1e-9)})  # fmt: skip
    rises = [max(0.0, b["true_epe_b"] - a["true_epe_b"]) for a, b in zip(rows, rows[1:])]
    out = {"scene": args.scene, "score": args.value, "device": family.name, "camera": format_resolution(family.camera),
           "runs": [format_resolution(e.resolution) for e in family.entries], "rows": rows,
           "max_rise_with_budget": round(max(rises, default=0.0), 3),
           "answers_beating_or_equal_to_best_single": sum(r["beats_or_equals_best_single"] for r in rows)}  # fmt: skip
    print("| budget (ms) | run at | predicted ms | true EPE, part b (px) | each run resolution alone (px) |")
    print("|---|---|---|---|---|")
    for r in rows:
        alone_text = ", ".join(f"{k}: {v:.2f}" for k, v in r["single_resolution_true_epe_b"].items())
        print(f"| {r['budget_ms']:g} | {r['run_resolution']} | {r['predicted_ms']:.1f} | {r['true_epe_b']:.2f} | {alone_text} |")  # fmt: skip
    if args.json:
        harness.write_report(args.json, out)


def _verify(args: argparse.Namespace) -> None:
    from easnet_search.latency import make_backend, measure_arch, resolve_table
    from easnet_search.search.accuracy_dataset import AccuracyConfig, measure_terms, target_value, validation_samples
    from easnet_search.search.find import find_subnet
    from easnet_search.supernet import EASNet

    table = resolve_table(args.device)
    lo, hi = table.fastest()[1], table.slowest()[1]
    budgets = [float(b) for b in args.budgets.split(",")] if args.budgets else [float(b) for b in np.linspace(lo, hi, args.n + 2)[1:-1]]  # fmt: skip
    net = EASNet.from_pretrained().eval()
    backend = make_backend(table.meta["backend"], table.meta["device"], table.meta["dtype"])
    config = AccuracyConfig()
    samples, real = validation_samples(config), harness.real_pair(args.sample_dir)[0]
    rows = []
    for budget in budgets:
        choice, _ = find_subnet(table, budget, seed=args.seed)
        timing = measure_arch(net, choice.arch, backend, table.resolution, args.rounds, warmup=1)
        terms = measure_terms(net, choice.arch, samples, config, real)
        over = max(0.0, 100 * (timing.median_ms - budget) / budget)
        rows.append({"budget_ms": budget, "arch": choice.arch.to_json(), "summary": choice.arch.summary(),
                     "predicted_latency_ms": choice.predicted_latency_ms, "measured_latency_ms": timing.median_ms,
                     "over_budget_pct": over, "predicted_epe": choice.predicted_epe,
                     "true_epe": target_value(config, terms), "real_half_b": {k: v for k, v in terms.items() if k.endswith("_b")}})  # fmt: skip
        print(f"| {budget:.0f} | `{choice.arch.summary()}` | {choice.predicted_latency_ms:.0f} | {timing.median_ms:.0f} | "
              f"{'yes' if over == 0 else f'no (+{over:.1f} %)'} | {choice.predicted_epe:.2f} | {rows[-1]['true_epe']:.2f} |", flush=True)  # fmt: skip
    if args.json:
        protocol = {"val_pairs": config.val_pairs, "resolution": list(config.resolution), "recalibrate": config.recalibrate, "target": config.target}  # fmt: skip
        harness.write_report(args.json, {"table": table.name, "accuracy_protocol": protocol, "rows": rows})


def _scoring(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--cache", type=Path, default=None, help="scores by arch id and run resolution (default: by --scene)"
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--scene",
        choices=("sceneflow-b", "real-pairs"),
        default="sceneflow-b",
        help="what scores a sub-network: the Scene Flow sample's part b (default), or the mean over the real pairs "
        "with ground truth (--sample-dir: their folder; rows of easnet_search/data/accuracy_real_pairs.csv reused)",
    )
    p.add_argument("--objective", choices=("epe", "bad3", "d1"), default="epe", help="with --scene real-pairs")
    harness.add_sample_dir(p)
    harness.add_json(p)


def _resolve_scoring(args: argparse.Namespace) -> None:
    """``--cache`` and the score's field from ``--scene`` and ``--objective``."""
    if args.cache is None:
        args.cache = PAIRS_CACHE if args.scene == "real-pairs" else DEFAULT_CACHE
    args.value = args.objective if args.scene == "real-pairs" else "b"


def _add_regret(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tables", default=",".join(DEFAULT_TABLES))
    p.add_argument("--budgets", type=int, default=8)
    p.add_argument("--predictor", default=None, help="accuracy predictor file (default: the shipped one)")
    p.add_argument("--extra-pool", action="append", default=[], help="another run's --json: its answers join the pool")
    _scoring(p)


def _add_camera(p: argparse.ArgumentParser) -> None:
    from easnet_search.stereo import parse_resolution

    p.add_argument("--device", default=None)
    p.add_argument("--camera", type=parse_resolution, default=(540, 960))
    p.add_argument("--budgets", default="100,150,250,400,600")
    p.add_argument("--predictor", default=None, help="accuracy predictor file (default: the shipped one)")
    _scoring(p)


def _add_verify(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=None, help="latency table name or path (default: this CPU's)")
    p.add_argument("--n", type=int, default=5, help="budgets spread over the table's range")
    p.add_argument("--budgets", default=None, help="comma-separated budgets in ms (instead of --n)")
    p.add_argument("--rounds", type=int, default=5, help="timed runs of each answer after one warm-up")
    p.add_argument("--seed", type=int, default=0)
    harness.add_sample_dir(p)
    harness.add_json(p)


COMMANDS: dict[str, harness.Command] = {
    "regret": ("what the answers lose on the real pair against the best the table offers", _add_regret, _regret),
    "camera": ("a camera's budget sweep: run resolution searched with the architecture", _add_camera, _camera),
    "verify": ("found sub-networks measured: latency against the budget, true EPE", _add_verify, _verify),
}


if __name__ == "__main__":
    harness.run_commands(__doc__.splitlines()[0], COMMANDS)
