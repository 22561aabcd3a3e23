"""The accuracy predictor: fitting, the JSON file format and its validation."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from search_fakes import linear_predictor, synthetic_epe, write_accuracy_csv

from easnet_search import Arch
from easnet_search.search import predictor as P
from easnet_search.search.encoding import FEATURE_NAMES, features


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[P.AccuracyPredictor, P.PredictorReport, Path]:
    """A predictor fitted on 80 synthetic rows (ridge and kernel ridge compared)."""
    csv = write_accuracy_csv(tmp_path_factory.mktemp("acc") / "accuracy.csv", 80, seed=0)
    predictor, report = P.fit(csv, seed=0, models=["ridge", "kernel_ridge", "gradient_boosting"])
    return predictor, report, csv


def test_fit_report(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path]) -> None:
    """The report holds the held-out 20 %, the CV comparison and the FLOPs baseline; the synthetic EPE is learnable."""
    predictor, report, csv = fitted
    assert (report.n_train, report.n_test) == (64, 16)
    assert report.model in ("ridge", "kernel_ridge")
    assert [s.name for s in report.cv] == ["ridge", "kernel_ridge", "gradient_boosting"]
    assert [s.serializable for s in report.cv] == [True, True, False]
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


def test_fit_is_deterministic(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path]) -> None:
    """Same data and seed, same predictor."""
    predictor, report, csv = fitted
    again, report2 = P.fit(csv, seed=0, models=["ridge", "kernel_ridge", "gradient_boosting"])
    rng = np.random.default_rng(9)
    archs = [Arch.sample(rng) for _ in range(10)]
    assert report2 == report
    assert np.array_equal(again.predict(archs), predictor.predict(archs))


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


def test_save_load_round_trip(fitted: tuple[P.AccuracyPredictor, P.PredictorReport, Path], tmp_path: Path) -> None:
    """The JSON file (no pickle) reproduces the predictions and carries format, feature spec, data hash, report."""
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
    assert np.allclose(back.predict(archs), predictor.predict(archs))
    assert back.report == fitted[1]


@pytest.mark.parametrize("name", ["ridge", "kernel_ridge", "svr", "mlp"])
def test_serialized_models_match_scikit_learn(name: str) -> None:
    """Every selectable model predicts identically from its arrays and in scikit-learn."""
    rng = np.random.default_rng(0)
    archs = [Arch.sample(rng) for _ in range(40)]
    x = features(archs)
    x = (x - x.mean(0)) / np.where(x.std(0) > 0, x.std(0), 1)
    y = np.array([synthetic_epe(a) for a in archs])
    y = (y - y.mean()) / y.std()
    make, serializable = P._candidates(0, x.shape[1])[name]
    assert serializable
    if name == "mlp":
        from sklearn.neural_network import MLPRegressor

        est = MLPRegressor(hidden_layer_sizes=(8,), solver="lbfgs", max_iter=50, random_state=0)
    else:
        est = make()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(x, y)
    model = P._serialize(est)
    assert np.allclose(P._model_predict(model, x), est.predict(x), atol=1e-8)
    with pytest.raises(ValueError, match="cannot serialize"):
        from sklearn.ensemble import GradientBoostingRegressor

        P._serialize(GradientBoostingRegressor(n_estimators=2).fit(x, y))


def _doc(tmp_path: Path) -> tuple[dict, Path]:
    path = tmp_path / "p.json"
    linear_predictor(n=60).save(path)
    return json.loads(path.read_text()), path


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="easnet-accuracy-predictor/0"), "format"),
        (lambda d: d.pop("model"), "missing key"),
        (lambda d: d.pop("scaler"), "missing key"),
        (lambda d: d["feature_spec"].update(version=99), "feature spec"),
        (lambda d: d["feature_spec"]["names"].pop(), "feature spec"),
        (lambda d: d["model"].update(coef=["a"] * len(FEATURE_NAMES)), "model.coef"),
        (lambda d: d["model"].update(coef=d["model"]["coef"][:-1]), "model.coef"),
        (lambda d: d["model"].update(intercept="0.5"), "model.intercept"),
        (lambda d: d["model"].update(kind="forest"), "unknown model kind"),
        (lambda d: d["scaler"].update(scale=[0.0] * len(FEATURE_NAMES)), "scale"),
        (lambda d: d["target"].update(mean=None), "target.mean"),
        (lambda d: d.update(report={"model": "ridge"}), "report"),
    ],
)
def test_bad_files_name_the_file(tmp_path: Path, mutate, match: str) -> None:  # noqa: ANN001
    """Wrong version, missing keys, non-numeric or mis-shaped arrays: ValueError naming the file and problem."""
    doc, path = _doc(tmp_path)
    mutate(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=match) as info:
        P.AccuracyPredictor.load(path)
    assert str(path) in str(info.value)


def test_unreadable_files(tmp_path: Path) -> None:
    """Missing files and non-JSON are ValueErrors naming the file."""
    with pytest.raises(ValueError, match="no such"):
        P.AccuracyPredictor.load(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON") as info:
        P.AccuracyPredictor.load(bad)
    assert str(bad) in str(info.value)


def test_default_missing_says_how_to_fit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the shipped file, default() tells to run `easnet accuracy-predictor fit`."""
    monkeypatch.setattr(P, "DEFAULT_PATH", tmp_path / "none.json")
    with pytest.raises(ValueError, match="easnet accuracy-predictor fit"):
        P.AccuracyPredictor.default()
    linear_predictor(n=60).save(tmp_path / "none.json")
    assert P.AccuracyPredictor.default().model["kind"] == "linear"


def test_csv_errors(tmp_path: Path) -> None:
    """Bad CSVs name the file (and line) and what is expected."""
    good = write_accuracy_csv(tmp_path / "good.csv", 12).read_text().splitlines()
    cases = {
        "nohdr.csv": ("arch,score\n", "missing column"),
        "arch.csv": ("\n".join(good[:2] + ['"{""ks"": [1]}",x,random,1.0,0,0,0'] + good[3:]), "arch.csv:3: bad arch"),
        "epe.csv": ("\n".join(good[:3] + [good[3].replace(good[3].split(",")[-4], "fast")]), "not a number"),
        "neg.csv": ("\n".join(good[:3] + [good[3].replace(good[3].split(",")[-4], "-1")]), ">= 0"),
        "few.csv": ("\n".join(good[:5]), "at least 10"),
    }
    for name, (text, match) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(ValueError, match=match):
            P.read_accuracy_csv(path)
    with pytest.raises(ValueError, match="easnet accuracy-dataset"):
        P.read_accuracy_csv(tmp_path / "missing.csv")


def test_duplicates_are_averaged(tmp_path: Path) -> None:
    """An arch measured twice counts once with its mean EPE."""
    path = write_accuracy_csv(tmp_path / "a.csv", 12)
    lines = path.read_text().splitlines()
    first = lines[1].split(",")
    epe_col = len(first) - 4
    dup = ",".join(first[:epe_col] + [f"{float(first[epe_col]) + 1.0:.5f}"] + first[epe_col + 1 :])
    path.write_text("\n".join([*lines, dup]) + "\n")
    data = P.read_accuracy_csv(path)
    assert len(data.archs) == 12
    assert data.epe[0] == pytest.approx(float(first[epe_col]) + 0.5)


def test_fit_arguments_are_checked(tmp_path: Path) -> None:
    """Unknown models, a bad split or a negative seed are ValueErrors."""
    csv = write_accuracy_csv(tmp_path / "a.csv", 12)
    with pytest.raises(ValueError, match="unknown model"):
        P.fit(csv, models=["forest"])
    with pytest.raises(ValueError, match="test_fraction"):
        P.fit(csv, test_fraction=0.9)
    with pytest.raises(ValueError, match="seed"):
        P.fit(csv, seed=-1)
    with pytest.raises(ValueError, match="no serializable"):
        P.fit(csv, models=["gradient_boosting"])
