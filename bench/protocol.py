"""Which accuracy-dataset protocol ranks sub-networks as the real pair does, and how to split the pair (measurements).

    python bench/protocol.py study --out bench/results/protocol/study.json --workers 2
    python bench/protocol.py report --out bench/results/protocol/study.json
    python bench/protocol.py splits --json bench/results/protocol/splits.json [--report]

``study`` measures ``--n`` sub-networks (the presets L/M/S at r = 0/1/2, then random ones spread over the OpenVINO
bf16 270x480 table's latency range), each extracted with the deployment recipe, on every candidate protocol's terms:

- ``A_*``: BN recalibrated on the 8 deployment batches (the world at one scale, as shipped):
  ``A_syn<i>``: the 12 first ``synthetic-detail`` scenes at 288x576; ``A_t270_<i>``: the first 4 of them run at
  270x480; ``A_zoom<i>``: 2 scenes of the same world zoomed 1.875x (540x1080, disparities to 180 px);
  ``A_real<H>_<part>``: the real Scene Flow pair run at 270x480 and 540x960, scored at 540x960 on each part
  (``easnet_search.search.accuracy_terms.HALVES``; the shipped study was measured when the parts were the left and
  right halves only);
- ``B_*``: recalibrated on 4 batches of the world at scale 1 and 4 zoomed 1.875x (both training scales):
  ``B_syn<i>`` (4 scenes) and ``B_real<H>_<half>``.

The file is rewritten atomically after each sub-network, so an interrupted run resumes. ``report`` prints each
candidate protocol's Kendall tau against the real pair's right half (never a row term there) and its cost per row.
``splits``: the same sub-networks on complementary parts of the image (left / right halves, top / bottom, the two
colours of a checkerboard of 60x60-pixel tiles, the halves without the left border: columns 160-559 / 560-959);
for each split, Kendall tau of the EPE on one part against the other: the ceiling of any predictor fitted on one
part and judged on the other.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import harness
import numpy as np
from scipy.stats import kendalltau

N_SYN, N_T270, N_ZOOM, N_SYN_B = 12, 4, 2, 4
ZOOM = 1.875
_W: dict = {}


def study_archs(n: int, seed: int = 11) -> list[tuple[str, dict]]:
    """The presets at r = 0/1/2, then random sub-networks at evenly spaced quantiles of predicted latency."""
    from easnet_search import Arch
    from easnet_search.latency.catalog import resolve_table

    out = [(f"{p}-r{r}", Arch.preset(p).with_refinement(r).to_json()) for p in "LMS" for r in (0, 1, 2)]
    table = resolve_table("cpu-xeon-2c-openvino-bf16-270x480")
    rng = np.random.default_rng(seed)
    pool = [Arch.sample(rng).canonical() for _ in range(400)]
    pool.sort(key=table.predict)
    k = n - len(out)
    for j, i in enumerate(np.linspace(0, len(pool) - 1, k).round().astype(int)):
        out.append((f"random{j}", pool[i].to_json()))
    return out


def _init(sample_dir: str | None) -> None:
    import torch

    from easnet_search import EASNet
    from easnet_search.data import SyntheticStereo
    from easnet_search.evaluate import DETAIL_PLAIN, DETAIL_THIN, DETAIL_VALIDATION_SEED, detail_validation_set

    torch.set_num_threads(1)
    val = detail_validation_set(N_SYN)
    zoom = SyntheticStereo(
        length=N_ZOOM,
        size=(round(288 * ZOOM), round(576 * ZOOM)),
        max_disp=96.0 * ZOOM,
        seed=DETAIL_VALIDATION_SEED,
        layers=(10, 28),
        thin=DETAIL_THIN,
        plain=DETAIL_PLAIN,
    )
    _W.update(
        net=EASNet.from_pretrained().eval(),
        syn=[val[i] for i in range(N_SYN)],
        zoom=[zoom[i] for i in range(N_ZOOM)],
        real=harness.real_pair(sample_dir)[0],
    )


def _measure(item: tuple[str, dict]) -> tuple[str, dict]:
    from easnet_search import Arch
    from easnet_search.deploy import recalibration_batches
    from easnet_search.search.accuracy_terms import real_terms, scene_terms

    name, arch_json = item
    arch = Arch.from_json(arch_json)
    net = _W["net"]
    row: dict = {"arch": arch.canonical().to_json(), "id": arch.id}
    sec: dict = {}

    def timed(key: str, fn: Callable[[], object]) -> object:
        t0 = time.perf_counter()
        got = fn()
        sec[key] = time.perf_counter() - t0
        return got

    sub = timed("A_extract", lambda: net.extract(arch, 8).eval().fuse())
    row.update({f"A_{k}": v for k, v in timed("A_syn", lambda: scene_terms(sub, _W["syn"])).items()})
    t270 = timed("A_t270", lambda: scene_terms(sub, _W["syn"][:N_T270], (270, 480)))
    row.update({f"A_t270_{k[3:]}": v for k, v in t270.items()})
    zoom = timed("A_zoom", lambda: scene_terms(sub, _W["zoom"]))
    row.update({f"A_zoom{k[3:]}": v for k, v in zoom.items()})
    row.update({f"A_{k}": v for k, v in timed("A_real", lambda: real_terms(sub, _W["real"])).items()})

    both = list(recalibration_batches(4)) + list(recalibration_batches(4, seed=8, zoom=ZOOM))
    sub = timed("B_extract", lambda: net.extract(arch, both).eval().fuse())
    row.update({f"B_{k}": v for k, v in timed("B_syn", lambda: scene_terms(sub, _W["syn"][:N_SYN_B])).items()})
    row.update({f"B_{k}": v for k, v in timed("B_real", lambda: real_terms(sub, _W["real"])).items()})
    row["seconds"] = sec
    return name, row


def run(out: Path, n: int, workers: int, sample_dir: str | None) -> None:
    """Measure the study's sub-networks not in ``out`` yet, rewriting it after each."""
    doc = dict(harness.read_figures(out) or {"rows": {}})
    todo = [it for it in study_archs(n) if it[0] not in doc["rows"]]
    print(f"{len(doc['rows'])} measured, {len(todo)} to go", flush=True)
    with mp.get_context("spawn").Pool(workers, initializer=_init, initargs=(sample_dir,)) as pool:
        for name, row in pool.imap_unordered(_measure, todo):
            doc["rows"][name] = row
            harness.write_report(out, doc)
            print(f"{name}: real540_b {row['A_real540_b']:.3f} real270_b {row['A_real270_b']:.3f}", flush=True)


Row = dict
Protocol = Callable[[Row], float]


def _terms(row: Row, prefix: str, n: int) -> np.ndarray:
    return np.array([row[f"{prefix}{i}"] for i in range(n)], dtype=float)


def _trimmed(x: np.ndarray, cut: float = 0.25) -> float:
    k = int(len(x) * cut)
    return float(np.sort(x)[k : len(x) - k].mean())


def _real_mix(row: Row, recal: str = "A", half: str = "left") -> float:
    return 0.5 * (row[f"{recal}_real270_{half}"] + row[f"{recal}_real540_{half}"])


def candidates() -> dict[str, tuple[Protocol, list[str]]]:
    """Candidate protocols: name -> (score of a row, the cost keys of ``row["seconds"]`` it needs)."""
    syn = "A_syn"
    c: dict[str, tuple[Protocol, list[str]]] = {
        "shipped: 4 scenes, mean": (lambda r: _terms(r, syn, 4).mean(), ["A_extract", "A_syn/3"]),
        "8 scenes, mean": (lambda r: _terms(r, syn, 8).mean(), ["A_extract", "A_syn*2/3"]),
        "12 scenes, mean": (lambda r: _terms(r, syn, 12).mean(), ["A_extract", "A_syn"]),
        "12 scenes, median": (lambda r: float(np.median(_terms(r, syn, 12))), ["A_extract", "A_syn"]),
        "12 scenes, trimmed mean 25 %": (lambda r: _trimmed(_terms(r, syn, 12)), ["A_extract", "A_syn"]),
        "12 scenes, geometric mean": (
            lambda r: float(np.exp(np.log(_terms(r, syn, 12)).mean())),
            ["A_extract", "A_syn"],
        ),
        "8 scenes, geometric mean": (
            lambda r: float(np.exp(np.log(_terms(r, syn, 8)).mean())),
            ["A_extract", "A_syn*2/3"],
        ),
        "4 scenes run at 270x480, mean": (lambda r: _terms(r, "A_t270_", 4).mean(), ["A_extract", "A_t270"]),
        "2 zoomed scenes (540x1080), mean": (lambda r: _terms(r, "A_zoom", 2).mean(), ["A_extract", "A_zoom"]),
        "both-scale BN, 4 scenes, mean": (lambda r: _terms(r, "B_syn", 4).mean(), ["B_extract", "B_syn"]),
        "real left half @270": (lambda r: r["A_real270_left"], ["A_extract", "A_real"]),
        "real left half @540": (lambda r: r["A_real540_left"], ["A_extract", "A_real"]),
        "real left half, mean @270/@540": (lambda r: _real_mix(r), ["A_extract", "A_real"]),
        "both-scale BN, real left half, mean @270/@540": (lambda r: _real_mix(r, "B"), ["B_extract", "B_real"]),
    }
    for w in (0.25, 0.5):
        c[f"real left half (mean @270/@540) + {w:g} x 8-scene geometric mean"] = (
            lambda r, w=w: _real_mix(r) + w * float(np.exp(np.log(_terms(r, syn, 8)).mean())),
            ["A_extract", "A_real", "A_syn*2/3"],
        )
    return c


def _cost(row: Row, keys: list[str]) -> float:
    sec = row["seconds"]
    total = 0.0
    for k in keys:
        if "/" in k or "*" in k:
            base, _, rest = k.partition("*") if "*" in k else k.partition("/")
            frac = eval(rest) if "*" in k else 1 / float(rest)  # noqa: S307 - fixed literals above
            total += sec[base] * frac
        else:
            total += sec[k]
    return total


def report(path: Path) -> dict[str, dict[str, float]]:
    """Print and return each candidate's tau against the right half at 270x480, 540x960 and their mean, and its
    cost per row (median seconds on one core)."""
    rows = list(harness.read_figures(path)["rows"].values())
    judges = {
        "@270": np.array([r["A_real270_right"] for r in rows]),
        "@540": np.array([r["A_real540_right"] for r in rows]),
        "mean": np.array([_real_mix(r, half="right") for r in rows]),
    }
    out: dict[str, dict[str, float]] = {}
    print(f"{len(rows)} sub-networks; Kendall tau against the real pair's right half (run at 270x480, 540x960, mean)")
    print(f"{'protocol':66s} {'@270':>6s} {'@540':>6s} {'mean':>6s} {'s/row':>6s}")
    for name, (score, keys) in candidates().items():
        s = np.array([score(r) for r in rows])
        taus = {k: float(kendalltau(s, j).statistic) for k, j in judges.items()}
        cost = float(np.median([_cost(r, keys) for r in rows]))
        out[name] = {**taus, "seconds_per_row": cost}
        print(f"{name:66s} {taus['@270']:6.3f} {taus['@540']:6.3f} {taus['mean']:6.3f} {cost:6.1f}")
    # conditioned on the run resolution: each judge against the row term at its own resolution
    print("conditioned on the run resolution (the judge's own resolution's left half, + w x a synthetic aggregate):")
    for w in (0.0, 0.05, 0.1, 0.2, 0.4):
        for agg_name, agg in (
            ("8-scene geometric mean", lambda r: float(np.exp(np.log(_terms(r, "A_syn", 8)).mean()))),
            ("12-scene median", lambda r: float(np.median(_terms(r, "A_syn", 12)))),
        ):
            if w == 0.0 and agg_name != "8-scene geometric mean":
                continue
            taus = {}
            for res in ("270", "540"):
                s = np.array([r[f"A_real{res}_left"] + w * agg(r) for r in rows])
                taus[res] = float(kendalltau(s, judges["@" + res]).statistic)
            name = f"left half at the run resolution + {w:g} x {agg_name}" if w else "left half at the run resolution"
            out[name] = {"@270": taus["270"], "@540": taus["540"], "mean": (taus["270"] + taus["540"]) / 2}
            print(f"{name:66s} {taus['270']:6.3f} {taus['540']:6.3f} {(taus['270'] + taus['540']) / 2:6.3f}")
    t = float(kendalltau(judges["@270"], judges["@540"]).statistic)
    print(f"(right half @270 against right half @540: tau {t:.3f})")
    return out


SPLITS = (("left", "right"), ("top", "bottom"), ("tiles_a", "tiles_b"), ("noborder_left", "noborder_right"))


def masks(h: int, w: int) -> dict[str, Any]:
    import torch

    """The parts of an ``h`` x ``w`` image."""
    cols = torch.arange(w)[None, :].expand(h, w)
    rows = torch.arange(h)[:, None].expand(h, w)
    tiles = ((rows // 60 + cols // 60) % 2) == 0
    return {
        "left": cols < w // 2,
        "right": cols >= w // 2,
        "top": rows < h // 2,
        "bottom": rows >= h // 2,
        "tiles_a": tiles,
        "tiles_b": ~tiles,
        "full": torch.ones(h, w, dtype=torch.bool),
        "noborder_left": (cols >= 160) & (cols < w // 2 + 80),
        "noborder_right": cols >= w // 2 + 80,
    }


def _work(item: tuple[str, dict]) -> tuple[str, dict]:

    from easnet_search import Arch
    from easnet_search.evaluate import predict_disparity
    from easnet_search.stereo import normalize_image
    from easnet_search.train.loss import valid_mask

    name, arch_json = item
    sub = _W["net"].extract(Arch.from_json(arch_json), 8).eval().fuse()
    s = _W["real"]
    left, right, gt = normalize_image(s["left"][None]), normalize_image(s["right"][None]), s["disp"][None]
    valid = valid_mask(gt)[0]
    out = {}
    for res in ((270, 480), (540, 960)):
        err = (predict_disparity(sub, left, right, res) - gt).abs()[0]
        for k, m in masks(*gt.shape[-2:]).items():
            out[f"{res[0]}_{k}"] = float(err[m & valid].mean())
    return name, out


def report_splits(rows: dict[str, dict]) -> None:
    """Print each split's agreement between its two parts at each run resolution."""
    names = list(rows)

    def col(k: str) -> np.ndarray:
        return np.array([rows[n][k] for n in names])

    print(f"{len(names)} sub-networks: Kendall tau between the EPEs on the two parts of each split")
    print("| split | run at 270x480 | run at 540x960 |\n|---|---|---|")
    for a, b in SPLITS:
        t = [float(kendalltau(col(f"{r}_{a}"), col(f"{r}_{b}")).statistic) for r in ("270", "540")]
        print(f"| {a} / {b} | {t[0]:.3f} | {t[1]:.3f} |")
    print(
        f"(the whole image run at 270x480 against at 540x960: {kendalltau(col('270_full'), col('540_full')).statistic:.3f})"
    )


def _study(args: argparse.Namespace) -> None:
    run(args.out, args.n, args.workers, args.sample_dir)


def _report(args: argparse.Namespace) -> None:
    report(args.out)


def _splits(args: argparse.Namespace) -> None:
    if not args.report:
        rows = {}
        with mp.get_context("spawn").Pool(args.workers, initializer=_init, initargs=(args.sample_dir,)) as pool:
            for name, out in pool.imap_unordered(_work, study_archs(args.n)):
                rows[name] = out
        harness.write_report(args.json, rows)
    report_splits(harness.read_figures(args.json))


def _add_study(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=harness.RESULTS / "protocol" / "study.json")
    p.add_argument("--n", type=int, default=28)
    p.add_argument("--workers", type=int, default=2)
    harness.add_sample_dir(p)


def _add_splits(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", type=Path, default=harness.RESULTS / "protocol" / "splits.json")
    p.add_argument("--report", action="store_true", help="only print the report of --json")
    p.add_argument("--n", type=int, default=28)
    p.add_argument("--workers", type=int, default=2)
    harness.add_sample_dir(p)


COMMANDS: dict[str, harness.Command] = {
    "study": ("measure the study's sub-networks on every candidate protocol's terms", _add_study, _study),
    "report": ("each candidate protocol's Kendall tau against the real pair's right half", _add_study, _report),
    "splits": ("how to split the real pair into a row part and a judging part", _add_splits, _splits),
}


if __name__ == "__main__":
    harness.run_commands(__doc__.splitlines()[0], COMMANDS)
