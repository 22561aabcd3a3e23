"""The protocol study's report: each candidate protocol's Kendall tau against the real pair's right half.

    python bench/study_accuracy_protocol.py --report bench/results/protocol_study.json

Read by ``bench/study_accuracy_protocol.py --report``; also importable (``candidates``, ``report``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.stats import kendalltau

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
    rows = list(json.loads(Path(path).read_text())["rows"].values())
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
