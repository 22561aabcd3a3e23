"""The model kinds a predictor file can hold: linear, RBF kernel expansion, MLP, tree ensemble and the mean of other
kinds, each evaluated with numpy."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from easnet_search.search.predictor.fields import array, number
from easnet_search.search.predictor.registry import PredictorModel, model_from_json, model_from_sklearn, register_model


@register_model("linear")
@dataclass(frozen=True, eq=False)
class LinearModel(PredictorModel):
    """``x @ coef + intercept``: ridge regression."""

    coef: np.ndarray
    intercept: float

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` standardized targets of standardized features ``x`` ``[N, F]``."""
        return x @ self.coef + self.intercept

    def check(self, n_features: int) -> None:
        """``ValueError`` unless there is one coefficient per feature."""
        if self.coef.shape != (n_features,):
            raise ValueError(f"model.coef must have {n_features} entries, got {list(self.coef.shape)}")

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the model."""
        return {"kind": self.kind, "coef": self.coef.tolist(), "intercept": self.intercept}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> LinearModel:
        """Parse ``to_json`` output."""
        return cls(array(data.get("coef"), "model.coef", 1), number(data.get("intercept"), "model.intercept"))

    @classmethod
    def from_sklearn(cls, estimator: Any) -> LinearModel | None:
        """A fitted ``Ridge`` / ``RidgeCV``, else None."""
        from sklearn.linear_model import Ridge, RidgeCV

        if not isinstance(estimator, (Ridge, RidgeCV)):
            return None
        return cls(np.asarray(estimator.coef_, float), float(estimator.intercept_))


@register_model("rbf_kernel")
@dataclass(frozen=True, eq=False)
class RbfKernelModel(PredictorModel):
    """``exp(-gamma |x - c|^2) @ dual_coef + intercept`` over centers ``c``: RBF kernel ridge or RBF SVR."""

    gamma: float
    centers: np.ndarray
    dual_coef: np.ndarray
    intercept: float

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` standardized targets of standardized features ``x`` ``[N, F]``."""
        c = self.centers
        d2 = (x * x).sum(1)[:, None] + (c * c).sum(1)[None, :] - 2.0 * x @ c.T
        # the expansion above can dip just below 0 by rounding; a squared distance cannot
        return np.exp(-self.gamma * np.maximum(d2, 0.0)) @ self.dual_coef + self.intercept

    def check(self, n_features: int) -> None:
        """``ValueError`` unless centers are ``[M, F]`` (M > 0), dual coefficients ``[M]`` and gamma > 0."""
        c, d = self.centers, self.dual_coef
        if c.ndim != 2 or c.shape[1] != n_features or d.shape != (c.shape[0],) or c.shape[0] == 0:
            raise ValueError(
                f"model.centers must be [M, {n_features}] and model.dual_coef [M], got {list(c.shape)} and {list(d.shape)}"
            )
        if self.gamma <= 0:
            raise ValueError(f"model.gamma must be > 0, got {self.gamma}")

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the model."""
        return {
            "kind": self.kind,
            "gamma": self.gamma,
            "centers": self.centers.tolist(),
            "dual_coef": self.dual_coef.tolist(),
            "intercept": self.intercept,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RbfKernelModel:
        """Parse ``to_json`` output."""
        return cls(
            gamma=number(data.get("gamma"), "model.gamma"),
            centers=array(data.get("centers"), "model.centers", 2),
            dual_coef=array(data.get("dual_coef"), "model.dual_coef", 1),
            intercept=number(data.get("intercept"), "model.intercept"),
        )

    @classmethod
    def from_sklearn(cls, estimator: Any) -> RbfKernelModel | None:
        """A fitted RBF ``KernelRidge`` (centers: the training rows) or RBF ``SVR`` (its support vectors), else None."""
        from sklearn.kernel_ridge import KernelRidge
        from sklearn.svm import SVR

        if isinstance(estimator, KernelRidge) and estimator.kernel == "rbf":
            return cls(
                gamma=float(estimator.gamma),
                centers=np.asarray(estimator.X_fit_, float),
                dual_coef=np.asarray(estimator.dual_coef_, float).reshape(-1),
                intercept=0.0,
            )
        if isinstance(estimator, SVR) and estimator.kernel == "rbf":
            return cls(
                # _gamma is the value in use; gamma may be "scale" / "auto"
                gamma=float(estimator._gamma),
                centers=np.asarray(estimator.support_vectors_, float),
                dual_coef=np.asarray(estimator.dual_coef_, float).reshape(-1),
                intercept=float(np.asarray(estimator.intercept_).reshape(-1)[0]),
            )
        return None


#: hidden-layer activations, by scikit-learn's names
_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "identity": lambda x: x,
    "logistic": lambda x: 1.0 / (1.0 + np.exp(-x)),
}
ACTIVATIONS: tuple[str, ...] = tuple(_ACTIVATIONS)


@register_model("mlp")
@dataclass(frozen=True, eq=False)
class MlpModel(PredictorModel):
    """A multi-layer perceptron: dense layers ``h @ w + b`` with ``activation`` between them, one output."""

    activation: str
    coefs: tuple[np.ndarray, ...]
    intercepts: tuple[np.ndarray, ...]

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` standardized targets of standardized features ``x`` ``[N, F]``."""
        act = _ACTIVATIONS[self.activation]
        h = x
        last = len(self.coefs) - 1
        for i, (w, b) in enumerate(zip(self.coefs, self.intercepts)):
            h = h @ w + b
            if i < last:
                h = act(h)
        return h[:, 0]

    def check(self, n_features: int) -> None:
        """``ValueError`` unless the activation is known and the layers chain from ``n_features`` to one output."""
        # the tuple, not the dict: a malformed file may hold an unhashable value here
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"model.activation must be one of {list(ACTIVATIONS)}, got {self.activation!r}")
        if not self.coefs:
            raise ValueError("model.coefs must hold at least one layer")
        width = n_features
        for i, (w, b) in enumerate(zip(self.coefs, self.intercepts)):
            if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
                raise ValueError(
                    f"model layer {i}: weight {list(w.shape)} / bias {list(b.shape)} do not chain from {width}"
                )
            width = w.shape[1]
        if width != 1:
            raise ValueError(f"the model's last layer must have 1 output, got {width}")

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the model."""
        return {
            "kind": self.kind,
            "activation": self.activation,
            "coefs": [w.tolist() for w in self.coefs],
            "intercepts": [b.tolist() for b in self.intercepts],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> MlpModel:
        """Parse ``to_json`` output (the activation is checked by ``check``)."""
        coefs, intercepts = data.get("coefs"), data.get("intercepts")
        if not isinstance(coefs, list) or not isinstance(intercepts, list) or len(coefs) != len(intercepts):
            raise ValueError("model.coefs and model.intercepts must be lists of equal length")
        return cls(
            activation=data.get("activation"),  # type: ignore[arg-type]  # any JSON value; check() says if bad
            coefs=tuple(array(w, f"model.coefs[{i}]", 2) for i, w in enumerate(coefs)),
            intercepts=tuple(array(b, f"model.intercepts[{i}]", 1) for i, b in enumerate(intercepts)),
        )

    @classmethod
    def from_sklearn(cls, estimator: Any) -> MlpModel | None:
        """A fitted ``MLPRegressor``, else None."""
        from sklearn.neural_network import MLPRegressor

        if not isinstance(estimator, MLPRegressor):
            return None
        return cls(
            activation=str(estimator.activation),
            coefs=tuple(np.asarray(w, float) for w in estimator.coefs_),
            intercepts=tuple(np.asarray(b, float) for b in estimator.intercepts_),
        )


def _int_array(v: Any, name: str) -> np.ndarray:
    """``v`` as a 2-d integer array; ``ValueError`` naming ``name`` unless every entry is a whole number."""
    arr = array(v, name, 2)
    if not np.all(arr == np.round(arr)):
        raise ValueError(f"{name} must hold whole numbers (node and feature indices)")
    return arr.astype(np.int64)


@register_model("tree_ensemble")
@dataclass(frozen=True, eq=False)
class TreeEnsembleModel(PredictorModel):
    """A sum of regression trees plus ``intercept``: gradient boosting, with each leaf already scaled by the rate.

    Tree ``t`` is arrays over its nodes (padded to a common length): node ``i`` is a leaf when ``feature[t, i] < 0``,
    else it goes to ``left[t, i]`` when ``x[feature] <= threshold`` and to ``right[t, i]`` otherwise. Children have
    larger indices than their parent (scikit-learn's order), so every walk ends.
    """

    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    intercept: float

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` standardized targets of standardized features ``x`` ``[N, F]``."""
        # scikit-learn compares float32 features with float64 thresholds; do the same so splits agree exactly
        x = np.asarray(x, np.float32).astype(np.float64)
        n_trees = self.feature.shape[0]
        rows = np.arange(x.shape[0])[None, :]
        trees = np.arange(n_trees)[:, None]
        node = np.zeros((n_trees, x.shape[0]), np.int64)
        while True:  # one level of every tree per pass, all rows at once
            f = self.feature[trees, node]
            inner = f >= 0
            if not inner.any():
                break
            go_left = x[rows, np.maximum(f, 0)] <= self.threshold[trees, node]
            step = np.where(go_left, self.left[trees, node], self.right[trees, node])
            node = np.where(inner, step, node)
        return self.value[trees, node].sum(0) + self.intercept

    def check(self, n_features: int) -> None:
        """``ValueError`` unless the arrays are ``[T, M]`` alike and every inner node names a feature and two
        later nodes."""
        shapes = {a.shape for a in (self.feature, self.threshold, self.left, self.right, self.value)}
        if len(shapes) != 1 or self.feature.ndim != 2 or 0 in self.feature.shape:
            raise ValueError(f"model tree arrays must all be [T, M] with T, M > 0, got {sorted(shapes)}")
        n_nodes = self.feature.shape[1]
        inner = self.feature >= 0
        if np.any(self.feature[inner] >= n_features):
            raise ValueError(f"model.feature must index the {n_features} features")
        index = np.broadcast_to(np.arange(n_nodes), self.feature.shape)
        for name, child in (("left", self.left), ("right", self.right)):
            c = child[inner]
            if np.any(c <= index[inner]) or np.any(c >= n_nodes):
                raise ValueError(f"model.{name} must point every inner node to a later node of its tree")

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the model."""
        return {
            "kind": self.kind,
            "feature": self.feature.tolist(),
            "threshold": self.threshold.tolist(),
            "left": self.left.tolist(),
            "right": self.right.tolist(),
            "value": self.value.tolist(),
            "intercept": self.intercept,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TreeEnsembleModel:
        """Parse ``to_json`` output."""
        return cls(
            feature=_int_array(data.get("feature"), "model.feature"),
            threshold=array(data.get("threshold"), "model.threshold", 2),
            left=_int_array(data.get("left"), "model.left"),
            right=_int_array(data.get("right"), "model.right"),
            value=array(data.get("value"), "model.value", 2),
            intercept=number(data.get("intercept"), "model.intercept"),
        )

    @classmethod
    def from_sklearn(cls, estimator: Any) -> TreeEnsembleModel | None:
        """A fitted ``GradientBoostingRegressor`` with a constant or zero initial estimate, else None."""
        from sklearn.dummy import DummyRegressor
        from sklearn.ensemble import GradientBoostingRegressor

        if not isinstance(estimator, GradientBoostingRegressor):
            return None
        init = estimator.init_
        if isinstance(init, DummyRegressor):
            intercept = float(np.asarray(init.constant_).reshape(-1)[0])
        elif isinstance(init, str) and init == "zero":
            intercept = 0.0
        else:
            return None
        trees = [t.tree_ for t in estimator.estimators_[:, 0]]
        n_nodes = max(t.node_count for t in trees)

        def pad(get: Callable[[Any], np.ndarray], fill: float, dtype: Any) -> np.ndarray:
            out = np.full((len(trees), n_nodes), fill, dtype)
            for i, t in enumerate(trees):
                out[i, : t.node_count] = get(t)
            return out

        rate = float(estimator.learning_rate)
        return cls(
            # scikit-learn marks leaves with feature -2 and children -1; any negative feature is a leaf here
            feature=pad(lambda t: t.feature, -1, np.int64),
            threshold=pad(lambda t: t.threshold, 0.0, float),
            left=pad(lambda t: t.children_left, -1, np.int64),
            right=pad(lambda t: t.children_right, -1, np.int64),
            value=pad(lambda t: rate * t.value[:, 0, 0], 0.0, float),
            intercept=intercept,
        )


@register_model("mean")
@dataclass(frozen=True, eq=False)
class MeanModel(PredictorModel):
    """The mean of other models' predictions: an averaging ensemble (scikit-learn's ``VotingRegressor``)."""

    models: tuple[PredictorModel, ...]

    def predict(self, x: np.ndarray) -> np.ndarray:
        """``[N]`` standardized targets of standardized features ``x`` ``[N, F]``."""
        return np.mean([m.predict(x) for m in self.models], axis=0)

    def check(self, n_features: int) -> None:
        """``ValueError`` unless there is at least one member and every member fits ``n_features``."""
        if not self.models:
            raise ValueError("model.models must hold at least one model")
        for m in self.models:
            m.check(n_features)

    def to_json(self) -> dict[str, Any]:
        """The JSON object of the model."""
        return {"kind": self.kind, "models": [m.to_json() for m in self.models]}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> MeanModel:
        """Parse ``to_json`` output (each member by its own kind)."""
        models = data.get("models")
        if not isinstance(models, list):
            raise ValueError("model.models must be a list of model objects")
        return cls(tuple(model_from_json(m) for m in models))

    @classmethod
    def from_sklearn(cls, estimator: Any) -> MeanModel | None:
        """A fitted unweighted ``VotingRegressor`` whose members all have a kind, else None."""
        from sklearn.ensemble import VotingRegressor

        if not isinstance(estimator, VotingRegressor) or estimator.weights is not None:
            return None
        return cls(tuple(model_from_sklearn(e) for e in estimator.estimators_))
