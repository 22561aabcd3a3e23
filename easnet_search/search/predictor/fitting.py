"""Fitting the predictor on the accuracy dataset, with cross-validation and a held-out report.

A fixed split is held out; the candidates are cross-validated on the rest; the best one that a model kind can
represent is refitted on it and reported on the held-out split next to the "rank by FLOPs" baseline.
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from easnet_search.search.encoding import REFERENCE_RESOLUTION, arch_flops, features
from easnet_search.search.predictor.candidates import CANDIDATE_NAMES, candidates
from easnet_search.search.predictor.dataset import DEFAULT_DATA, AccuracyData, read_accuracy_csv
from easnet_search.search.predictor.registry import model_from_sklearn
from easnet_search.search.predictor.report import ModelScore, PredictorReport
from easnet_search.search.predictor.runtime import AccuracyPredictor

log = logging.getLogger(__name__)

#: the share of rows held out for the report
TEST_FRACTION = 0.2


def rank_metrics(pred: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """(RMSE, Kendall tau, Spearman rho) of predictions against targets (0 correlation if either is constant)."""
    from scipy.stats import kendalltau, spearmanr

    rmse = float(np.sqrt(np.mean((pred - y) ** 2)))
    if np.ptp(pred) == 0 or np.ptp(y) == 0:
        return rmse, 0.0, 0.0
    return rmse, float(kendalltau(pred, y).statistic), float(spearmanr(pred, y).statistic)


def _split(n: int, seed: int, test_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Fixed train / held-out indices for ``seed``."""
    perm = np.random.default_rng(seed).permutation(n)
    n_test = max(2, int(round(test_fraction * n)))
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


def fit(
    csv_path: str | os.PathLike[str] = DEFAULT_DATA,
    seed: int = 0,
    models: Sequence[str] | None = None,
    test_fraction: float = TEST_FRACTION,
    target: str | None = None,
) -> tuple[AccuracyPredictor, PredictorReport]:
    """Fit the predictor on an accuracy CSV; the chosen model and its held-out report (see this module's docstring).

    ``target`` recomputes every row's target from its terms (default: the CSV's own ``target``)."""
    names = tuple(models) if models is not None else CANDIDATE_NAMES
    unknown = [m for m in names if m not in CANDIDATE_NAMES]
    if unknown or not names:
        raise ValueError(f"unknown model(s) {unknown}; choose from {list(CANDIDATE_NAMES)}")
    if not 0.0 < test_fraction < 0.5:
        raise ValueError(f"test_fraction must be in (0, 0.5), got {test_fraction}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    data = read_accuracy_csv(csv_path)
    if target is not None and target != data.target:
        data = retarget(data, target)
    from threadpoolctl import threadpool_limits  # a scikit-learn dependency

    # one BLAS thread: these matrices are small, and threads make lbfgs many times slower on a busy machine
    with threadpool_limits(1), warnings.catch_warnings():
        from sklearn.exceptions import ConvergenceWarning

        warnings.simplefilter("ignore", ConvergenceWarning)
        return _fit(data, int(seed), names, test_fraction)


def retarget(data: AccuracyData, name: str) -> AccuracyData:
    """``data`` with each row's target recomputed from its terms as target ``name``."""
    from easnet_search.search.accuracy_target import get_target

    target = get_target(name)
    if not all(data.terms):
        raise ValueError(f"{data.path}: rows without terms cannot be re-targeted (target {name!r})")
    try:
        epe = np.array([target.value(t) for t in data.terms])
    except ValueError as exc:
        raise ValueError(f"{data.path}: {exc}") from None
    return replace(data, target=name, epe=epe)


@dataclass(frozen=True)
class _Design:
    """The fitting matrix: one sample per (row, run resolution) for a conditioned target, else one per row."""

    x: np.ndarray
    y: np.ndarray
    #: the dataset row of each sample (splits and folds keep a row's samples together)
    row: np.ndarray
    #: the run resolution of each sample (index into ``resolutions``; all 0 when not conditioned)
    res: np.ndarray
    resolutions: tuple[tuple[int, int], ...]

    def of_rows(self, rows: np.ndarray) -> np.ndarray:
        """Sample indices of dataset ``rows``."""
        return np.flatnonzero(np.isin(self.row, rows))


def _design(data: AccuracyData) -> _Design:
    """The design of ``data``: conditioned on the run resolution when its target is and its rows hold terms.

    A conditioned design has one sample per row at each of the target's resolutions, and one more at each extra
    run resolution a row was measured at (rows of ``--add-resolution``; the others have no sample there)."""
    from easnet_search.search.accuracy_target import TARGETS

    base = features(data.archs)
    n = len(data.archs)
    target = TARGETS.get(data.target)
    if target is None or not target.resolutions or not all(data.terms):
        return _Design(base, data.epe, np.arange(n), np.zeros(n, dtype=int), ())
    per_row = [target.measured_at(t) for t in data.terms]
    resolutions = tuple(sorted({r for rs in per_row for r in rs}))
    xs, ys, rows, ks = [], [], [], []
    for k, res in enumerate(resolutions):
        have = np.array([res in rs for rs in per_row])
        idx = np.flatnonzero(have)
        xs.append(np.column_stack([base[idx], np.full(len(idx), float(res[0]))]))
        ys.append([target.at(data.terms[i], res) for i in idx])
        rows.append(idx)
        ks.append(np.full(len(idx), k))
    return _Design(np.vstack(xs), np.concatenate(ys), np.concatenate(rows), np.concatenate(ks), resolutions)


def _ranked(pred: np.ndarray, y: np.ndarray, res: np.ndarray) -> tuple[float, float, float]:
    """``rank_metrics`` within each run resolution: overall RMSE, mean tau and rho (rankings are per table)."""
    rmse = float(np.sqrt(np.mean((pred - y) ** 2)))
    per = [rank_metrics(pred[res == r], y[res == r]) for r in np.unique(res)]
    return rmse, float(np.mean([p[1] for p in per])), float(np.mean([p[2] for p in per]))


def _fit(
    data: AccuracyData, seed: int, names: tuple[str, ...], test_fraction: float
) -> tuple[AccuracyPredictor, PredictorReport]:
    """``fit`` on parsed data."""
    from sklearn.model_selection import KFold

    d = _design(data)
    rows_train, rows_test = _split(len(data.archs), seed, test_fraction)
    train, test = d.of_rows(rows_train), d.of_rows(rows_test)

    x_mean = d.x[train].mean(0)
    x_scale = d.x[train].std(0)
    x_scale = np.where(x_scale > 1e-12, x_scale, 1.0)
    y_mean = float(d.y[train].mean())
    y_scale = float(d.y[train].std()) or 1.0
    xs = (d.x - x_mean) / x_scale
    ys = (d.y - y_mean) / y_scale

    factories = candidates(seed, d.x.shape[1])
    folds = min(5, len(rows_train) // 4)
    if folds < 2:
        raise ValueError(f"{data.path}: too few rows for cross-validation ({len(rows_train)} in the training split)")
    kfold = KFold(folds, shuffle=True, random_state=seed)
    scores = []
    for name in names:
        make, serializable = factories[name]
        pred = np.empty(len(d.y))
        for tr, va in kfold.split(rows_train):
            fit_idx, val_idx = d.of_rows(rows_train[tr]), d.of_rows(rows_train[va])
            est = make().fit(xs[fit_idx], ys[fit_idx])
            pred[val_idx] = est.predict(xs[val_idx])
        rmse, tau, _rho = _ranked(pred[train] * y_scale + y_mean, d.y[train], d.res[train])
        scores.append(ModelScore(name, rmse, tau, serializable))
        log.info("cv %s: RMSE %.4f tau %.3f", name, rmse, tau)
    usable = [s for s in scores if s.serializable]
    if not usable:
        raise ValueError(
            f"models {list(names)} include no serializable one ({[n for n in CANDIDATE_NAMES if factories[n].serializable]})"
        )
    best = max(usable, key=lambda s: (s.kendall_tau, -s.rmse))
    estimator = factories[best.name].make().fit(xs[train], ys[train])
    model = model_from_sklearn(estimator)

    recorded = {"supernet_sha256": data.supernet_sha256, "target": data.target, "resolutions": d.resolutions}
    predictor = AccuracyPredictor(model, x_mean, x_scale, y_mean, y_scale, data.sha256, **recorded)
    test_archs = [data.archs[i] for i in d.row[test]]
    pred_test = np.empty(len(test))
    for k, res in enumerate(d.resolutions or [None]):
        at = d.res[test] == k
        model_at = predictor.at(res) if res is not None else predictor
        pred_test[at] = model_at.predict([a for a, m in zip(test_archs, at) if m])
    rmse, tau, rho = _ranked(pred_test, d.y[test], d.res[test])

    from easnet_search.search.accuracy_target import TARGETS

    base = set(TARGETS[data.target].resolutions) if data.target in TARGETS else set()
    # the FLOPs baseline at each run resolution (its FLOPs there; the reference resolution when not conditioned)
    f_rmses, f_taus, f_rhos = [], [], []
    per_resolution: dict[str, dict[str, float]] = {}
    for k, res in enumerate(d.resolutions or [REFERENCE_RESOLUTION]):
        tr, te = train[d.res[train] == k], test[d.res[test] == k]
        if tuple(res) not in base and (len(tr) < 2 or len(te) < 2):
            continue  # an extra run resolution measured on too few rows: no figures of its own
        flops = np.array([arch_flops(data.archs[i], tuple(res)) for i in d.row], dtype=float) / 1e9
        slope, intercept = np.polyfit(flops[tr], d.y[tr], 1)
        f_rmse, _, _ = rank_metrics(slope * flops[te] + intercept, d.y[te])
        _, f_tau, f_rho = rank_metrics(-flops[te], d.y[te])
        f_rmses.append(f_rmse)
        f_taus.append(f_tau)
        f_rhos.append(f_rho)
        if d.resolutions:
            at = d.res[test] == k
            r_rmse, r_tau, r_rho = rank_metrics(pred_test[at], d.y[test][at])
            per_resolution[f"{res[0]}x{res[1]}"] = {
                "rmse": r_rmse,
                "kendall_tau": r_tau,
                "spearman_rho": r_rho,
                "flops_kendall_tau": f_tau,
            }

    report = PredictorReport(
        model=best.name,
        seed=seed,
        n_train=len(rows_train),
        n_test=len(rows_test),
        rmse=rmse,
        kendall_tau=tau,
        spearman_rho=rho,
        flops_rmse=float(np.mean(f_rmses)),
        flops_kendall_tau=float(np.mean(f_taus)),
        flops_spearman_rho=float(np.mean(f_rhos)),
        cv=tuple(scores),
        per_resolution=per_resolution,
    )
    if not report.meets_bar:
        bar = next(line for line in report.summary().splitlines() if "bar (" in line)
        log.warning("the accuracy predictor misses the bar: %s", bar.strip())
    return AccuracyPredictor(model, x_mean, x_scale, y_mean, y_scale, data.sha256, report, **recorded), report
