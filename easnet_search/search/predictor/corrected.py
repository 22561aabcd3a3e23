"""A predictor corrected to another target: a fitted model's prediction mapped by a few linear terms.

The shipped predictor learnt from hundreds of sub-networks on synthetic scenes and one real pair; the real-pairs
dataset has tens of rows. Fitted alone on those, a model ranks a held-out real pair worse than the shipped one
does (``predictor.loso``); what the real pairs do show is where the shipped one is off as a whole: how the error
moves with the run resolution and with the refinement stages (on real scenes r = 2 is no better than r = 1, and a
higher run resolution is worse, not better). ``fit_correction`` keeps the base model's ranking and fits only those
terms, with a ridge: a handful of coefficients from the real rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from easnet_search.search.encoding import FEATURE_NAMES
from easnet_search.search.predictor import kinds as _kinds  # noqa: F401 - the other kinds register first, in order
from easnet_search.search.predictor.fields import array, number
from easnet_search.search.predictor.registry import PredictorModel, model_from_json, register_model

if TYPE_CHECKING:
    from easnet_search.search.predictor.dataset import AccuracyData
    from easnet_search.search.predictor.runtime import AccuracyPredictor

#: a term's factor that stands for the base model's prediction (others are feature columns)
BASE = -1


@register_model("corrected")
@dataclass(frozen=True, eq=False)
class CorrectedModel(PredictorModel):
    """``sum_k coef_k * prod(term_k) + intercept``, each term a product of the base model's prediction
    (``BASE``) and standardized feature columns."""

    base: PredictorModel
    terms: tuple[tuple[int, ...], ...]
    coef: np.ndarray
    intercept: float

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` standardized targets of standardized features ``x`` ``[N, F]``."""
        return _term_matrix(self.base, self.terms, x) @ self.coef + self.intercept

    def check(self, n_features: int) -> None:
        """``ValueError`` unless the base model fits ``n_features`` and every term names a feature or the base."""
        self.base.check(n_features)
        if self.coef.shape != (len(self.terms),):
            raise ValueError(f"model.coef must have one entry per term ({len(self.terms)}), got {self.coef.shape}")
        bad = [t for t in self.terms if not t or any(j != BASE and not 0 <= j < n_features for j in t)]
        if bad:
            raise ValueError(f"model.terms must be non-empty lists of -1 (the base) or 0..{n_features - 1}, got {bad}")

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the model."""
        return {
            "kind": self.kind,
            "base": self.base.to_json(),
            "terms": [list(t) for t in self.terms],
            "coef": self.coef.tolist(),
            "intercept": self.intercept,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> CorrectedModel:
        """Parse ``to_json`` output."""
        terms = data.get("terms")
        if not isinstance(terms, list) or not all(
            isinstance(t, list) and all(isinstance(j, int) and not isinstance(j, bool) for j in t) for t in terms
        ):
            raise ValueError(f"model.terms must be a list of lists of ints, got {terms!r}")
        return cls(
            model_from_json(data.get("base")),
            tuple(tuple(t) for t in terms),
            array(data.get("coef"), "model.coef", 1),
            number(data.get("intercept"), "model.intercept"),
        )

    @classmethod
    def from_sklearn(cls, estimator: Any) -> None:
        """Never made by scikit-learn (``fit_correction`` builds it)."""
        return None


def correction_terms(n_features: int) -> tuple[tuple[int, ...], ...]:
    """The terms ``fit_correction`` fits: the base prediction, scaled per run resolution (its height, the last
    feature, to the second power: three resolutions, three levels), the run resolution's own level, and the
    refinement stages' (r = 0, r = 1) level at each run resolution."""
    h = n_features - 1
    r0, r1 = FEATURE_NAMES.index("r=0"), FEATURE_NAMES.index("r=1")
    return ((BASE,), (BASE, h), (BASE, h, h), (h,), (h, h), (r0,), (r1,), (r0, h), (r1, h))


def fit_correction(base: AccuracyPredictor, data: AccuracyData, ridge: float = 0.1) -> AccuracyPredictor:
    """``base`` (a predictor conditioned on the run resolution) corrected to ``data``'s target by ridge regression
    on ``correction_terms``: the same features and scaler, ``data``'s target and supernet."""
    from easnet_search.search.predictor.fitting import _design
    from easnet_search.search.predictor.runtime import AccuracyPredictor

    if not base.conditioned:
        raise ValueError("a correction needs a base predictor conditioned on the run resolution")
    d = _design(data)
    if not d.resolutions:
        raise ValueError(f"{data.path}: target {data.target!r} is not measured per run resolution")
    xs = (d.x - base.x_mean) / base.x_scale
    y_mean, y_scale = float(d.y.mean()), float(d.y.std()) or 1.0
    model = solve_correction(base.model, xs, (d.y - y_mean) / y_scale, ridge)
    return AccuracyPredictor(
        model,
        base.x_mean,
        base.x_scale,
        y_mean,
        y_scale,
        data.sha256,
        None,
        supernet_sha256=data.supernet_sha256,
        target=data.target,
        resolutions=base.resolutions,
    )


def solve_correction(base: PredictorModel, xs: np.ndarray, ys: np.ndarray, ridge: float = 0.1) -> CorrectedModel:
    """The ``CorrectedModel`` of ``base`` fitted to standardized targets ``ys`` of standardized features ``xs``
    (a ridge on ``correction_terms``, centred: the intercept is not shrunk)."""
    terms = correction_terms(xs.shape[1])
    design = _term_matrix(base, terms, xs)
    centred = design - design.mean(0)
    coef = np.linalg.solve(centred.T @ centred + ridge * len(ys) * np.eye(len(terms)), centred.T @ (ys - ys.mean()))
    return CorrectedModel(base, terms, coef, float(ys.mean() - design.mean(0) @ coef))


def _term_matrix(base: PredictorModel, terms: Sequence[tuple[int, ...]], xs: np.ndarray) -> np.ndarray:
    """``[N, len(terms)]``: each term's product over ``xs``, the base model predicting once."""
    b = base.predict(xs)
    cols = []
    for term in terms:
        v = np.ones(len(xs))
        for j in term:
            v = v * (b if j == BASE else xs[:, j])
        cols.append(v)
    return np.column_stack(cols) if cols else np.zeros((len(xs), 0))
