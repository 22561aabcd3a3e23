"""Leave-one-scene-out validation of an accuracy model on the real-pairs dataset.

For each pair ``p`` of the dataset (``easnet_search.search.real_dataset``) a model is fitted on the mean of the
*other* pairs' error and asked to rank the sub-networks on ``p``: Kendall tau between its predictions and ``p``'s
true error, within each run resolution (a latency table ranks one resolution). The sub-networks are also split
into folds, so that each prediction is of a sub-network and a scene the fit never saw. Beside it, the same tau for
ranking by FLOPs, for a fixed model (e.g. the shipped predictor, fitted on other data), and for the other pairs'
measured mean itself (what a perfect model of that mean would reach).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from easnet_search.arch import Arch
from easnet_search.search.accuracy_target import PAIRS_RESOLUTIONS
from easnet_search.search.accuracy_terms import pair_values, parse_pair_term
from easnet_search.search.encoding import arch_flops, features
from easnet_search.search.predictor.corrected import solve_correction
from easnet_search.search.predictor.dataset import AccuracyData
from easnet_search.search.predictor.runtime import AccuracyPredictor

#: the model name of ``predictor.corrected`` (a base predictor's terms refitted)
CORRECTED = "corrected"

#: a fixed model to compare: ``(archs, resolution) -> predicted error``
FixedModel = Callable[[Sequence[Arch], tuple[int, int]], np.ndarray]


@dataclass
class PairScore:
    """Kendall tau on one held-out pair, per run resolution ``"HxW"``, for each ranking compared."""

    pair: str
    tau: dict[str, float]
    flops_tau: dict[str, float]
    others_tau: dict[str, float]
    fixed_tau: dict[str, float] = field(default_factory=dict)


@dataclass
class LosoReport:
    """Every held-out pair's scores and their means (over pairs, then run resolutions)."""

    metric: str
    model: str
    rows: int
    folds: int
    pairs: list[PairScore]

    def mean(self, which: str = "tau") -> float:
        """The mean over pairs and run resolutions of ``which`` (``tau``, ``flops_tau``, ``others_tau``,
        ``fixed_tau``; NaN when it was not computed)."""
        values = [v for p in self.pairs for v in getattr(p, which).values()]
        return float(np.mean(values)) if values else float("nan")

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict with the means."""
        means = {k: self.mean(k) for k in ("tau", "flops_tau", "others_tau", "fixed_tau")}
        return {**asdict(self), "mean": {k: (None if np.isnan(v) else v) for k, v in means.items()}}


def _tau(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import kendalltau

    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return 0.0
    return float(kendalltau(a, b).statistic)


def pair_names(data: AccuracyData) -> list[str]:
    """The pairs every row of ``data`` holds terms of, sorted."""
    per_row = [{p[1] for p in map(parse_pair_term, t) if p is not None} for t in data.terms]
    common = set.intersection(*per_row) if per_row else set()
    return sorted(common)


def leave_one_scene_out(
    data: AccuracyData,
    metric: str = "epe",
    model: str = "kernel_ridge",
    folds: int = 5,
    seed: int = 0,
    resolutions: Sequence[tuple[int, int]] = PAIRS_RESOLUTIONS,
    fixed: FixedModel | None = None,
    base: AccuracyPredictor | None = None,
) -> LosoReport:
    """Score ``model`` (a name of ``candidates.CANDIDATE_NAMES``, or ``corrected``: ``base`` with the terms of
    ``predictor.corrected`` fitted) leave-one-scene-out on ``data`` (module doc)."""
    from sklearn.model_selection import KFold
    from threadpoolctl import threadpool_limits

    from easnet_search.search.predictor.candidates import CANDIDATE_NAMES, candidates

    if model not in (*CANDIDATE_NAMES, CORRECTED):
        raise ValueError(f"unknown model {model!r}; choose from {[*CANDIDATE_NAMES, CORRECTED]}")
    if model == CORRECTED and base is None:
        raise ValueError("the corrected model needs the base predictor it corrects")
    pairs = pair_names(data)
    if len(pairs) < 2:
        raise ValueError(f"{data.path}: leave-one-scene-out needs rows measured on 2 pairs or more, got {pairs}")
    n = len(data.archs)
    if n < 2 * folds:
        raise ValueError(f"{data.path}: {n} rows are too few for {folds} folds")
    feats = features(data.archs)
    res_list = [(int(r[0]), int(r[1])) for r in resolutions]
    x = np.vstack([np.column_stack([feats, np.full(n, float(r[0]))]) for r in res_list])
    row = np.tile(np.arange(n), len(res_list))
    res_of = np.repeat(np.arange(len(res_list)), n)
    flops = {r: np.array([arch_flops(a, r) for a in data.archs], float) for r in res_list}
    fixed_pred = {r: np.asarray(fixed(data.archs, r), float) for r in res_list} if fixed is not None else {}
    scores: list[PairScore] = []
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for held in pairs:
            others = np.array([_mean(t, r, metric, held) for r in res_list for t in data.terms])
            truth = np.array([pair_values(t, r, metric)[held] for r in res_list for t in data.terms])
            pred = np.empty(len(others))
            for train_rows, test_rows in KFold(folds, shuffle=True, random_state=seed).split(np.arange(n)):
                tr, te = np.isin(row, train_rows), np.isin(row, test_rows)
                mu, sd = x[tr].mean(0), np.where(x[tr].std(0) > 1e-12, x[tr].std(0), 1.0)
                y_mu, y_sd = others[tr].mean(), others[tr].std() or 1.0
                if base is not None and model == CORRECTED:  # the base's own scaler: its model reads those features
                    mu, sd = base.x_mean, base.x_scale
                    est: Any = solve_correction(base.model, (x[tr] - mu) / sd, (others[tr] - y_mu) / y_sd)
                else:
                    est = candidates(seed, x.shape[1])[model].make().fit((x[tr] - mu) / sd, (others[tr] - y_mu) / y_sd)
                pred[te] = est.predict((x[te] - mu) / sd) * y_sd + y_mu
            score = PairScore(held, {}, {}, {})
            for k, r in enumerate(res_list):
                at = res_of == k
                name = f"{r[0]}x{r[1]}"
                score.tau[name] = _tau(pred[at], truth[at])
                score.flops_tau[name] = _tau(-flops[r], truth[at])
                score.others_tau[name] = _tau(others[at], truth[at])
                if fixed is not None:
                    score.fixed_tau[name] = _tau(fixed_pred[r], truth[at])
            scores.append(score)
    return LosoReport(metric, model, n, folds, scores)


def _mean(terms: dict[str, float], res: tuple[int, int], metric: str, held: str) -> float:
    values = pair_values(terms, res, metric, exclude=[held])
    if not values:
        raise ValueError(f"a row has no {metric} terms at {res[0]}x{res[1]} but those of {held}")
    return float(np.mean(list(values.values())))
