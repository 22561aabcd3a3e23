"""The runtime accuracy predictor: numpy-only import, the JSON file format and its validation."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from search_fakes import linear_predictor

from easnet_search import Arch
from easnet_search.search import predictor as P
from easnet_search.search.encoding import FEATURE_NAMES, genes_batch


def test_import_needs_no_scikit_learn() -> None:
    """The search and the HTTP service import the predictor package: that must not load scikit-learn (nor scipy)."""
    code = (
        "import sys, easnet_search.search.predictor\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'sklearn', 'scipy', 'threadpoolctl'}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_shipped_predictor_file_is_stable() -> None:
    """The shipped predictor loads, predicts finite EPEs by both paths, and saves back to the very same bytes."""
    assert P.DEFAULT_PATH.is_file(), f"the shipped predictor is missing: {P.DEFAULT_PATH}"
    predictor = P.AccuracyPredictor.default()
    archs = [Arch.sample(np.random.default_rng(i)) for i in range(20)]
    for res in predictor.resolutions or [(288, 576)]:
        model = predictor.at(res)
        pred = model.predict(archs)
        assert pred.shape == (20,) and np.all(np.isfinite(pred)) and np.all(pred > 0)
        assert np.allclose(model.predict_genes(genes_batch(archs)), pred)
    if predictor.resolutions:
        with pytest.raises(ValueError, match="conditioned on the run resolution"):
            predictor.predict(archs)
    text = json.dumps(predictor.to_json(), allow_nan=False, separators=(",", ":")).encode()
    assert text == P.DEFAULT_PATH.read_bytes()


def test_save_load_round_trip(tmp_path: Path) -> None:
    """The JSON file (no pickle) reproduces the predictions and carries format, feature spec, data hash, report."""
    report = P.PredictorReport("ridge", 0, 8, 2, 0.1, 0.8, 0.9, 0.5, 0.3, 0.4, (P.ModelScore("ridge", 0.2, 0.7, True),))
    predictor = P.AccuracyPredictor(**{**vars(linear_predictor(n=60)), "report": report})
    path = tmp_path / "p.json"
    predictor.save(path)
    doc = json.loads(path.read_text())
    assert doc["format"] == P.PREDICTOR_FORMAT
    assert doc["feature_spec"]["names"] == list(FEATURE_NAMES)
    assert doc["training_data"]["sha256"] == predictor.data_sha256 == "0" * 64
    assert doc["report"] == report.to_json()
    back = P.AccuracyPredictor.load(path)
    archs = [Arch.sample(np.random.default_rng(i)) for i in range(20)]
    assert np.array_equal(back.predict(archs), predictor.predict(archs))
    assert back.report == report
    assert predictor(archs[:3]).shape == (3,) and predictor.predict([]).shape == (0,)


def test_dict_models_are_converted() -> None:
    """A model given as a dict (the old in-memory form, numpy arrays allowed) becomes its registered kind."""
    predictor = linear_predictor(n=60)  # builds its model as a dict
    assert isinstance(predictor.model, P.LinearModel)
    with pytest.raises(ValueError, match="unknown model kind"):
        P.AccuracyPredictor({"kind": "forest"}, predictor.x_mean, predictor.x_scale, 0.0, 1.0)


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
    assert P.AccuracyPredictor.default().model.kind == "linear"


def test_the_shipped_predictor_describes_the_shipped_supernet_and_dataset() -> None:
    """The predictor, the supernet and the datasets are shipped together: the predictor (the Scene Flow pair's,
    corrected on the real pairs: ``accuracy-predictor fit --correct``) records the supernet file its rows were
    measured on, and the target and bytes of the shipped real-pairs dataset; so does each objective's."""
    from easnet_search.io import sha256_file
    from easnet_search.search.accuracy_target import OBJECTIVES
    from easnet_search.search.predictor import PACKAGE_DIR
    from easnet_search.supernet import pretrained_path

    for objective, target in OBJECTIVES.items():
        predictor = P.AccuracyPredictor.for_objective(objective)
        assert predictor.supernet_sha256 == sha256_file(pretrained_path())
        assert predictor.target == target and predictor.model.kind == "corrected"
        assert predictor.data_sha256 == sha256_file(PACKAGE_DIR / "data" / "accuracy_real_pairs.csv")
    predictor = P.AccuracyPredictor.default()
    predictor.check_supernet(sha256_file(pretrained_path()))
    with pytest.raises(P.PredictorMismatch, match="easnet accuracy-dataset --supernet"):
        predictor.check_supernet("f" * 64, "--supernet other.safetensors")


def test_the_predictor_records_supernet_and_target(tmp_path: Path) -> None:
    predictor = P.AccuracyPredictor(
        **{**vars(linear_predictor(n=60)), "supernet_sha256": "ab" * 32, "target": "synthetic-detail-4"}
    )
    predictor.save(tmp_path / "p.json")
    back = P.AccuracyPredictor.load(tmp_path / "p.json")
    assert (back.supernet_sha256, back.target) == ("ab" * 32, "synthetic-detail-4")
    assert "synthetic-detail" in back.unit
    assert "unrecorded" in linear_predictor(n=60).unit


def test_default_is_read_once_per_file_version(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Repeated ``default()`` calls give the same object (so the fronts' index is kept); a new file is re-read."""
    path = tmp_path / "p.json"
    linear_predictor(n=60).save(path)
    monkeypatch.setattr(P, "DEFAULT_PATH", path)
    first = P.AccuracyPredictor.default()
    assert P.AccuracyPredictor.default() is first and P.AccuracyPredictor.open() is first
    P.AccuracyPredictor(**{**vars(linear_predictor(n=60, seed=1))}).save(path)
    import os

    os.utime(path, ns=(1, 1))
    assert P.AccuracyPredictor.default() is not first
