"""Fitting the predictor: the held-out report, determinism, and the checks on fit's arguments."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from search_fakes import synthetic_epe, write_accuracy_csv

from easnet_search import Arch
from easnet_search.search import predictor as P
from easnet_search.search.encoding import FEATURE_NAMES


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[P.AccuracyPredictor, P.PredictorReport, Path]:
    """A predictor fitted on 80 synthetic rows (ridge and kernel ridge compared)."""
    csv = write_accuracy_csv(tmp_path_factory.mktemp("acc") / "accuracy.csv", 80, seed=0)
    predictor, report = P.fit(csv, seed=0, models=["ridge", "kernel_ridge", "gradient_boosting"])
    return predictor, report, csv


@pytest.mark.slow  # the module's fitted predictor takes seconds to fit
def test_fit_report(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path]) -> None:
    """The report holds the held-out 20 %, the CV comparison and the FLOPs baseline; the synthetic EPE is learnable."""
    predictor, report, csv = fitted
    assert (report.n_train, report.n_test) == (64, 16)
    assert report.model in ("ridge", "kernel_ridge", "gradient_boosting")
    assert report.model == max(report.cv, key=lambda s: (s.kendall_tau, -s.rmse)).name
    assert [s.name for s in report.cv] == ["ridge", "kernel_ridge", "gradient_boosting"]
    assert all(s.serializable for s in report.cv)
    assert report.kendall_tau > 0.7 and report.spearman_rho > 0.85 and report.rmse < 0.5
    assert -1 <= report.flops_kendall_tau <= 1 and report.flops_rmse > 0
    assert report.meets_bar == (
        report.kendall_tau >= 0.7
        and report.kendall_tau > report.flops_kendall_tau
        and report.spearman_rho > report.flops_spearman_rho
    )
    assert predictor.report == report
    assert predictor.data_sha256 == hashlib.sha256(csv.read_bytes()).hexdigest()
    assert "Kendall tau" in report.summary()


@pytest.mark.slow  # the module's fitted predictor takes seconds to fit
def test_fit_is_deterministic(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path]) -> None:
    """Same data and seed, same predictor."""
    predictor, report, csv = fitted
    again, report2 = P.fit(csv, seed=0, models=["ridge", "kernel_ridge", "gradient_boosting"])
    rng = np.random.default_rng(9)
    archs = [Arch.sample(rng) for _ in range(10)]
    assert report2 == report
    assert np.array_equal(again.predict(archs), predictor.predict(archs))


@pytest.mark.slow  # the module's fitted predictor takes seconds to fit
def test_predictions_track_the_target(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path]) -> None:
    """Predictions of unseen archs rank like the synthetic EPE, and predict_genes agrees with predict."""
    from scipy.stats import kendalltau

    from easnet_search.search.encoding import genes_batch

    predictor = fitted[0]
    rng = np.random.default_rng(123)
    archs = [Arch.sample(rng) for _ in range(60)]
    pred = predictor.predict(archs)
    assert pred.shape == (60,)
    assert kendalltau(pred, [synthetic_epe(a) for a in archs]).statistic > 0.6
    assert np.allclose(predictor.predict_genes(genes_batch(archs)), pred)
    assert predictor.predict([]).shape == (0,)


@pytest.mark.slow  # the module's fitted predictor takes seconds to fit
def test_fitted_file_round_trip(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path], tmp_path: Path) -> None:
    """The fitted predictor's file reproduces its predictions and carries format, feature spec, data hash, report."""
    predictor = fitted[0]
    path = tmp_path / "p.json"
    predictor.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == P.PREDICTOR_FORMAT
    assert doc["feature_spec"]["names"] == list(FEATURE_NAMES)
    assert doc["training_data"]["sha256"] == predictor.data_sha256
    assert doc["report"]["kendall_tau"] == fitted[1].kendall_tau
    back = P.AccuracyPredictor.load(path)
    rng = np.random.default_rng(5)
    archs = [Arch.sample(rng) for _ in range(20)]
    assert np.array_equal(back.predict(archs), predictor.predict(archs))
    assert back.report == fitted[1]


def test_fit_never_chooses_a_model_it_cannot_save(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A candidate no model kind represents is scored but not chosen; with no other, fit says so."""
    from easnet_search.search.predictor import fitting

    real = fitting.candidates

    def gb_unsaveable(seed: int, n_features: int) -> dict[str, P.Candidate]:
        out = real(seed, n_features)
        out["gradient_boosting"] = out["gradient_boosting"]._replace(serializable=False)
        return out

    monkeypatch.setattr(fitting, "candidates", gb_unsaveable)
    csv = write_accuracy_csv(tmp_path / "a.csv", 40)
    _, report = P.fit(csv, models=["ridge", "gradient_boosting"])
    assert report.model == "ridge" and [s.serializable for s in report.cv] == [True, False]
    with pytest.raises(ValueError, match="no serializable"):
        P.fit(csv, models=["gradient_boosting"])


def test_fit_arguments_are_checked(tmp_path: Path) -> None:
    """Unknown models, a bad split or a negative seed are ValueErrors."""
    csv = write_accuracy_csv(tmp_path / "a.csv", 12)
    with pytest.raises(ValueError, match="unknown model"):
        P.fit(csv, models=["forest"])
    with pytest.raises(ValueError, match="test_fraction"):
        P.fit(csv, test_fraction=0.9)
    with pytest.raises(ValueError, match="seed"):
        P.fit(csv, seed=-1)


@pytest.mark.slow  # the module's fitted predictor takes seconds to fit
def test_report_json_round_trip(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path]) -> None:
    """The report parses back from its JSON text; malformed reports are ValueErrors naming where they are."""
    report = fitted[1]
    assert P.PredictorReport.from_json(json.loads(json.dumps(report.to_json()))) == report
    with pytest.raises(ValueError, match="saved: malformed report"):
        P.PredictorReport.from_json({"model": "ridge"}, where="saved")
    with pytest.raises(ValueError, match="must be an object"):
        P.PredictorReport.from_json([])
