"""The model-kind registry and every registered kind: JSON round trips, shape checks, scikit-learn conversion."""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from search_fakes import synthetic_epe

from easnet_search import Arch
from easnet_search.search import predictor as P
from easnet_search.search.encoding import FEATURE_NAMES, features

F = len(FEATURE_NAMES)


def _linear(rng: np.random.Generator) -> P.PredictorModel:
    return P.LinearModel(rng.standard_normal(F), 0.25)


def _rbf(rng: np.random.Generator) -> P.PredictorModel:
    return P.RbfKernelModel(0.05, rng.standard_normal((7, F)), rng.standard_normal(7), -0.5)


def _mlp(rng: np.random.Generator) -> P.PredictorModel:
    shapes = [(F, 6), (6, 4), (4, 1)]
    return P.MlpModel(
        "tanh", tuple(rng.standard_normal(s) for s in shapes), tuple(rng.standard_normal(s[1]) for s in shapes)
    )


def _trees(rng: np.random.Generator) -> P.PredictorModel:
    # two trees: a depth-2 one (5 nodes) and a stump padded to the same length
    feature = np.array([[3, 7, -1, -1, -1], [F - 1, -1, -1, -1, -1]])
    threshold = rng.standard_normal((2, 5)) * 0.3
    left = np.array([[1, 3, -1, -1, -1], [1, -1, -1, -1, -1]])
    right = np.array([[2, 4, -1, -1, -1], [2, -1, -1, -1, -1]])
    return P.TreeEnsembleModel(feature, threshold, left, right, rng.standard_normal((2, 5)), 0.1)


#: one small example per registered kind (test_every_kind_has_an_example keeps this complete)
EXAMPLES: dict[str, Callable[[np.random.Generator], P.PredictorModel]] = {
    "linear": _linear,
    "rbf_kernel": _rbf,
    "mlp": _mlp,
    "tree_ensemble": _trees,
    "mean": lambda rng: P.MeanModel((_linear(rng), _trees(rng))),
    "corrected": lambda rng: P.CorrectedModel(
        _trees(rng), ((-1,), (-1, F - 1), (F - 1, 3)), rng.standard_normal(3), 0.1
    ),
}


def _x(n: int = 25) -> np.ndarray:
    return np.random.default_rng(1).standard_normal((n, F))


def test_every_kind_has_an_example() -> None:
    """The registry holds exactly the shipped kinds, in order, and each registered class knows its name."""
    assert P.known_kinds() == P.MODEL_KINDS == tuple(EXAMPLES)
    for kind, cls in P.MODELS.items():
        assert cls.kind == kind


@pytest.mark.parametrize("kind", list(P.MODELS))
def test_json_round_trip(kind: str) -> None:
    """to_json -> JSON text -> from_json (by kind) predicts exactly the same numbers."""
    model = EXAMPLES[kind](np.random.default_rng(0))
    model.check(F)
    doc = model.to_json()
    assert next(iter(doc)) == "kind" and doc["kind"] == kind
    back = P.model_from_json(json.loads(json.dumps(doc, allow_nan=False)))
    assert type(back) is type(model)
    assert back.to_json() == doc
    x = _x()
    pred = model.predict(x)
    assert pred.shape == (len(x),) and np.all(np.isfinite(pred))
    assert np.array_equal(back.predict(x), pred)


@pytest.mark.parametrize("kind", list(P.MODELS))
def test_predictor_file_round_trip(kind: str, tmp_path: Path) -> None:
    """A predictor holding the kind saves and loads to the same predictions."""
    rng = np.random.default_rng(3)
    predictor = P.AccuracyPredictor(EXAMPLES[kind](rng), rng.standard_normal(F), rng.uniform(0.5, 2, F), 2.0, 0.5)
    predictor.save(tmp_path / "p.json")
    back = P.AccuracyPredictor.load(tmp_path / "p.json")
    archs = [Arch.sample(np.random.default_rng(i)) for i in range(10)]
    assert np.array_equal(back.predict(archs), predictor.predict(archs))
    assert back.model.kind == kind


def test_unknown_kind_names_the_known_ones() -> None:
    """An unknown or missing kind is a ValueError listing every registered kind."""
    with pytest.raises(ValueError, match="unknown model kind 'forest'") as info:
        P.model_from_json({"kind": "forest"})
    for kind in P.MODELS:
        assert repr(kind) in str(info.value)
    with pytest.raises(ValueError, match="unknown model kind"):
        P.model_from_json({"kind": ["linear"]})
    with pytest.raises(ValueError, match="'kind'"):
        P.model_from_json({"coef": [1.0]})


def test_a_new_kind_is_one_class(tmp_path: Path) -> None:
    """Registering a class is all a new kind needs to be saved and loaded; names cannot be registered twice."""

    @P.register_model("constant_test")
    @dataclass(frozen=True, eq=False)
    class Constant(P.PredictorModel):
        value: float

        def predict(self, x: np.ndarray) -> np.ndarray:
            return np.full(len(x), self.value)

        def check(self, n_features: int) -> None:
            pass

        def to_json(self) -> dict[str, Any]:
            return {"kind": self.kind, "value": self.value}

        @classmethod
        def from_json(cls, data: dict[str, Any]) -> Constant:
            return cls(float(data["value"]))

        @classmethod
        def from_sklearn(cls, estimator: Any) -> Constant | None:
            return None

    try:
        predictor = P.AccuracyPredictor(Constant(0.5), np.zeros(F), np.ones(F), 3.0, 2.0)
        predictor.save(tmp_path / "c.json")
        archs = [Arch.sample(np.random.default_rng(0))]
        assert P.AccuracyPredictor.load(tmp_path / "c.json").predict(archs) == pytest.approx([4.0])
        with pytest.raises(ValueError, match="already registered"):
            P.register_model("constant_test")(Constant)
    finally:
        P.MODELS.pop("constant_test")


@pytest.mark.parametrize(
    ("kind", "mutate", "match"),
    [
        ("linear", lambda d: d.update(coef=d["coef"][:-1]), "model.coef must have"),
        ("linear", lambda d: d.update(coef=[d["coef"]]), "model.coef"),
        ("rbf_kernel", lambda d: d.update(gamma=0.0), "model.gamma must be > 0"),
        ("rbf_kernel", lambda d: d.update(dual_coef=d["dual_coef"][:-1]), "model.centers must be"),
        ("rbf_kernel", lambda d: d.update(centers=[], dual_coef=[]), "model.centers"),
        ("rbf_kernel", lambda d: d.update(intercept=True), "model.intercept"),
        ("mlp", lambda d: d.update(activation="swish"), "model.activation must be one of"),
        ("mlp", lambda d: d.update(activation=["relu"]), "model.activation must be one of"),
        ("mlp", lambda d: d["intercepts"].pop(), "equal length"),
        ("mlp", lambda d: d.update(coefs=[], intercepts=[]), "at least one layer"),
        ("mlp", lambda d: d["coefs"][1].pop(), "model layer 1"),
        ("mlp", lambda d: (d["coefs"].pop(), d["intercepts"].pop()), "1 output"),
        ("mlp", lambda d: d["coefs"][0][0].pop(), "rectangular"),
        ("tree_ensemble", lambda d: d["value"].pop(), "must all be"),
        ("tree_ensemble", lambda d: d["feature"][0].__setitem__(0, F), "index the"),
        ("tree_ensemble", lambda d: d["feature"][0].__setitem__(0, 0.5), "whole numbers"),
        ("tree_ensemble", lambda d: d["left"][0].__setitem__(1, 1), "later node"),
        ("tree_ensemble", lambda d: d["right"][1].__setitem__(0, 5), "later node"),
        ("tree_ensemble", lambda d: d.update(threshold=[]), "model.threshold"),
        ("mean", lambda d: d.update(models=[]), "at least one model"),
        ("mean", lambda d: d.update(models={"kind": "linear"}), "list of model objects"),
        ("mean", lambda d: d["models"][0].update(coef=d["models"][0]["coef"][:-1]), "model.coef must have"),
        ("mean", lambda d: d["models"][1].update(kind="forest"), "unknown model kind"),
    ],
)
def test_bad_models_say_what_is_wrong(kind: str, mutate: Callable[[dict], Any], match: str) -> None:
    """Malformed or mis-shaped parameters of each kind: a ValueError naming the field (when building a predictor)."""
    doc = EXAMPLES[kind](np.random.default_rng(0)).to_json()
    mutate(doc)
    with pytest.raises(ValueError, match=match):
        P.AccuracyPredictor(P.model_from_json(doc), np.zeros(F), np.ones(F), 0.0, 1.0)


@pytest.mark.parametrize("name", P.CANDIDATE_NAMES)
def test_from_sklearn_matches_scikit_learn(name: str) -> None:
    """Every selectable candidate predicts identically from its arrays and in scikit-learn."""
    rng = np.random.default_rng(0)
    archs = [Arch.sample(rng) for _ in range(40)]
    x = features(archs)
    x = (x - x.mean(0)) / np.where(x.std(0) > 0, x.std(0), 1)
    y = np.array([synthetic_epe(a) for a in archs])
    y = (y - y.mean()) / y.std()
    candidate = P.candidates(0, x.shape[1])[name]
    assert candidate.serializable
    if name == "mlp":
        from sklearn.neural_network import MLPRegressor

        est = MLPRegressor(hidden_layer_sizes=(8,), solver="lbfgs", max_iter=50, random_state=0)
    else:
        est = candidate.make()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est.fit(x, y)
    model = P.model_from_sklearn(est)
    assert np.allclose(model.predict(x), est.predict(x), atol=1e-8)


def test_tree_walk_follows_the_splits() -> None:
    """A hand-built tree sends each row to the leaf its feature values select (ties go left)."""
    feature = np.array([[0, -1, 1, -1, -1]])
    threshold = np.array([[0.0, 0.0, 1.0, 0.0, 0.0]])
    left, right = np.array([[1, -1, 3, -1, -1]]), np.array([[2, -1, 4, -1, -1]])
    value = np.array([[0.0, 10.0, 0.0, 20.0, 30.0]])
    model = P.TreeEnsembleModel(feature, threshold, left, right, value, 1.0)
    model.check(2)
    x = np.array([[-1.0, 5.0], [0.0, 9.0], [0.5, 1.0], [0.5, 1.5]])
    assert model.predict(x).tolist() == [11.0, 11.0, 21.0, 31.0]
    doubled = P.TreeEnsembleModel(feature, threshold, left, right, 2 * value, 2.0)
    assert P.MeanModel((model, doubled)).predict(x).tolist() == [16.5, 16.5, 31.5, 46.5]


def test_unserializable_estimators() -> None:
    """Estimators no kind represents: a non-RBF kernel ridge, gradient boosting from another model's estimate."""
    from sklearn.ensemble import GradientBoostingRegressor
    from sklearn.kernel_ridge import KernelRidge
    from sklearn.linear_model import LinearRegression

    x = _x(12)
    y = x[:, 0]
    assert all(c.serializable for c in P.candidates(0, F).values())
    for est in (GradientBoostingRegressor(n_estimators=2, init=LinearRegression()), KernelRidge(kernel="linear")):
        with pytest.raises(ValueError, match="cannot serialize"):
            P.model_from_sklearn(est.fit(x, y))


def test_candidate_names_match_the_candidates() -> None:
    """CANDIDATE_NAMES (importable without scikit-learn) lists the candidates in order."""
    assert tuple(P.candidates(0, F)) == P.CANDIDATE_NAMES
