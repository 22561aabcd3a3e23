"""Fitting the predictor on the accuracy dataset, with cross-validation and a held-out report.

A fixed split is held out; the candidates are cross-validated on the rest; the best one that a model kind can
represent is refitted on it and reported on the held-out split next to the "rank by FLOPs" baseline.
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Sequence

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
) -> tuple[AccuracyPredictor, PredictorReport]:
    """Fit the predictor on an accuracy CSV; the chosen model and its held-out report (see this module's docstring)."""
    names = tuple(models) if models is not None else CANDIDATE_NAMES
    unknown = [m for m in names if m not in CANDIDATE_NAMES]
    if unknown or not names:
        raise ValueError(f"unknown model(s) {unknown}; choose from {list(CANDIDATE_NAMES)}")
    if not 0.0 < test_fraction < 0.5:
        raise ValueError(f"test_fraction must be in (0, 0.5), got {test_fraction}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    data = read_accuracy_csv(csv_path)
    from threadpoolctl import threadpool_limits  # a scikit-learn dependency

    # one BLAS thread: these matrices are small, and threads make lbfgs many times slower on a busy machine
    with threadpool_limits(1), warnings.catch_warnings():
        from sklearn.exceptions import ConvergenceWarning

        warnings.simplefilter("ignore", ConvergenceWarning)
        return _fit(data, int(seed), names, test_fraction)


def _fit(
    data: AccuracyData, seed: int, names: tuple[str, ...], test_fraction: float
) -> tuple[AccuracyPredictor, PredictorReport]:
    """``fit`` on parsed data."""
    from sklearn.model_selection import KFold

    x_all = features(data.archs)
    y_all = data.epe
    train, test = _split(len(y_all), seed, test_fraction)

    x_mean = x_all[train].mean(0)
    x_scale = x_all[train].std(0)
    x_scale = np.where(x_scale > 1e-12, x_scale, 1.0)
    y_mean = float(y_all[train].mean())
    y_scale = float(y_all[train].std()) or 1.0
    xs = (x_all - x_mean) / x_scale
    ys = (y_all - y_mean) / y_scale

    factories = candidates(seed, x_all.shape[1])
    folds = min(5, len(train) // 4)
    if folds < 2:
        raise ValueError(f"{data.path}: too few rows for cross-validation ({len(train)} in the training split)")
    kfold = KFold(folds, shuffle=True, random_state=seed)
    scores = []
    for name in names:
        make, serializable = factories[name]
        pred = np.empty(len(train))
        for tr, va in kfold.split(train):
            est = make().fit(xs[train[tr]], ys[train[tr]])
            pred[va] = est.predict(xs[train[va]])
        rmse, tau, _rho = rank_metrics(pred * y_scale + y_mean, y_all[train])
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

    predictor = AccuracyPredictor(model, x_mean, x_scale, y_mean, y_scale, data.sha256)
    pred_test = predictor.predict([data.archs[i] for i in test])
    rmse, tau, rho = rank_metrics(pred_test, y_all[test])

    flops = np.array([arch_flops(a, REFERENCE_RESOLUTION) for a in data.archs], dtype=float) / 1e9
    slope, intercept = np.polyfit(flops[train], y_all[train], 1)
    f_rmse, _, _ = rank_metrics(slope * flops[test] + intercept, y_all[test])
    _, f_tau, f_rho = rank_metrics(-flops[test], y_all[test])

    report = PredictorReport(
        model=best.name,
        seed=seed,
        n_train=len(train),
        n_test=len(test),
        rmse=rmse,
        kendall_tau=tau,
        spearman_rho=rho,
        flops_rmse=f_rmse,
        flops_kendall_tau=f_tau,
        flops_spearman_rho=f_rho,
        cv=tuple(scores),
    )
    if not report.meets_bar:
        log.warning("the accuracy predictor misses the bar: %s", report.summary().splitlines()[3].strip())
    return AccuracyPredictor(model, x_mean, x_scale, y_mean, y_scale, data.sha256, report), report
